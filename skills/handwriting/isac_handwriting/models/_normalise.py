"""Normalising an embedding to the unit square, as the paper does before the RBF map."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ._validation import check_array

__all__ = ["UnitSquareTransform", "normalise_unit_square"]


@dataclass(frozen=True)
class UnitSquareTransform:
    """The affine map ``Y01 = (Y - offset) * scale + shift`` found by :func:`normalise_unit_square`.

    Attributes
    ----------
    offset, scale, shift : ndarray of shape (n_components,)
    """

    offset: np.ndarray
    scale: np.ndarray
    shift: np.ndarray

    def apply(self, Y: Any) -> np.ndarray:
        """Map embedding coordinates of shape (M, n_components) into the unit-square frame."""
        Y = np.asarray(Y, dtype=np.float64)
        return (Y - self.offset) * self.scale + self.shift

    def inverse(self, Y01: Any) -> np.ndarray:
        """Map unit-square coordinates of shape (M, n_components) back to embedding coordinates."""
        Y01 = np.asarray(Y01, dtype=np.float64)
        return (Y01 - self.shift) / self.scale + self.offset

    def to_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """No parameters; the three vectors as arrays (bit-exact round trip)."""
        return {}, {"offset": self.offset.copy(), "scale": self.scale.copy(), "shift": self.shift.copy()}

    @classmethod
    def from_state(cls, params: dict[str, Any], arrays: dict[str, np.ndarray]) -> "UnitSquareTransform":
        return cls(*(np.array(arrays[k], dtype=np.float64) for k in ("offset", "scale", "shift")))


def normalise_unit_square(Y: Any, *, keep_aspect: bool = False) -> tuple[np.ndarray, UnitSquareTransform]:
    """Normalise an embedding into ``[0, 1]^n_components``.

    Parameters
    ----------
    Y : array-like of shape (n_samples, n_components)
        An ISOMAP embedding.
    keep_aspect : bool, default=False
        False (the paper): every axis is stretched to exactly [0, 1] on its own. This is the default
        because the RBF grid of :class:`LatentToJoint` tiles the unit square uniformly: the temporal
        embedding's second axis is much shorter than its first, and with a common scale it would sit
        in a thin strip of the grid and use only a few of its basis functions.
        True: one scale for all axes (the longest range becomes 1) and the shorter axes centred at 0.5,
        which keeps the shape (used for displaying or comparing knowledge models).

    Returns
    -------
    Y01 : ndarray of shape (n_samples, n_components)
    transform : UnitSquareTransform
        ``transform.apply(Y)`` reproduces ``Y01``; ``transform.inverse`` goes back.

    Notes
    -----
    An axis with zero range (all samples equal) is mapped to 0.5.
    """
    Y = check_array(Y, name="Y", ndim=2, min_samples=1, owner="normalise_unit_square")
    lo, hi = Y.min(axis=0), Y.max(axis=0)
    rng = hi - lo
    if keep_aspect:
        r = float(rng.max())
        scale = np.full(Y.shape[1], 1.0 / r if r > 0 else 1.0)
        shift = 0.5 - 0.5 * rng * scale
    else:
        scale = np.where(rng > 0, 1.0 / np.where(rng > 0, rng, 1.0), 1.0)
        shift = np.where(rng > 0, 0.0, 0.5)
    tf = UnitSquareTransform(offset=lo.copy(), scale=scale, shift=shift)
    return tf.apply(Y), tf
