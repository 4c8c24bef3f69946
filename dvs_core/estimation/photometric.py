"""Photometric model (30): I'_h = S • I + β, per-channel bias and smooth (optionally mixing) gains.

S_ij(p*) = Σ_k θ_ijk φ_k(p*) with φ the orthonormal surface basis of the template (φ₀ ≡ 1).  Diagonal
gains use the full basis for ``"surface"`` and only φ₀ for ``"gain_bias"`` (the paper's 10-parameter
case with the 8 SL(3) parameters in grey); with colour, the off-diagonal gains S_ij (i ≠ j) are global
constants (channel mixing).  ``"none"`` fixes S = identity and β = 0.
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
    """Layout of h = {S, β}: ``terms`` lists (i, j, k) of the gain parameters, then C biases."""

    kind: str
    channels: int
    n_surface: int

    @property
    def terms(self) -> list[tuple[int, int, int]]:
        if self.kind == "none":
            return []
        nd = self.n_surface if self.kind == "surface" else 1
        C = self.channels
        return [(i, j, k) for i in range(C) for j in range(C) for k in range(nd if i == j else 1)]

    @property
    def n_params(self) -> int:
        return 0 if self.kind == "none" else len(self.terms) + self.channels

    def identity(self) -> F64:
        theta = np.zeros(self.n_params)
        for n, (i, j, k) in enumerate(self.terms):
            theta[n] = 1.0 if (i == j and k == 0) else 0.0
        return theta

    def initial(self, warped: F32, ref: F32) -> F64:
        """Per-channel gain and bias matching the mean and spread of the warped current pixels."""
        theta = self.identity()
        if self.kind == "none":
            return theta
        for n, (i, j, k) in enumerate(self.terms):
            if i == j and k == 0:
                sw = float(np.std(warped[j]))
                theta[n] = float(np.std(ref[i])) / sw if sw > 1e-3 else 1.0
        nt = len(self.terms)
        S0 = np.zeros((self.channels, self.channels))
        for n, (i, j, k) in enumerate(self.terms):
            if k == 0:
                S0[i, j] = theta[n]
        theta[nt:] = (ref - S0 @ warped).mean(axis=1)
        return theta

    def gains(self, theta: F64, phi: F64) -> F64:
        """S_ij at each pixel, (C, C, N)."""
        C, N = self.channels, len(phi)
        S = np.zeros((C, C, N))
        if self.kind == "none":
            S[np.arange(C), np.arange(C)] = 1.0
            return S
        for n, (i, j, k) in enumerate(self.terms):
            S[i, j] += theta[n] * phi[:, k]
        return S

    def apply(self, theta: F64, phi: F64, warped: F32) -> tuple[F64, F64]:
        """(31): S(p*) • I(w(p*)) + β, (C, N); also returns the gains (C, C, N)."""
        S = self.gains(theta, phi)
        out = np.einsum("ijn,jn->in", S, warped)
        if self.kind != "none":
            out += theta[len(self.terms) :, None]
        return out, S

    def jacobian(self, phi: F64, warped: F32) -> F64:
        """∂(S • I + β)/∂h, (C, N, n_params)."""
        C, N = warped.shape
        J = np.zeros((C, N, self.n_params), dtype=np.float32)
        for n, (i, j, k) in enumerate(self.terms):
            J[i, :, n] = phi[:, k] * warped[j]
        nt = len(self.terms)
        for i in range(self.n_params - nt):
            J[i, :, nt + i] = 1.0
        return J
