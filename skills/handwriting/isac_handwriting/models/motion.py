"""The two learned models of one demonstration: the motion model and the knowledge model (Sec. 3.2).

``MotionModel.learn`` chains TemporalIsomap (eq. 5) -> unit-square normalisation -> LatentGP x = f(t)
(eq. 14-20) -> LatentToJoint theta = W Phi(x) (eq. 7-13) -> DMP (eq. 22-26) fitted to the reconstructed
joint trajectory. ``KnowledgeModel.learn`` is the SpatialIsomap (eq. 1-4) of the pen-down samples.
Both serialise to ``(params, arrays)`` for long-term memory.

Both are scikit-learn estimators: ``MotionModel(s=5).fit(t, theta)`` is a regressor of the joint angles on
time (``predict(t)`` is the reconstruction), ``KnowledgeModel(reference=R).fit(theta, pen_down=c)`` a
transformer of joint samples into the knowledge model's unit square. ``learn`` (a classmethod, the
original entry point) is kept: ``MotionModel.learn(t, theta, **params)`` is ``MotionModel(**params).fit(t, theta)``.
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
from sklearn.base import BaseEstimator, ClassNamePrefixFeaturesOutMixin, MultiOutputMixin, RegressorMixin, \
    TransformerMixin
from sklearn.utils.validation import validate_data

from ._validation import NotFittedError, check_is_fitted, check_time

__all__ = ["MotionModel", "KnowledgeModel"]

_PARTS = ("isomap", "gp", "map", "dmp")


def _split(prefix: str, params: dict[str, Any], arrays: dict[str, np.ndarray]
           ) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    p = params[prefix]
    a = {k[len(prefix) + 1:]: v for k, v in arrays.items() if k.startswith(prefix + ".")}
    return p, a


class MotionModel(MultiOutputMixin, RegressorMixin, BaseEstimator):
    """How a digit was written: latent trajectory, its GP in time, the map to joints and the DMP.

    Fit with ``MotionModel(**params).fit(t, theta)`` (or :meth:`learn`); restore with :meth:`from_state`.

    Parameters
    ----------
    s : int, default=5
        Temporal neighbourhood of the ISOMAP, in samples (eq. 5).
    n_basis : int, default=25
        R of the RBF map (a perfect square).
    dmp_basis : int, default=100
        Basis functions of the DMP's forcing term.
    keep_aspect : bool, default=False
        Passed to :func:`normalise_unit_square` (the paper: False, per axis).
    map_inputs : {"gp", "isomap"}, default="gp"
        Latent points W is fitted on: "isomap" = the normalised embedding itself (the paper's wording);
        "gp" = the GP posterior mean at the training times, i.e. the very inputs :meth:`reconstruct` will
        feed the map. "gp" is the default because the embedding's short second axis is jagged sample to
        sample; the GP smooths it, and a map fitted on the raw points then sees different inputs at
        reconstruction time.
    gp_max_samples : int, default=400
        The GP is conditioned on at most this many samples, evenly spaced in time (its cost is O(n^3) time
        and O(n^2) memory; x(t) is smooth at 100 Hz).
    gp_kwargs, map_kwargs, dmp_kwargs : dict or None, default=None
        Extra parameters of :class:`LatentGP`, :class:`LatentToJoint`, :class:`DMP`.

    Attributes
    ----------
    isomap_ : TemporalIsomap
    unit_square_ : UnitSquareTransform
        Embedding -> unit square.
    x_ : ndarray of shape (n_samples, 2)
        The normalised latent trajectory (training inputs of ``map_`` with ``map_inputs="isomap"``).
    gp_ : LatentGP
    map_ : LatentToJoint
    dmp_ : DMP
        Fitted to ``reconstruct(t)``.
    t_ : ndarray of shape (n_samples,)
        Demonstration time stamps (s).
    gp_index_ : ndarray of int
        The samples the GP is conditioned on.

    The fitted parts are also readable without the underscore (``model.gp``, ``model.x``, ...), the names of
    the first version.
    """

    _FITTED = {"isomap": "isomap_", "transform": "unit_square_", "x": "x_", "gp": "gp_", "map": "map_",
               "dmp": "dmp_", "t": "t_", "gp_index": "gp_index_"}

    def __init__(self, *, s: int = 5, n_basis: int = 25, dmp_basis: int = 100, keep_aspect: bool = False,
                 map_inputs: str = "gp", gp_max_samples: int = 400, gp_kwargs: dict[str, Any] | None = None,
                 map_kwargs: dict[str, Any] | None = None, dmp_kwargs: dict[str, Any] | None = None) -> None:
        self.s = s
        self.n_basis = n_basis
        self.dmp_basis = dmp_basis
        self.keep_aspect = keep_aspect
        self.map_inputs = map_inputs
        self.gp_max_samples = gp_max_samples
        self.gp_kwargs = gp_kwargs
        self.map_kwargs = map_kwargs
        self.dmp_kwargs = dmp_kwargs

    def __getattr__(self, name: str) -> Any:
        # the first version's names of the fitted parts (isomap, gp, map, dmp, x, t, ...)
        fitted = type(self)._FITTED.get(name)
        if fitted is not None and fitted in self.__dict__:
            return self.__dict__[fitted]
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    @classmethod
    def learn(cls, t: Any, theta: Any, **params: Any) -> "MotionModel":
        """``MotionModel(**params).fit(t, theta)``: learn the motion model of one demonstration."""
        return cls(**params).fit(t, theta)

    def fit(self, X: Any, y: Any) -> "MotionModel":
        """Learn the motion model of one demonstration.

        Parameters
        ----------
        X : array-like of shape (n_samples,) or (n_samples, 1)
            Strictly increasing time stamps t (s).
        y : array-like of shape (n_samples, n_joints)
            Joint angles theta (rad).

        Returns
        -------
        self : MotionModel
        """
        if getattr(X, "ndim", None) == 1 or (isinstance(X, (list, tuple)) and np.ndim(X) == 1):
            X = np.asarray(X).reshape(-1, 1)
        T, theta = validate_data(self, X, y, dtype=np.float64, multi_output=True, y_numeric=True,
                                 ensure_min_samples=4)
        if T.shape[1] != 1:
            raise ValueError(f"MotionModel: X is the demonstration's time stamps, of shape (n_samples,) or "
                             f"(n_samples, 1); got shape {T.shape}.")
        theta = theta.reshape(len(theta), -1)
        t = check_time(T[:, 0], n=theta.shape[0], owner="MotionModel", name="X (time stamps)")
        if self.map_inputs not in ("gp", "isomap"):
            raise ValueError(f"MotionModel: parameter 'map_inputs' must be 'gp' or 'isomap'; got {self.map_inputs!r}.")
        iso = TemporalIsomap(s=self.s).fit(theta, t=t)  # eq. (5)
        x, tf = normalise_unit_square(iso.embedding_, keep_aspect=self.keep_aspect)
        n = t.shape[0]
        idx = (np.unique(np.linspace(0, n - 1, self.gp_max_samples).round().astype(int))
               if n > self.gp_max_samples else np.arange(n))
        gp = LatentGP(**(self.gp_kwargs or {})).fit(t[idx], x[idx])  # eq. (14)-(20)
        x_map = gp.predict(t) if self.map_inputs == "gp" else x
        mp = LatentToJoint(n_basis=self.n_basis, **(self.map_kwargs or {})).fit(x_map, theta)  # eq. (7)-(13)
        self.isomap_, self.unit_square_, self.x_, self.gp_, self.map_ = iso, tf, x, gp, mp
        self.t_, self.gp_index_ = t, idx
        # eq. (22)-(26) on the reconstructed trajectory (reconstruct(t) is the map of the GP mean at t: x_map)
        rec = mp.predict(x_map) if self.map_inputs == "gp" else self.reconstruct(t)
        self.dmp_ = DMP(n_basis=self.dmp_basis, **(self.dmp_kwargs or {})).fit(t, rec)
        return self

    def latent(self, t_query: Any) -> np.ndarray:
        """GP mean of the latent trajectory, shape (M, 2), at times ``t_query`` (s)."""
        check_is_fitted(self, ["gp_"])
        return self.gp_.predict(t_query)

    def reconstruct(self, t_query: Any) -> np.ndarray:
        """Joint angles (M, n_joints) at ``t_query`` (M,): the GP mean pushed through W Phi(z)."""
        check_is_fitted(self, ["gp_"])
        return self.map_.predict(self.gp_.predict(t_query))

    def predict(self, X: Any) -> np.ndarray:
        """:meth:`reconstruct` at times ``X`` of shape (M,) or (M, 1): joint angles of shape (M, n_joints)."""
        check_is_fitted(self, ["gp_"])
        if getattr(X, "ndim", None) == 1 or (isinstance(X, (list, tuple)) and np.ndim(X) == 1):
            X = np.asarray(X).reshape(-1, 1)
        T = validate_data(self, X, dtype=np.float64, reset=False)
        return self.reconstruct(T[:, 0])

    # --- long-term memory -------------------------------------------------------------------------
    def to_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """``(params, arrays)``: parts prefixed ``isomap.``, ``transform.``, ``gp.``, ``map.``, ``dmp.``."""
        check_is_fitted(self, ["dmp_"])
        params: dict[str, Any] = {"kind": "MotionModel", "version": 1, "map_inputs": self.map_inputs}
        arrays: dict[str, np.ndarray] = {"x": self.x_.copy(), "t": self.t_.copy(), "gp_index": self.gp_index_.copy()}
        for name, part in (("isomap", self.isomap_), ("transform", self.unit_square_), ("gp", self.gp_),
                           ("map", self.map_), ("dmp", self.dmp_)):
            p, a = part.to_state()
            params[name] = p
            arrays.update({f"{name}.{k}": v for k, v in a.items()})
        return params, arrays

    @classmethod
    def from_state(cls, params: dict[str, Any], arrays: dict[str, np.ndarray]) -> "MotionModel":
        """Rebuild from :meth:`to_state` output (bit-identical predictions)."""
        if params.get("kind") != "MotionModel":
            raise ValueError(f"MotionModel.from_state: expected a MotionModel state; got kind={params.get('kind')!r}.")
        iso = TemporalIsomap.from_state(*_split("isomap", params, arrays))
        mp = LatentToJoint.from_state(*_split("map", params, arrays))
        dmp = DMP.from_state(*_split("dmp", params, arrays))
        model = cls(s=iso.s, n_basis=mp.n_basis, dmp_basis=dmp.n_basis, map_inputs=params["map_inputs"])
        model.isomap_ = iso
        model.unit_square_ = UnitSquareTransform.from_state(*_split("transform", params, arrays))
        model.x_ = np.array(arrays["x"], dtype=np.float64)
        model.gp_ = LatentGP.from_state(*_split("gp", params, arrays))
        model.map_, model.dmp_ = mp, dmp
        model.t_ = np.array(arrays["t"], dtype=np.float64)
        model.gp_index_ = np.array(arrays["gp_index"], dtype=np.int64)
        model.n_features_in_ = 1
        return model


class KnowledgeModel(ClassNamePrefixFeaturesOutMixin, TransformerMixin, BaseEstimator):
    """What was written: the spatial ISOMAP of the pen-down joint samples (eq. 1-4), in the unit square.

    Fit with ``KnowledgeModel(reference=R, align="linear").fit(theta, pen_down=c)`` (or :meth:`learn`).

    Parameters
    ----------
    n_neighbors, radius, reference, align
        Those of :class:`SpatialIsomap` (default: the complete graph, no reference, "axes").
    keep_aspect : bool, default=True
        Normalisation of ``embedding01_`` (True: uniform scale, the digit's proportions kept).

    Attributes
    ----------
    isomap_ : SpatialIsomap
    embedding_ : ndarray of shape (n_pen_down, 2)
    embedding01_ : ndarray of shape (n_pen_down, 2)
        Normalised to the unit square (the shape is what is recognised).
    unit_square_ : UnitSquareTransform
        ``embedding_`` -> ``embedding01_``.

    ``isomap`` is also readable without the underscore (the first version's name).
    """

    def __init__(self, *, n_neighbors: int | None = None, radius: float | None = None, reference: Any = None,
                 align: str = "axes", keep_aspect: bool = True) -> None:
        self.n_neighbors = n_neighbors
        self.radius = radius
        self.reference = reference
        self.align = align
        self.keep_aspect = keep_aspect

    @property
    def isomap(self) -> SpatialIsomap:
        check_is_fitted(self, ["isomap_"])
        return self.isomap_

    @classmethod
    def learn(cls, theta: Any, *, pen_down: Any = None, **params: Any) -> "KnowledgeModel":
        """``KnowledgeModel(**params).fit(theta, pen_down=pen_down)``."""
        return cls(**params).fit(theta, pen_down=pen_down)

    def fit(self, X: Any, y: Any = None, *, pen_down: Any = None) -> "KnowledgeModel":
        """Learn the knowledge model.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_joints)
            Joint angles theta (rad) of the demonstration.
        y : ignored
            Not used, present for the scikit-learn API.
        pen_down : array-like of shape (n_samples,), bool, or None
            Keep only these samples (the ink); None = all samples.

        Returns
        -------
        self : KnowledgeModel
        """
        theta = validate_data(self, X, dtype=np.float64, ensure_min_samples=4)
        if pen_down is not None:
            mask = np.asarray(pen_down)
            if mask.shape != (theta.shape[0],) or mask.dtype != bool:
                raise ValueError(f"KnowledgeModel.fit: pen_down must be a bool array of shape "
                                 f"({theta.shape[0]},); got dtype {mask.dtype} shape {mask.shape}.")
            theta = theta[mask]
        iso = SpatialIsomap(n_neighbors=self.n_neighbors, radius=self.radius, reference=self.reference,
                            align=self.align).fit(theta)
        Y01, tf = normalise_unit_square(iso.embedding_, keep_aspect=self.keep_aspect)
        self.isomap_, self.embedding_, self.embedding01_, self.unit_square_ = iso, iso.embedding_, Y01, tf
        return self

    def fit_transform(self, X: Any, y: Any = None, *, pen_down: Any = None) -> np.ndarray:
        """``fit(X, pen_down=pen_down)`` and return ``embedding01_`` of shape (n_pen_down, 2)."""
        return self.fit(X, pen_down=pen_down).embedding01_

    def transform(self, X: Any) -> np.ndarray:
        """Joint samples of shape (M, n_joints) placed in the knowledge model's unit square, shape (M, 2)."""
        check_is_fitted(self, ["isomap_"])
        X = validate_data(self, X, dtype=np.float64, reset=False)
        return self.unit_square_.apply(self.isomap_.transform(X))

    @property
    def _n_features_out(self) -> int:
        return 2

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.transformer_tags.preserves_dtype = ["float64"]
        return tags

    def to_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """``(params, arrays)``: parts prefixed ``isomap.`` and ``transform.``."""
        check_is_fitted(self, ["isomap_"])
        p, a = self.isomap_.to_state()
        tp, ta = self.unit_square_.to_state()
        arrays = {f"isomap.{k}": v for k, v in a.items()}
        arrays.update({f"transform.{k}": v for k, v in ta.items()})
        arrays["embedding01_"] = self.embedding01_.copy()
        return {"kind": "KnowledgeModel", "version": 1, "isomap": p, "transform": tp,
                "keep_aspect": self.keep_aspect}, arrays

    @classmethod
    def from_state(cls, params: dict[str, Any], arrays: dict[str, np.ndarray]) -> "KnowledgeModel":
        """Rebuild from :meth:`to_state` output."""
        if params.get("kind") != "KnowledgeModel":
            raise ValueError(f"KnowledgeModel.from_state: expected a KnowledgeModel state; got "
                             f"kind={params.get('kind')!r}.")
        iso = SpatialIsomap.from_state(*_split("isomap", params, arrays))
        km = cls(n_neighbors=iso.n_neighbors, radius=iso.radius, reference=iso.reference, align=iso.align,
                 keep_aspect=params.get("keep_aspect", True))
        km.isomap_, km.embedding_ = iso, iso.embedding_
        km.embedding01_ = np.array(arrays["embedding01_"], dtype=np.float64)
        km.unit_square_ = UnitSquareTransform.from_state(*_split("transform", params, arrays))
        km.n_features_in_ = iso.n_features_in_
        return km


# keep the name importable for callers catching it from here
NotFittedError = NotFittedError
