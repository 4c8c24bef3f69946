"""Planar mode: the camera translation moves G through the dominant plane (Section IV-C's predictor).

With ρ* ≡ 0 the warp (29) is G alone, G ∝ K (R + t n*ᵀ/d*) K⁻¹.  A step (R, t) ← (δR R, δR t − v dt)
of the predictor (:mod:`dvs_core.estimation.predictor`) gives

    G ∝ K̂ δR K̂⁻¹ G + (−K̂ v dt) bᵀ,   b = s K̂⁻ᵀ n*/d*,

s the SL(3) scale of G: the rotation part is the predictor's, and the translation enters through the
unknown plane vector b (n*, d* are not estimated in planar mode).  b is learnt online by least
squares from the registrations, like the predictor's κ: from each frame, λ G_est − G_rot = step bᵀ is
solved for (λ, b) (9 equations, 4 unknowns), and b is the |step|²-weighted mean over the frames.
Until b is known the estimator does not predict a translating camera: the rotation alone is worse
than no prediction when the rotation and the translation cancel in the image (a camera circling the
object).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from dvs_core.geometry import sl3_normalise

F64 = NDArray[np.float64]

__all__ = ["PlaneTranslation"]


class PlaneTranslation:
    """The plane vector b of the module docstring, learnt from (G_est, G_rot, step) triples (in the
    estimator's normalised template coordinates, where G is O(1) and b's errors stay sub-pixel)."""

    def __init__(self) -> None:
        self._sum = np.zeros(3)
        self._weight = 0.0

    @property
    def b(self) -> F64 | None:
        return self._sum / self._weight if self._weight > 0 else None

    def predict(self, G_rot: F64, step: F64) -> F64:
        """G ∝ G_rot + step bᵀ (det 1); G_rot when b has not been observed yet."""
        b = self.b
        return G_rot if b is None else sl3_normalise(G_rot + np.outer(step, b))

    def observe(self, G_est: F64, G_rot: F64, step: F64) -> None:
        """One frame's least-squares (λ, b) of λ G_est − G_rot = step bᵀ, accumulated with weight |step|²."""
        w = float(step @ step)
        if not (w > 0 and np.all(np.isfinite(G_est))):
            return
        A = np.zeros((9, 4))
        A[:, 0] = G_est.ravel()
        for j in range(3):
            A[j::3, 1 + j] = -step  # (step bᵀ)[i, j] = step[i] b[j]
        sol, *_ = np.linalg.lstsq(A, G_rot.ravel(), rcond=None)
        if np.all(np.isfinite(sol)):
            self._sum += w * sol[1:]
            self._weight += w

    def reset(self) -> None:
        self._sum[:] = 0.0
        self._weight = 0.0
