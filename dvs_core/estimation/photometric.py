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

_TRIM_STEPS = 4
"""Concentration steps of the least-trimmed-squares gain and bias (each can only lower the trimmed sum)."""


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

    def initial(self, warped: F32, ref: F32, *, trimmed: bool = False) -> F64:
        """Per-channel gain and bias matching the mean and spread of the warped current pixels to the
        template's; with ``trimmed``, the line ref ≈ gain·warped + bias by least trimmed squares instead:
        a few concentration steps from the median/MAD match, each refitting the line to the half of the
        pixels it explains best (breakdown 50 %: an occluder over a quarter of the template cannot drag
        it; meant for an estimate already aligned, as regression dilutes the gain of a misaligned one)."""
        theta = self.identity()
        if self.kind == "none":
            return theta
        C = self.channels
        w, r = warped.astype(np.float64), ref.astype(np.float64)
        if trimmed:
            mw, mr = np.median(w, axis=1), np.median(r, axis=1)
            sw = np.median(np.abs(w - mw[:, None]), axis=1)
            sr = np.median(np.abs(r - mr[:, None]), axis=1)
        else:
            mw, mr, sw, sr = w.mean(axis=1), r.mean(axis=1), w.std(axis=1), r.std(axis=1)
        gain = np.where(sw > 1e-3, sr / np.maximum(sw, 1e-3), 1.0)
        bias = mr - gain * mw
        for _ in range(_TRIM_STEPS if trimmed else 0):
            keep = np.abs(gain[:, None] * w + bias[:, None] - r).sum(axis=0)
            keep = keep <= np.median(keep)
            for c in range(C):
                x, y = w[c, keep], r[c, keep]
                vx = float(np.var(x))
                if vx > 1e-6:
                    gain[c] = float(np.mean((x - x.mean()) * (y - y.mean()))) / vx
                bias[c] = float(y.mean() - gain[c] * x.mean())
        theta[: self.n_mix] = np.diag(gain).ravel()
        theta[self.n_mix + self.n_shape :] = bias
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
