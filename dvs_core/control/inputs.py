"""Validation of the controller's inputs: K̂, G ∈ SL(3), vectors and scalars (clear ValueErrors)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dvs_core.camera import Camera

F64 = NDArray[np.float64]

__all__ = ["as_intrinsics", "as_pixel", "as_scalar", "as_sl3", "as_vector"]

SL3_DET_TOL = 1e-6
"""Allowed |det G − 1|: G comes from sl3_exp / sl3_normalise, so det = 1 to rounding."""


def _finite_array(x: ArrayLike, shape: tuple[int, ...], name: str) -> F64:
    a = np.asarray(x, dtype=float)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    return a


def as_intrinsics(K_hat: Camera | ArrayLike, name: str = "K_hat") -> F64:
    """The assumed intrinsics K̂ (3×3, upper triangular with positive focal lengths)."""
    if isinstance(K_hat, Camera):
        return K_hat.K
    K = _finite_array(K_hat, (3, 3), name)
    if not (K[0, 0] > 0 and K[1, 1] > 0 and K[2, 2] == 1.0 and K[1, 0] == K[2, 0] == K[2, 1] == 0.0):
        raise ValueError(f"{name} must be [[αu,s,u0], [0, αv, v0], [0, 0, 1]], αu, αv > 0: got {K.tolist()}")
    return K


def as_sl3(G: ArrayLike, name: str = "G") -> F64:
    """A projective homography G ∈ SL(3) of (3): 3×3, finite, det G = 1."""
    G = _finite_array(G, (3, 3), name)
    d = float(np.linalg.det(G))
    if abs(d - 1.0) > SL3_DET_TOL:
        raise ValueError(f"{name} must be in SL(3) (det = 1), got det = {d:.9g}; use geometry.sl3_normalise")
    return G


def as_vector(x: ArrayLike, n: int, name: str) -> F64:
    return _finite_array(x, (n,), name)


def as_pixel(p: ArrayLike, name: str = "p_star") -> F64:
    """A pixel (u, v) as the homogeneous vector [u, v, 1] of the paper's P²."""
    return np.append(_finite_array(p, (2,), name), 1.0)


def as_scalar(x: float, name: str) -> float:
    v = float(x)
    if not np.isfinite(v):
        raise ValueError(f"{name} must be finite, got {x}")
    return v
