"""A body's kinematics with Pinocchio, from THE SAME MJCF MuJoCo simulates.

Pinocchio style: a constant ``pin.Model`` built once (:func:`build_model`), a scratch ``pin.Data`` made from it
(``model.createData()``), and free functions ``f(model, data, q)``. Configurations move with
``pin.integrate(model, q, v)``, never ``q + v``.

Pinocchio's MJCF parser reads the arm directly (only the first body tree of the worldbody, which is why a
body's MJCF puts the arm first); its sites become operational frames, the body's tool site among them. Bodies
with several joints become composite joints with the same ``nq = nv`` as MuJoCo. :func:`build_model` names the
tool frame on the model (``tool_frame_id``), so the free functions need only the model.

What only MuJoCo's compiler knows of the MJCF (masses and inertias from the geoms, the work surfaces' poses) is
compiled once per MJCF and kept in a cache (:func:`mujoco_compiled`), so that a process that only needs the
kinematics (the routine loop) never imports MuJoCo.
"""

from __future__ import annotations

import hashlib
import logging
import os
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from .spec import BodyError, BodySpec

__all__ = [
    "InverseKinematicsError",
    "build_model",
    "mujoco_compiled",
    "surface_placement",
    "tool_frame_id",
    "tool_placement",
    "tool_position",
    "tool_jacobian",
    "inverse_kinematics",
    "inverse_kinematics_batch",
    "inverse_kinematics_path",
    "dls_step",
]

_ERR_IK = (
    "inverse kinematics did not converge for the {what} target {target}: residual {res:.3g} "
    "(position {pos_mm:.3f} mm, orientation {rot_deg:.3f} deg) after {iters} iterations, "
    "expected below {tol:.1e}; the target is probably out of reach or beyond the joint limits: "
    "move it towards the surface's reach or pass a closer q0."
)
_ERR_TARGET = "target must be a pin.SE3 (pose) or an array of shape (3,) (position, m), got {got}."
_ERR_SITE = "{path}: no site named {site!r} (sites: {known})"

log = logging.getLogger("isac.body")

#: the arrays :func:`mujoco_compiled` keeps of MuJoCo's compiled model (bump :data:`_COMPILED_FORMAT` to change them)
_COMPILED_ARRAYS = ("body_mass", "body_ipos", "body_iquat", "body_inertia", "jnt_bodyid", "dof_damping",
                    "site_xpos", "site_xmat")
_COMPILED_FORMAT = 1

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


def _cache_dir() -> Path:
    """``$XDG_CACHE_HOME/isac/bodies`` (``~/.cache/isac/bodies``): where :func:`mujoco_compiled` keeps its files."""
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "isac" / "bodies"


def _sources_digest(path: Path) -> str:
    """A digest of what MuJoCo compiles: every file of the MJCF's folder (its includes, meshes and textures are
    there, or beside it) and MuJoCo's version (read from the installed package's metadata, not by importing it)."""
    try:
        mj_version = version("mujoco")
    except PackageNotFoundError:
        mj_version = "?"
    h = hashlib.sha256(f"{_COMPILED_FORMAT} mujoco {mj_version} {path.name}".encode())
    for f in sorted(path.parent.rglob("*")):
        if f.is_file() and "__pycache__" not in f.parts and f.suffix != ".pyc":
            h.update(str(f.relative_to(path.parent)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:24]


def mujoco_compiled(path: str | Path) -> dict[str, NDArray]:
    """What MuJoCo's compiler makes of the MJCF at ``path``, as arrays named as in ``mujoco.MjModel`` (bodies'
    masses and inertias, joints' bodies, dofs' damping; sites' world poses at the model's reference configuration:
    ``site_xpos``, ``site_xmat`` from ``mj_kinematics``), plus ``names.joint`` and ``names.site``.

    Compiled once and kept in :func:`_cache_dir`, under a digest of the MJCF's folder and MuJoCo's version: a
    changed file or another MuJoCo compiles it again. Only a miss imports MuJoCo."""
    path = Path(path)
    cached = _cache_dir() / f"{path.stem}-{_sources_digest(path)}.npz"
    try:
        with np.load(cached, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, KeyError):
        pass  # not there yet, or unreadable: compile
    import mujoco  # local: only a cache miss needs the compiler

    m = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    out = {k: np.array(getattr(m, k) if hasattr(m, k) else getattr(d, k)) for k in _COMPILED_ARRAYS}
    out["names.joint"] = np.array([m.joint(i).name for i in range(m.njnt)], dtype=str)
    out["names.site"] = np.array([m.site(i).name for i in range(m.nsite)], dtype=str)
    try:
        cached.parent.mkdir(parents=True, exist_ok=True)
        tmp = cached.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez(tmp, **out)
        os.replace(tmp, cached)  # whole or not at all, whoever compiles it at the same time
    except OSError as exc:  # a read-only home: compiled again next time, said once here
        log.warning("could not keep MuJoCo's compiled %s in %s (%s): it is compiled at every start", path.name,
                    cached.parent, exc)
    return out


def _quat_matrix(q: NDArray) -> NDArray:
    """The rotation matrix of a unit quaternion (w, x, y, z), as ``mju_quat2Mat``."""
    return pin.Quaternion(float(q[0]), float(q[1]), float(q[2]), float(q[3])).normalized().matrix()


def _inertias_from_mujoco(model: pin.Model, path: Path) -> None:
    """Give the Pinocchio model the masses and inertias MuJoCo compiles from the same MJCF.

    The MJCF gives geom masses and ``inertiafromgeom``; Pinocchio's parser does not compute inertias from
    geoms (it reads almost-zero bodies), which is harmless for kinematics but wrong for the inverse dynamics
    the tracker's feed-forward needs. MuJoCo's compiled ``body_mass``/``body_ipos``/``body_inertia`` are
    the one source (:func:`mujoco_compiled`); each Pinocchio joint (the shoulder's three hinges are one composite
    joint) carries its MuJoCo body, whose frame is the joint's frame (the joints sit at their bodies' origins). The
    joints' damping (``model.damping``) is MuJoCo's too: the tracker adds it to its torque feed-forward.
    """
    mj = mujoco_compiled(path)
    joints = {str(n): i for i, n in enumerate(mj["names.joint"])}
    for jid in range(1, model.njoints):
        name = model.names[jid].removeprefix("Composite_")
        # the parser names a composite joint after its first hinge; find the body of that hinge
        if name not in joints:
            continue
        body = int(mj["jnt_bodyid"][joints[name]])
        R = _quat_matrix(mj["body_iquat"][body])
        I = R @ np.diag(mj["body_inertia"][body]) @ R.T
        model.inertias[jid] = pin.Inertia(float(mj["body_mass"][body]), mj["body_ipos"][body].copy(), I)
    # the joints' passive damping, as MuJoCo simulates it (the tracker adds it to its torque feed-forward)
    model.damping[:] = mj["dof_damping"][: model.nv]


def surface_placement(spec: BodySpec, surface: str | None = None) -> pin.SE3:
    """Placement ``oMsurface`` of a work surface's frame (default: the body's first) in the world.

    A surface is not part of the kinematic tree Pinocchio builds, so its pose is read from MuJoCo's compiled
    model of the same MJCF (static, independent of q; :func:`mujoco_compiled`).
    """
    mj = mujoco_compiled(spec.mjcf)
    site = spec.surface(surface).site
    names = [str(n) for n in mj["names.site"]]
    if site not in names:
        raise BodyError(_ERR_SITE.format(path=spec.mjcf, site=site, known=", ".join(names)))
    sid = names.index(site)
    return pin.SE3(mj["site_xmat"][sid].reshape(3, 3).copy(), mj["site_xpos"][sid].copy())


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


_REVOLUTE_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}


def _hinge_jacobian(p: NDArray, axes: list[NDArray], origins: list[NDArray], ivs: list[int], nv: int) -> NDArray:
    """(N, 6, nv) world-aligned Jacobians of the points ``p`` (N, 3) of a chain of hinges: each hinge ``iv`` with
    its axis and a point on it, (N, 3) each, gives the linear velocity ``a x (p - o)`` and the angular ``a``."""
    J = np.zeros((len(p), 6, nv))
    for a, o, iv in zip(axes, origins, ivs):
        r = p - o
        J[:, 0, iv] = a[:, 1] * r[:, 2] - a[:, 2] * r[:, 1]
        J[:, 1, iv] = a[:, 2] * r[:, 0] - a[:, 0] * r[:, 2]
        J[:, 2, iv] = a[:, 0] * r[:, 1] - a[:, 1] * r[:, 0]
        J[:, 3:, iv] = a
    return J


class _ToolChain:
    """The revolute joints from the world to the tool frame of a :func:`build_model` model, as arrays: the tool's
    pose and Jacobian for many configurations at once (numpy over the rows; the same placements and axes
    Pinocchio composes, so the same numbers to rounding). ``None`` from :meth:`of` when a joint on the way is not
    a plain revolute one (a hinge about a fixed axis, as the MJCF parser builds an arm)."""

    def __init__(self, steps: list[tuple[NDArray, NDArray, NDArray | None, int]], R_f: NDArray, p_f: NDArray,
                 nv: int) -> None:
        self.steps, self.R_f, self.p_f, self.nv = steps, R_f, p_f, nv
        # every placement a pure translation and every hinge about a frame axis (as the MJCF parser builds an arm
        # of hinges): the frames' columns turn two at a time (_aligned); else Rodrigues' formula on matrices
        self.aligned = all(np.allclose(R, np.eye(3), rtol=0.0, atol=1e-15) for R, _, _, _ in steps) and all(
            a is None or np.count_nonzero(a) == 1 for _, _, a, _ in steps) and np.allclose(R_f, np.eye(3), atol=1e-15)
        # the aligned chain's plan: per step its translation's nonzero components and its hinge (axis, sign, dof)
        self._plan = [([(int(i), float(p[i])) for i in np.flatnonzero(p)],
                       None if a is None else (int(np.flatnonzero(a)[0]), float(a[np.flatnonzero(a)[0]]), iv))
                      for _, p, a, iv in steps] if self.aligned else []
        self._tool_shift = [(int(i), float(p_f[i])) for i in np.flatnonzero(p_f)]
        # each hinge's [a]x and [a]x^2 (Rodrigues' formula), made once
        self.skews = [None if a is None else (lambda K: (K, K @ K))(
            np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])) for _, _, a, _ in steps]

    def _aligned(self, q: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
        """:meth:`placement_and_jacobian` of a chain of translations and hinges about frame axes: the frame kept as
        its three columns (N, 3) each, a hinge about axis i turning columns i+1 and i+2."""
        N = len(q)
        cols = [np.zeros((N, 3)) for _ in range(3)]
        for i in range(3):
            cols[i][:, i] = 1.0
        p = np.zeros((N, 3))
        axes, origins, ivs = [], [], []
        for shift, hinge in self._plan:
            for i, v in shift:
                p = p + cols[i] * v
            if hinge is None:
                continue
            i, sign, iv = hinge
            axes.append(cols[i] * sign)
            origins.append(p)
            ivs.append(iv)
            th = q[:, iv] * sign
            c, s_ = np.cos(th)[:, None], np.sin(th)[:, None]
            j, k = (i + 1) % 3, (i + 2) % 3
            cols[j], cols[k] = c * cols[j] + s_ * cols[k], c * cols[k] - s_ * cols[j]
        for i, v in self._tool_shift:
            p = p + cols[i] * v
        return p, np.stack(cols, axis=2), _hinge_jacobian(p, axes, origins, ivs, self.nv)

    @classmethod
    def of(cls, model: pin.Model) -> "_ToolChain | None":
        try:
            return model._isac_tool_chain  # made once per model (the model is constant)
        except AttributeError:
            pass
        chain = cls._build(model)
        model._isac_tool_chain = chain
        return chain

    @classmethod
    def _build(cls, model: pin.Model) -> "_ToolChain | None":
        frame = model.frames[_frame_id(model)]
        joints = []
        j = frame.parentJoint
        while j > 0:
            joints.append(j)
            j = model.parents[j]
        steps: list[tuple[NDArray, NDArray, NDArray | None, int]] = []
        for j in reversed(joints):
            jm = model.joints[j]
            pl = model.jointPlacements[j]
            steps.append((pl.rotation.copy(), pl.translation.copy(), None, -1))
            if jm.shortname() == "JointModelComposite":
                comp = jm.extract()
                subs = list(zip(comp.joints, comp.jointPlacements))
            else:
                subs = [(jm, pin.SE3.Identity())]
            iv = jm.idx_v
            for sub, spl in subs:
                name = sub.shortname()
                if name in _REVOLUTE_AXES:
                    axis = np.array(_REVOLUTE_AXES[name])
                elif name == "JointModelRevoluteUnaligned":
                    axis = np.asarray(sub.extract().axis, dtype=float).copy()
                else:
                    return None
                steps.append((spl.rotation.copy(), spl.translation.copy(), axis / np.linalg.norm(axis), iv))
                iv += 1
        return cls(steps, frame.placement.rotation.copy(), frame.placement.translation.copy(), model.nv)

    def placement_and_jacobian(self, q: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
        """Tool positions (N, 3), rotations (N, 3, 3) and LOCAL_WORLD_ALIGNED Jacobians (N, 6, nv) at q (N, nq)."""
        if self.aligned:
            return self._aligned(q)
        N = len(q)

        def right(R: NDArray, M: NDArray) -> NDArray:  # R[n] @ M for every n, as one (3N, 3) product
            return (R.reshape(-1, 3) @ M).reshape(R.shape[:-1] + M.shape[1:])

        R = np.tile(np.eye(3), (N, 1, 1))
        p = np.zeros((N, 3))
        axes, origins, cols = [], [], []
        for (R_pl, p_pl, axis, iv), sk in zip(self.steps, self.skews):
            p = p + right(R, p_pl[:, None])[..., 0]  # the placement (R_pl, p_pl) in the frame so far
            R = right(R, R_pl)
            if sk is None:
                continue
            axes.append(right(R, axis[:, None])[..., 0])
            origins.append(p)
            cols.append(iv)
            # the hinge's rotation by q about its axis (Rodrigues): R (I + sin q [a]x + (1 - cos q) [a]x^2)
            th = q[:, iv]
            R = R + np.sin(th)[:, None, None] * right(R, sk[0]) + (1.0 - np.cos(th))[:, None, None] * right(R, sk[1])
        p_t = p + right(R, self.p_f[:, None])[..., 0]
        R_t = right(R, self.R_f)
        return p_t, R_t, _hinge_jacobian(p_t, axes, origins, cols, self.nv)


def _log3_rows(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """``pin.log3`` of every rotation of R (N, 3, 3): rotation vectors (N, 3) (rows near a half turn by Pinocchio)."""
    v = np.stack((R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]), axis=-1)  # 2 sin(th) u
    th = np.arccos(np.clip((R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2] - 1.0) / 2.0, -1.0, 1.0))
    small = th < 1e-4
    # th / (2 sin th), its series where th is small (only the factor loses digits there: v keeps them)
    f = np.where(small, 0.5 + th**2 / 12.0, th / (2.0 * np.sin(np.where(small, 1.0, th))))
    out = f[:, None] * v
    for i in np.flatnonzero(th > np.pi - 1e-3):  # v vanishes at a half turn: Pinocchio's log3 handles it
        out[i] = pin.log3(R[i])
    return out


def _moves_by_addition(model: pin.Model) -> bool:
    """Whether ``pin.integrate(model, q, v)`` is ``q + v``: every joint on the way to the tool a plain hinge
    (:class:`_ToolChain`), and no other joint (nq = nv = the chain's); an arm as Pinocchio's MJCF parser builds it."""
    chain = _ToolChain.of(model)
    return chain is not None and model.nq == model.nv == sum(a is not None for _, _, a, _ in chain.steps)


def inverse_kinematics_batch(
    model: pin.Model,
    data: pin.Data,
    p_des: ArrayLike,
    R_des: ArrayLike,
    q0: ArrayLike,
    *,
    max_iter: int = 200,
    tol: float = 1e-7,
    damping: float = 1e-6,
    orientation_weight: float = 0.1,
    clip_to_limits: bool = True,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Solve N pose targets at once: :func:`inverse_kinematics` (6-D task) on every row, its linear algebra batched.

    Each row runs the same damped Gauss-Newton iteration as :func:`inverse_kinematics` from its own initial guess
    and stops when its residual is below ``tol``; one iteration evaluates the kinematics of the rows still running
    (Pinocchio, one call a row) and solves all their steps in one batched LAPACK call.

    Parameters
    ----------
    p_des : array-like of shape (N, 3)
        Target tool positions in the world, m.
    R_des : array-like of shape (3, 3) or (N, 3, 3)
        Target tool orientation(s) in the world.
    q0 : array-like of shape (N, n_joints) or (n_joints,)
        Initial guesses, rad (one for every row, or one for all).
    max_iter, tol, damping, orientation_weight, clip_to_limits
        As :func:`inverse_kinematics`.

    Returns
    -------
    q : ndarray of shape (N, n_joints)
        Joint angles, rad (a row that did not converge holds its best iterate).
    residual : ndarray of shape (N,)
        Final residual norm of each row (position m, orientation rad, stacked); a row converged where it is below
        ``tol``. Nothing is raised: the caller decides what an unconverged row means.
    """
    fid = _frame_id(model)
    p = np.asarray(p_des, dtype=float).reshape(-1, 3)
    N = len(p)
    R_des = np.asarray(R_des, dtype=float)
    one_R = R_des.shape == (3, 3)  # one orientation for every row (a tool held as it is): a (3N, 3) product
    Rd = np.broadcast_to(R_des, (N, 3, 3))
    q = np.array(np.broadcast_to(np.asarray(q0, dtype=float), (N, model.nq)))
    res = np.full(N, np.inf)
    if N == 0:
        return q, res
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    add = _moves_by_addition(model)
    w = np.array([1.0, 1.0, 1.0, orientation_weight, orientation_weight, orientation_weight])
    lam = damping * np.eye(6)
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    chain = _ToolChain.of(model)
    active = np.arange(N)
    for _ in range(max_iter):  # as inverse_kinematics: evaluate, stop if converged, else step
        if chain is not None and len(active) >= 8:  # the whole batch in numpy (a few rows: Pinocchio's calls)
            pos, rot, J = chain.placement_and_jacobian(q[active])
        else:  # Pinocchio, a row at a time
            J = np.empty((len(active), 6, model.nv))
            pos, rot = np.empty((len(active), 3)), np.empty((len(active), 3, 3))
            for r, i in enumerate(active):
                J[r] = pin.computeFrameJacobian(model, data, q[i], fid, lwa)  # also places the tool frame
                H = data.oMf[fid].homogeneous
                pos[r], rot[r] = H[:3, 3], H[:3, :3]
        e = np.empty((len(active), 6))
        e[:, :3] = p[active] - pos
        # R_des R^T of every row
        err_R = ((rot.reshape(-1, 3) @ R_des.T).reshape(-1, 3, 3).transpose(0, 2, 1) if one_R
                 else Rd[active] @ rot.transpose(0, 2, 1))
        e[:, 3:] = _log3_rows(err_R)
        res[active] = np.linalg.norm(e, axis=1)
        run = res[active] >= tol
        active, e, J = active[run], e[run], J[run]
        if not active.size:
            break
        Jw = J * w[None, :, None]
        y = np.linalg.solve(Jw @ Jw.transpose(0, 2, 1) + lam, (e * w)[..., None])[..., 0]
        dq = np.einsum("nji,nj->ni", Jw, y)  # Jw^T y
        if add:
            qn = q[active] + dq
        else:
            qn = np.stack([pin.integrate(model, q[i], dq[j]) for j, i in enumerate(active)])
        q[active] = np.clip(qn, lo, hi) if clip_to_limits else qn
    return q, res


def _pose_error(model: pin.Model, data: pin.Data, q: NDArray, p_des: NDArray, R_des: NDArray) -> NDArray:
    """The 6-D error (position m, orientation rad) :func:`inverse_kinematics` measures at q."""
    oMf = tool_placement(model, data, q)
    return np.r_[p_des - oMf.translation, pin.log3(R_des @ oMf.rotation.T)]


def inverse_kinematics_path(
    model: pin.Model,
    data: pin.Data,
    p_des: ArrayLike,
    R_des: ArrayLike,
    q0: ArrayLike,
    *,
    seed_every: int = 16,
    **kwargs: float | int | bool,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """IK along a path: the tool at the points ``p_des`` in order, each solution continuing from the one before.

    The continuation a warm-started loop of :func:`inverse_kinematics` makes (which branch of the arm's IK the
    path stays on), at a fraction of its cost: every ``seed_every``-th point (and the last) is solved first, in
    the same way, recursively, down to a few points solved in order, each from the previous answer (the first from
    ``q0``); every other point then starts from the joint angles interpolated between the answers around it and
    all of them are solved together by :func:`inverse_kinematics_batch` (a Newton step or two each).

    Parameters
    ----------
    p_des : array-like of shape (N, 3)
        The path's tool positions, world, m, in the order travelled.
    R_des : array-like of shape (3, 3)
        The tool's orientation along it.
    q0 : array-like of shape (n_joints,)
        Joint angles to continue from (the arm's now), rad.
    seed_every : int, default 16
        Spacing of the points solved before the others, at every level.
    **kwargs
        ``max_iter``, ``tol``, ``damping``, ``orientation_weight``, ``clip_to_limits`` of
        :func:`inverse_kinematics_batch`.

    Returns
    -------
    q : ndarray of shape (N, n_joints)
    residual : ndarray of shape (N,)
        As :func:`inverse_kinematics_batch`: nothing is raised; a row at or above ``tol`` did not converge (the
        continuation goes on from its best iterate).
    """
    p = np.asarray(p_des, dtype=float).reshape(-1, 3)
    N = len(p)
    s = max(2, int(seed_every))
    if N <= s:
        q = np.empty((N, model.nq))
        res = np.full(N, np.inf)
        qi = np.asarray(q0, dtype=float)
        R = np.asarray(R_des, dtype=float)
        for i in range(N):  # in order, each from the answer before (one row: the scalar solver is the cheaper)
            try:
                qi = inverse_kinematics(model, data, pin.SE3(R, p[i]), qi, **kwargs)
                ri = float(np.linalg.norm(_pose_error(model, data, qi, p[i], R)))
            except InverseKinematicsError as exc:
                qi, ri = exc.q, exc.residual
            q[i], res[i] = qi, ri
        return q, res
    seeds = np.unique(np.r_[np.arange(0, N, s), N - 1])
    q = np.empty((N, model.nq))
    res = np.empty(N)
    q[seeds], res[seeds] = inverse_kinematics_path(model, data, p[seeds], R_des, q0, seed_every=s, **kwargs)
    rest = np.setdiff1d(np.arange(N), seeds)
    # the answers around each point, interpolated by index (a path's points are about evenly spaced)
    guess = np.stack([np.interp(rest, seeds, q[seeds, j]) for j in range(model.nq)], axis=1)
    q[rest], res[rest] = inverse_kinematics_batch(model, data, p[rest], R_des, guess, **kwargs)
    return q, res
