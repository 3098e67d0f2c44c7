"""The two learned models of one demonstration: the motion model and the knowledge model (Sec. 3.2).

``MotionModel.learn`` chains TemporalIsomap (eq. 5) -> unit-square normalisation -> LatentGP x = f(t)
(eq. 14-20) -> LatentToJoint theta = W Phi(x) (eq. 7-13) -> DMP (eq. 22-26) fitted to the reconstructed
joint trajectory. ``KnowledgeModel.learn`` is the SpatialIsomap (eq. 1-4) of the pen-down samples.
Both serialise to ``(params, arrays)`` for long-term memory.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._dmp import DMP
from ._latent_gp import LatentGP
from ._latent_to_joint import LatentToJoint
from ._normalise import UnitSquareTransform, normalise_unit_square
from ._spatial_isomap import SpatialIsomap
from ._temporal_isomap import TemporalIsomap
from ._validation import NotFittedError, check_array, check_time

__all__ = ["MotionModel", "KnowledgeModel"]

_PARTS = ("isomap", "gp", "map", "dmp")


def _split(prefix: str, params: dict[str, Any], arrays: dict[str, np.ndarray]
           ) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    p = params[prefix]
    a = {k[len(prefix) + 1:]: v for k, v in arrays.items() if k.startswith(prefix + ".")}
    return p, a


class MotionModel:
    """How a digit was written: latent trajectory, its GP in time, the map to joints and the DMP.

    Build with :meth:`learn`; restore with :meth:`from_state`.

    Attributes
    ----------
    isomap : TemporalIsomap
    transform : UnitSquareTransform
        Embedding -> unit square.
    x : ndarray of shape (n_samples, 2)
        The normalised latent trajectory (training inputs of ``map``).
    gp : LatentGP
    map : LatentToJoint
    dmp : DMP
        Fitted to ``reconstruct(t)``.
    t : ndarray of shape (n_samples,)
        Demonstration time stamps (s).
    """

    def __init__(self, *, isomap: TemporalIsomap, transform: UnitSquareTransform, x: np.ndarray,
                 gp: LatentGP, map: LatentToJoint, dmp: DMP, t: np.ndarray, gp_index: np.ndarray) -> None:
        self.isomap = isomap
        self.transform = transform
        self.x = x
        self.gp = gp
        self.map = map
        self.dmp = dmp
        self.t = t
        self.gp_index = gp_index

    @classmethod
    def learn(cls, t: Any, theta: Any, *, s: int = 5, n_basis: int = 25, dmp_basis: int = 100,
              keep_aspect: bool = False, map_inputs: str = "gp", gp_max_samples: int = 400,
              gp_kwargs: dict[str, Any] | None = None, map_kwargs: dict[str, Any] | None = None,
              dmp_kwargs: dict[str, Any] | None = None) -> "MotionModel":
        """Learn the motion model of one demonstration.

        Parameters
        ----------
        t : array-like of shape (n_samples,)
            Strictly increasing time stamps (s).
        theta : array-like of shape (n_samples, n_joints)
            Joint angles (rad).
        s : int
            Temporal neighbourhood of the ISOMAP, in samples (eq. 5).
        n_basis : int
            R of the RBF map (a perfect square).
        dmp_basis : int
            Basis functions of the DMP's forcing term.
        keep_aspect : bool
            Passed to :func:`normalise_unit_square` (the paper: False, per axis).
        map_inputs : {"gp", "isomap"}
            Latent points W is fitted on: "isomap" = the normalised embedding itself (the paper's
            wording); "gp" = the GP posterior mean at the training times, i.e. the very inputs
            :meth:`reconstruct` will feed the map. "gp" is the default because the embedding's short
            second axis is jagged sample to sample; the GP smooths it, and a map fitted on the raw
            points then sees different inputs at reconstruction time (measured: see the report).
        gp_max_samples : int
            The GP is conditioned on at most this many samples, evenly spaced in time (its cost is
            O(n^3) time and O(n^2) memory; x(t) is smooth at 100 Hz).
        gp_kwargs, map_kwargs, dmp_kwargs : dict or None
            Extra arguments of :class:`LatentGP`, :class:`LatentToJoint`, :class:`DMP`.

        Returns
        -------
        MotionModel
        """
        theta = check_array(theta, name="theta", ndim=2, min_samples=4, owner="MotionModel.learn")
        t = check_time(t, n=theta.shape[0], owner="MotionModel.learn")
        if map_inputs not in ("gp", "isomap"):
            raise ValueError(f"MotionModel.learn: map_inputs must be 'gp' or 'isomap'; got {map_inputs!r}.")
        iso = TemporalIsomap(s=s).fit(theta, t)  # eq. (5)
        x, tf = normalise_unit_square(iso.embedding_, keep_aspect=keep_aspect)
        n = t.shape[0]
        idx = (np.unique(np.linspace(0, n - 1, gp_max_samples).round().astype(int))
               if n > gp_max_samples else np.arange(n))
        gp = LatentGP(**(gp_kwargs or {})).fit(t[idx], x[idx])  # eq. (14)-(20)
        x_map = gp.predict(t) if map_inputs == "gp" else x
        mp = LatentToJoint(n_basis=n_basis, **(map_kwargs or {})).fit(x_map, theta)  # eq. (7)-(13)
        model = cls(isomap=iso, transform=tf, x=x, gp=gp, map=mp, dmp=DMP(n_basis=dmp_basis, **(dmp_kwargs or {})),
                    t=t, gp_index=idx)
        model.map_inputs = map_inputs
        model.dmp.fit(t, model.reconstruct(t))  # eq. (22)-(26) on the reconstructed trajectory
        return model

    def latent(self, t_query: Any) -> np.ndarray:
        """GP mean of the latent trajectory, shape (M, 2), at times ``t_query`` (s)."""
        return self.gp.predict(t_query)

    def reconstruct(self, t_query: Any) -> np.ndarray:
        """Joint angles (M, n_joints) at ``t_query`` (M,): the GP mean pushed through W Phi(z)."""
        return self.map.predict(self.gp.predict(t_query))

    # --- long-term memory -------------------------------------------------------------------------
    def to_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """``(params, arrays)``: parts prefixed ``isomap.``, ``transform.``, ``gp.``, ``map.``, ``dmp.``."""
        params: dict[str, Any] = {"kind": "MotionModel", "version": 1,
                                  "map_inputs": getattr(self, "map_inputs", "gp")}
        arrays: dict[str, np.ndarray] = {"x": self.x.copy(), "t": self.t.copy(), "gp_index": self.gp_index.copy()}
        for name, part in (("isomap", self.isomap), ("transform", self.transform), ("gp", self.gp),
                           ("map", self.map), ("dmp", self.dmp)):
            p, a = part.to_state()
            params[name] = p
            arrays.update({f"{name}.{k}": v for k, v in a.items()})
        return params, arrays

    @classmethod
    def from_state(cls, params: dict[str, Any], arrays: dict[str, np.ndarray]) -> "MotionModel":
        """Rebuild from :meth:`to_state` output (bit-identical predictions)."""
        if params.get("kind") != "MotionModel":
            raise ValueError(f"MotionModel.from_state: expected a MotionModel state; got kind={params.get('kind')!r}.")
        model = cls(isomap=TemporalIsomap.from_state(*_split("isomap", params, arrays)),
                    transform=UnitSquareTransform.from_state(*_split("transform", params, arrays)),
                    x=np.array(arrays["x"], dtype=np.float64),
                    gp=LatentGP.from_state(*_split("gp", params, arrays)),
                    map=LatentToJoint.from_state(*_split("map", params, arrays)),
                    dmp=DMP.from_state(*_split("dmp", params, arrays)),
                    t=np.array(arrays["t"], dtype=np.float64),
                    gp_index=np.array(arrays["gp_index"], dtype=np.int64))
        model.map_inputs = params["map_inputs"]
        return model


class KnowledgeModel:
    """What was written: the spatial ISOMAP of the pen-down joint samples (eq. 1-4).

    Attributes
    ----------
    isomap : SpatialIsomap
    embedding_ : ndarray of shape (n_pen_down, 2)
    embedding01_ : ndarray of shape (n_pen_down, 2)
        Normalised to the unit square keeping the aspect ratio (the shape is what is recognised).
    transform : UnitSquareTransform
    """

    def __init__(self, *, isomap: SpatialIsomap, embedding01: np.ndarray, transform: UnitSquareTransform) -> None:
        self.isomap = isomap
        self.embedding_ = isomap.embedding_
        self.embedding01_ = embedding01
        self.transform = transform

    @classmethod
    def learn(cls, theta: Any, *, pen_down: Any = None, keep_aspect: bool = True,
              **isomap_kwargs: Any) -> "KnowledgeModel":
        """Learn the knowledge model.

        Parameters
        ----------
        theta : array-like of shape (n_samples, n_joints)
            Joint angles (rad) of the demonstration.
        pen_down : array-like of shape (n_samples,), bool, or None
            Keep only these samples (the ink); None = all samples.
        keep_aspect : bool
            Normalisation of ``embedding01_`` (True: uniform scale, the digit's proportions kept).
        **isomap_kwargs
            ``n_neighbors`` / ``radius`` of :class:`SpatialIsomap`.
        """
        theta = check_array(theta, name="theta", ndim=2, min_samples=4, owner="KnowledgeModel.learn")
        if pen_down is not None:
            mask = np.asarray(pen_down)
            if mask.shape != (theta.shape[0],) or mask.dtype != bool:
                raise ValueError(f"KnowledgeModel.learn: pen_down must be a bool array of shape "
                                 f"({theta.shape[0]},); got dtype {mask.dtype} shape {mask.shape}.")
            theta = theta[mask]
        iso = SpatialIsomap(**isomap_kwargs).fit(theta)
        Y01, tf = normalise_unit_square(iso.embedding_, keep_aspect=keep_aspect)
        return cls(isomap=iso, embedding01=Y01, transform=tf)

    def to_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """``(params, arrays)``: parts prefixed ``isomap.`` and ``transform.``."""
        p, a = self.isomap.to_state()
        tp, ta = self.transform.to_state()
        arrays = {f"isomap.{k}": v for k, v in a.items()}
        arrays.update({f"transform.{k}": v for k, v in ta.items()})
        arrays["embedding01_"] = self.embedding01_.copy()
        return {"kind": "KnowledgeModel", "version": 1, "isomap": p, "transform": tp}, arrays

    @classmethod
    def from_state(cls, params: dict[str, Any], arrays: dict[str, np.ndarray]) -> "KnowledgeModel":
        """Rebuild from :meth:`to_state` output."""
        if params.get("kind") != "KnowledgeModel":
            raise ValueError(f"KnowledgeModel.from_state: expected a KnowledgeModel state; got "
                             f"kind={params.get('kind')!r}.")
        return cls(isomap=SpatialIsomap.from_state(*_split("isomap", params, arrays)),
                   embedding01=np.array(arrays["embedding01_"], dtype=np.float64),
                   transform=UnitSquareTransform.from_state(*_split("transform", params, arrays)))


# keep the name importable for callers catching it from here
NotFittedError = NotFittedError
