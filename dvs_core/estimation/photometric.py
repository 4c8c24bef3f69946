"""Photometric model (30): I'_h = S • I + β with per-channel bias and smooth, channel-mixing gains.

S_ij(p*) = s(p*) M_ij: a global gain M (the scalar gain in grey; with colour the 3×3 channel mixing
I'_i = Σ_j S_ij I_j + β_i) times a relative gain surface s(p*) = 1 + Σ_{k≥1} a_k φ_k(p*) shared by the
channels (φ the orthonormal surface basis of the template, φ₀ ≡ 1), which models a local light such
as a spot.  ``"gain_bias"`` has s ≡ 1: with the 8 SL(3) parameters it is the paper's 10-parameter case
in grey.  ``"none"`` fixes S = identity and β = 0.  Parameters h = [vec M, a, β].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]

__all__ = ["PhotometricModel"]


@dataclass(frozen=True)
class PhotometricModel:
    """Layout of h: ``n_mix`` entries of M (1 in grey, 9 in colour), ``n_surface − 1`` of a, C of β."""

    kind: str
    channels: int
    n_surface: int

    @property
    def n_mix(self) -> int:
        return 0 if self.kind == "none" else self.channels**2

    @property
    def n_shape(self) -> int:
        return self.n_surface - 1 if self.kind == "surface" else 0

    @property
    def n_params(self) -> int:
        return 0 if self.kind == "none" else self.n_mix + self.n_shape + self.channels

    def split(self, theta: F64) -> tuple[F64, F64, F64]:
        """(M (C, C), a, β) from h."""
        C = self.channels
        if self.kind == "none":
            return np.eye(C), np.zeros(0), np.zeros(C)
        M = theta[: self.n_mix].reshape(C, C)
        a = theta[self.n_mix : self.n_mix + self.n_shape]
        return M, a, theta[self.n_mix + self.n_shape :]

    def identity(self) -> F64:
        if self.kind == "none":
            return np.zeros(0)
        return np.concatenate([np.eye(self.channels).ravel(), np.zeros(self.n_shape + self.channels)])

    def initial(self, warped: F32, ref: F32) -> F64:
        """Per-channel gain and bias matching the mean and spread of the warped current pixels."""
        theta = self.identity()
        if self.kind == "none":
            return theta
        C = self.channels
        sw, sr = np.std(warped, axis=1), np.std(ref, axis=1)
        gain = np.where(sw > 1e-3, sr / np.maximum(sw, 1e-3), 1.0)
        M = np.diag(gain)
        theta[: self.n_mix] = M.ravel()
        theta[self.n_mix + self.n_shape :] = (ref - M @ warped).mean(axis=1)
        assert theta.shape == (self.n_mix + self.n_shape + C,)
        return theta

    def surface(self, theta: F64, phi: F64) -> F64:
        """s(p*) (N,)."""
        _, a, _ = self.split(theta)
        return 1.0 + phi[:, 1 : 1 + len(a)] @ a if len(a) else np.ones(len(phi))

    def apply(self, theta: F64, phi: F64, warped: F32) -> F64:
        """(31): S(p*) • I(w(p*)) + β, (C, N).  (The solver's fused pass evaluates the same model and its
        derivatives ∂/∂h = [s I_j, φ_k M I, 1] per pixel, see :mod:`dvs_core.estimation.kernels`.)"""
        M, _, beta = self.split(theta)
        return self.surface(theta, phi)[None, :] * (M @ warped) + beta[:, None]
