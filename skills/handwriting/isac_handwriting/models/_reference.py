"""The knowledge model's joint-space reference, from the body's kinematics.

Classical MDS (the complete-graph spatial ISOMAP, eq. 1-4) fixes the knowledge model only up to an
orthogonal map; :class:`~isac_handwriting.models.SpatialIsomap` (``align="linear"``) fixes it with a
joint-space reference: one joint-space direction per embedding axis, ``Y_aligned ~ Xc @ reference``.
That reference is a property of the body and its surface, not of the digit, so it is computed here from
the body's kinematics, for any number of joints.

Derivation. Let ``J_s`` (6, n_joints) be the tool's Jacobian at the body's home pose with its linear and
angular rows both expressed in the surface frame (``J_s = blockdiag(R, R)^T J`` with ``R`` the rotation of
``oMsurface`` and ``J`` the tool's LOCAL_WORLD_ALIGNED Jacobian): ``J_s qdot = (v_x, v_y, v_z, w_x, w_y,
w_z)``, x and y along the surface (right, up the page), z out of it. A teacher writing moves the tool along
the surface with its orientation held: the twist ``(u_x, u_y, 0, 0, 0, 0)``. The joint motion doing it with
no motion in the null space of ``J_s`` (an arm of more than six joints holds its posture there while taught)
is ``qdot = pinv(J_s) (u, 0) = P u`` with ``P = pinv(J_s)[:, :2]`` (n_joints, 2). So the centred joint
samples of a demonstration are, to first order about home, ``Xc = U P^T`` with ``U`` (n_samples, 2) the
tool's displacements on the surface, m. The reference wanted maps them back, ``Xc @ reference = U``, i.e.
``P^T reference = I_2``; the left inverse within the plane the samples span is

    reference = pinv(P)^T                                                    (n_joints, 2)

and ``Xc @ reference`` is the written shape on the surface in metres, upright and with the surface's own
aspect (1 : 1). On the ISAC arm this is, to cosine 1.000 per column and a scale of 0.206 / 0.200 (x / y),
the reference the first calibration fitted from 1,000 demonstrations (``calibrate_arm``, December 2026).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["body_reference", "reference_from_jacobian"]

_ERR_JACOBIAN = ("reference_from_jacobian: J_surface must be the tool's Jacobian in the surface frame, an array of "
                 "shape (6, n_joints) with n_joints >= 2 and its two tangential rows of rank 2; got shape {shape}"
                 "{rank}. Is the tool at a singular pose at home?")


def reference_from_jacobian(J_surface: ArrayLike) -> NDArray[np.float64]:
    """``pinv(P)^T`` with ``P = pinv(J_surface)[:, :2]``: joint-space directions of the surface's x and y.

    Parameters
    ----------
    J_surface : array-like of shape (6, n_joints)
        The tool's Jacobian with its linear (rows 0-2) and angular (rows 3-5) parts in the surface frame.

    Returns
    -------
    reference : ndarray of shape (n_joints, 2)
        Column j: the joint-space direction whose dot product with a joint displacement gives the tool's
        displacement along the surface's axis j (m), for the joint motion that keeps the tool's orientation
        and height (see the module's derivation).
    """
    J = np.asarray(J_surface, dtype=float)
    if J.ndim != 2 or J.shape[0] != 6 or J.shape[1] < 2:
        raise ValueError(_ERR_JACOBIAN.format(shape=J.shape, rank=""))
    P = np.linalg.pinv(J)[:, :2]  # joint motion per unit of tangential tool motion, orientation held
    if np.linalg.matrix_rank(P) < 2:
        raise ValueError(_ERR_JACOBIAN.format(shape=J.shape, rank=f" (P has rank {np.linalg.matrix_rank(P)})"))
    return np.linalg.pinv(P).T


def body_reference(body: Any = None, *, q: ArrayLike | None = None, surface: str | None = None
                   ) -> NDArray[np.float64]:
    """The knowledge model's reference for a body: :func:`reference_from_jacobian` of its tool at home.

    Parameters
    ----------
    body : BodySpec, str or None
        The body (an installed body's name; None: the default body).
    q : array-like of shape (n_joints,), optional
        Where to linearise (default: the body's home pose, where teaching starts).
    surface : str, optional
        The surface written on (default: the body's first).

    Returns
    -------
    reference : ndarray of shape (n_joints, 2)
        For ``KnowledgeModel(reference=..., align="linear")``; a fresh copy (the cached one is not exposed).
    """
    from isac_arch.body import load_body  # the models need the body only here

    spec = body if body is not None and not isinstance(body, str) else load_body(body)
    q_key = tuple(float(v) for v in (spec.home if q is None else np.asarray(q, float).ravel()))
    return _cached_reference(spec, q_key, surface).copy()


@lru_cache(maxsize=8)
def _cached_reference(spec: Any, q: tuple[float, ...], surface: str | None) -> NDArray[np.float64]:
    from isac_arch.body import kinematics as kin

    if len(q) != spec.n_joints:
        raise ValueError(f"body_reference: q has {len(q)} values, the body {spec.name!r} has {spec.n_joints} joints")
    model = kin.build_model(spec)
    J = kin.tool_jacobian(model, model.createData(), np.asarray(q))  # (6, n) in world axes
    R = kin.surface_placement(spec, surface).rotation  # columns: the surface's axes in the world
    return reference_from_jacobian(np.vstack((R.T @ J[:3], R.T @ J[3:])))
