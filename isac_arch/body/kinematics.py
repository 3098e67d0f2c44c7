"""A body's kinematics with Pinocchio, from THE SAME MJCF MuJoCo simulates.

Pinocchio style: a constant ``pin.Model`` built once (:func:`build_model`), a scratch ``pin.Data`` made from it
(``model.createData()``), and free functions ``f(model, data, q)``. Configurations move with
``pin.integrate(model, q, v)``, never ``q + v``.

Pinocchio's MJCF parser reads the arm directly (only the first body tree of the worldbody, which is why a
body's MJCF puts the arm first); its sites become operational frames, the body's tool site among them. Bodies
with several joints become composite joints with the same ``nq = nv`` as MuJoCo. :func:`build_model` names the
tool frame on the model (``tool_frame_id``), so the free functions need only the model.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from .spec import BodyError, BodySpec

__all__ = [
    "InverseKinematicsError",
    "build_model",
    "surface_placement",
    "tool_frame_id",
    "tool_placement",
    "tool_position",
    "tool_jacobian",
    "inverse_kinematics",
    "dls_step",
]

_ERR_IK = (
    "inverse kinematics did not converge for the {what} target {target}: residual {res:.3g} "
    "(position {pos_mm:.3f} mm, orientation {rot_deg:.3f} deg) after {iters} iterations, "
    "expected below {tol:.1e}; the target is probably out of reach or beyond the joint limits: "
    "move it towards the surface's reach or pass a closer q0."
)
_ERR_TARGET = "target must be a pin.SE3 (pose) or an array of shape (3,) (position, m), got {got}."

class InverseKinematicsError(RuntimeError):
    """The IK iteration did not reach the target (out of reach or beyond the joint limits)."""

    def __init__(self, message: str, q: NDArray[np.float64], residual: float) -> None:
        super().__init__(message)
        #: best configuration reached, shape (n_joints,)
        self.q = q
        #: final residual norm (position m, orientation rad, stacked)
        self.residual = residual


def build_model(spec: BodySpec) -> pin.Model:
    """Build the constant Pinocchio model of the body's arm from its MJCF.

    Parameters
    ----------
    spec : BodySpec

    Returns
    -------
    pin.Model
        ``nq = nv = spec.n_joints``, with the tool site as an operational frame (:func:`tool_frame_id`); masses
        and inertias as MuJoCo compiles them (the tracker's inverse dynamics needs them).
    """
    path = Path(spec.mjcf)
    model = pin.buildModelFromMJCF(str(path))
    if model.nq != spec.n_joints or not model.existFrame(spec.tool):
        raise BodyError(
            f"{path}: Pinocchio read nq={model.nq} and tool frame {spec.tool!r} present="
            f"{model.existFrame(spec.tool)}; expected nq={spec.n_joints} with a site {spec.tool!r}. "
            "Keep the arm as the first body tree of <worldbody>."
        )
    _inertias_from_mujoco(model, path)
    model.name = spec.name
    model.tool_frame_id = model.getFrameId(spec.tool)  # the tool frame, named once (a copy must name it again)
    return model


def tool_frame_id(model: pin.Model) -> int:
    """The tool frame's id in a model made by :func:`build_model`."""
    try:
        return int(model.tool_frame_id)
    except AttributeError:
        raise ValueError("this pin.Model was not made by isac_arch.body.kinematics.build_model(spec): its tool "
                         "frame is not known") from None


def _inertias_from_mujoco(model: pin.Model, path: Path) -> None:
    """Give the Pinocchio model the masses and inertias MuJoCo compiles from the same MJCF.

    The MJCF gives geom masses and ``inertiafromgeom``; Pinocchio's parser does not compute inertias from
    geoms (it reads almost-zero bodies), which is harmless for kinematics but wrong for the inverse dynamics
    the tracker's feed-forward needs. MuJoCo's compiled ``body_mass``/``body_ipos``/``body_inertia`` are
    the one source; each Pinocchio joint (the shoulder's three hinges are one composite joint) carries
    its MuJoCo body, whose frame is the joint's frame (the joints sit at their bodies' origins). The joints'
    damping (``model.damping``) is MuJoCo's too: the tracker adds it to its torque feed-forward.
    """
    import mujoco

    mj = mujoco.MjModel.from_xml_path(str(path))
    for jid in range(1, model.njoints):
        name = model.names[jid].removeprefix("Composite_")
        # the parser names a composite joint after its first hinge; find the body of that hinge
        try:
            body = int(mj.jnt_bodyid[mj.joint(name).id])
        except KeyError:
            continue
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, mj.body_iquat[body])
        R = R.reshape(3, 3)
        I = R @ np.diag(mj.body_inertia[body]) @ R.T
        model.inertias[jid] = pin.Inertia(float(mj.body_mass[body]), mj.body_ipos[body].copy(), I)
    # the joints' passive damping, as MuJoCo simulates it (the tracker adds it to its torque feed-forward)
    model.damping[:] = mj.dof_damping[: model.nv]


def surface_placement(spec: BodySpec, surface: str | None = None) -> pin.SE3:
    """Placement ``oMsurface`` of a work surface's frame (default: the body's first) in the world.

    A surface is not part of the kinematic tree Pinocchio builds, so its pose is read with MuJoCo's compiler
    from the same MJCF (static, independent of q).
    """
    import mujoco  # local: only this helper needs the compiler

    m = mujoco.MjModel.from_xml_path(str(spec.mjcf))
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    sid = m.site(spec.surface(surface).site).id
    return pin.SE3(d.site_xmat[sid].reshape(3, 3).copy(), d.site_xpos[sid].copy())


_frame_id = tool_frame_id


def tool_placement(model: pin.Model, data: pin.Data, q: ArrayLike) -> pin.SE3:
    """Pose ``oMtool`` of the tool frame in the world for joint angles q (n_joints,)."""
    fid = _frame_id(model)
    pin.framesForwardKinematics(model, data, np.asarray(q, dtype=float))
    return pin.SE3(data.oMf[fid])


def tool_position(model: pin.Model, data: pin.Data, q: ArrayLike) -> NDArray[np.float64]:
    """Tool positions in the world, m.

    Parameters
    ----------
    q : array-like of shape (n_joints,) or (N, n_joints)

    Returns
    -------
    ndarray of shape (3,) or (N, 3)
    """
    q_arr = np.asarray(q, dtype=float)
    fid = _frame_id(model)
    if q_arr.ndim == 1:
        pin.framesForwardKinematics(model, data, q_arr)
        return data.oMf[fid].translation.copy()
    out = np.empty((q_arr.shape[0], 3))
    for i, qi in enumerate(q_arr):
        pin.framesForwardKinematics(model, data, qi)
        out[i] = data.oMf[fid].translation
    return out


def tool_jacobian(model: pin.Model, data: pin.Data, q: ArrayLike) -> NDArray[np.float64]:
    """Jacobian of the tool frame, LOCAL_WORLD_ALIGNED, shape (6, n_joints).

    Rows 0-2: linear velocity of the tool point in world axes; rows 3-5: angular velocity
    in world axes (the same convention as MuJoCo's ``mj_jacSite``).
    """
    q_arr = np.asarray(q, dtype=float)
    pin.computeJointJacobians(model, data, q_arr)
    pin.updateFramePlacements(model, data)
    return pin.getFrameJacobian(model, data, _frame_id(model), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED).copy()


def dls_step(
    model: pin.Model,
    data: pin.Data,
    q: ArrayLike,
    p_des: ArrayLike,
    damping: float = 1e-2,
    gain: float = 1.0,
) -> NDArray[np.float64]:
    """One damped-least-squares step of the tool POSITION towards ``p_des``.

    3-D task, n joints. The article's eq. (38) is garbled as printed (its brackets and
    transposes do not type-check); what it means is the damped least-squares solution

        dq* = argmin_dq ||J dq - e||^2 + lambda^2 ||dq||^2,

    with J the (3, n) positional Jacobian and e = p_des - p(q). Setting the gradient to
    zero gives (J^T J + lambda^2 I_n) dq = J^T e, and by the push-through identity
    (J^T J + lambda^2 I_n)^-1 J^T = J^T (J J^T + lambda^2 I_3)^-1, so

        dq* = J^T (J J^T + lambda^2 I_3)^-1 e,

    solved here as a 3 x 3 system. lambda bounds the step near singularities; with
    lambda -> 0 it is the minimum-norm pseudo-inverse step. The step is integrated on the
    configuration space, q_next = integrate(q, gain * dq*).

    Parameters
    ----------
    q : array-like of shape (n_joints,)
        Current joint angles, rad.
    p_des : array-like of shape (3,)
        Desired tool position in the world, m.
    damping : float
        lambda, in metres (the units of e).
    gain : float
        Fraction of the step taken (1 = full Newton-like step).

    Returns
    -------
    ndarray of shape (n_joints,)
        Next joint angles (not clipped to the limits).
    """
    q_arr = np.asarray(q, dtype=float)
    J = tool_jacobian(model, data, q_arr)[:3]
    e = np.asarray(p_des, dtype=float) - data.oMf[_frame_id(model)].translation
    dq = J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(3), e)
    return pin.integrate(model, q_arr, gain * dq)


def inverse_kinematics(
    model: pin.Model,
    data: pin.Data,
    target: pin.SE3 | ArrayLike,
    q0: ArrayLike,
    *,
    max_iter: int = 200,
    tol: float = 1e-7,
    damping: float = 1e-6,
    orientation_weight: float = 0.1,
    clip_to_limits: bool = True,
) -> NDArray[np.float64]:
    """Solve for joint angles putting the tool at ``target``.

    Damped Gauss-Newton on the stacked error (world axes, LOCAL_WORLD_ALIGNED Jacobian):
    position e_p = p_des - p, orientation e_R = log3(R_des R^T) (the rotation still to do,
    as a world-axis rotation vector, first-order consistent with the angular rows of J).

    Parameters
    ----------
    target : pin.SE3 or array-like of shape (3,)
        Desired pose ``oMdes`` (6-D task) or position ``p_des`` in m (3-D task, the
        remaining degrees of freedom resolved by minimum-norm steps from q0).
    q0 : array-like of shape (n_joints,)
        Initial guess, rad.
    max_iter, tol : int, float
        Iteration cap and convergence threshold on the residual norm (m / rad).
    damping : float
        Levenberg-Marquardt damping lambda.
    orientation_weight : float
        Weight of the orientation rows (metres per radian) in the 6-D task.
    clip_to_limits : bool
        Clip each iterate to the joint limits (so the answer respects them).

    Returns
    -------
    ndarray of shape (n_joints,)
        Joint angles, rad.

    Raises
    ------
    InverseKinematicsError
        If the residual stays above ``tol`` (carries the best q and the residual).
    """
    fid = _frame_id(model)
    q = np.asarray(q0, dtype=float).copy()
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    if isinstance(target, pin.SE3):
        p_des, R_des, rows = target.translation, target.rotation, slice(0, 6)
    else:
        p_des = np.asarray(target, dtype=float)
        if p_des.shape != (3,):
            raise ValueError(_ERR_TARGET.format(got=f"shape {p_des.shape}"))
        R_des, rows = None, slice(0, 3)
    w = np.array([1.0, 1.0, 1.0, orientation_weight, orientation_weight, orientation_weight])[rows]
    res = np.inf
    e = np.zeros(6)
    for it in range(max_iter):
        J = tool_jacobian(model, data, q)[rows]
        oMf = data.oMf[fid]
        e[:3] = p_des - oMf.translation
        if R_des is not None:
            e[3:] = pin.log3(R_des @ oMf.rotation.T)
        err = e[rows]
        res = float(np.linalg.norm(err))
        if res < tol:
            return q
        Jw = J * w[:, None]
        dq = Jw.T @ np.linalg.solve(Jw @ Jw.T + damping * np.eye(len(w)), err * w)
        q = pin.integrate(model, q, dq)
        if clip_to_limits:
            q = np.clip(q, lo, hi)
    pos_mm = float(np.linalg.norm(e[:3]) * 1000.0)
    rot_deg = float(np.degrees(np.linalg.norm(e[3:]))) if R_des is not None else 0.0
    what = "pose" if R_des is not None else "position"
    tgt = np.round(np.asarray(p_des) * 1000.0, 2).tolist()
    raise InverseKinematicsError(
        _ERR_IK.format(what=what, target=f"{tgt} mm (world)", res=res, pos_mm=pos_mm, rot_deg=rot_deg,
                       iters=max_iter, tol=tol),
        q,
        res,
    )
