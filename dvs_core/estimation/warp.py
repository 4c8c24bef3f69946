"""The warp (29) p ∝ G p* + ρ*(p*) e and its ESM derivatives, in normalised template coordinates.

Geometric parameters g = {G, e, ρ*}: G ∈ SL(3) updated on the group, G ← G·exp(Σ x_k A_k) with the
generators of :data:`dvs_core.geometry.SL3_GENERATORS` (in normalised coordinates: a fixed change of
basis N⁻¹A_kN of the pixel generators); e ∈ R³ additive; ρ*(p*) = Σ c_k b_k(p*) with the basis
orthogonal to {1, u, v} (plane gauge) and ‖c‖ = RMS(ρ*) = 1 (scale gauge), so c moves on the unit sphere.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numba
import numpy as np
from numpy.typing import NDArray

from dvs_core.geometry import sl3_exp

F64 = NDArray[np.float64]

__all__ = ["GeoState", "project", "tangent_basis"]


@dataclass(frozen=True)
class GeoState:
    """g = {G, e, c} in normalised coordinates; ``e_free``/``c_free`` say which parts are estimated."""

    G: F64
    e: F64
    c: F64
    e_free: bool
    c_free: bool

    @property
    def n_params(self) -> int:
        return 8 + (3 if self.e_free else 0) + (len(self.c) - 1 if self.c_free else 0)

    def updated(self, dx: F64) -> GeoState:
        """Apply a geometric step: G·exp(Σx_kA_k), e + δe, c ← normalise(c + T δc)."""
        G = self.G @ sl3_exp(dx[:8])
        k = 8
        e = self.e
        if self.e_free:
            e = e + dx[k : k + 3]
            k += 3
        c = self.c
        if self.c_free:
            c = c + tangent_basis(c) @ dx[k:]
            c = c / np.linalg.norm(c)
        return replace(self, G=G, e=e, c=c)


def tangent_basis(c: F64) -> F64:
    """Orthonormal basis (n, n−1) of the tangent space of the unit sphere at c (unit vector).

    The Householder reflection H that maps c to ±e₁ is orthogonal and symmetric, so its columns 2..n span
    c⊥ orthonormally (closed form, no QR per call; jitted: a dozen calls a frame).
    """
    return _tangent_basis(np.asarray(c, dtype=np.float64))


@numba.njit(cache=True)
def _tangent_basis(c: F64) -> F64:  # pragma: no cover - jitted
    n = c.shape[0]
    k = int(np.argmax(np.abs(c)))
    w = c.copy()
    w[k] += 1.0 if c[k] >= 0.0 else -1.0
    f = 2.0 / float(w @ w)
    out = np.empty((n, n - 1))
    for i in range(n):
        m = 0
        for j in range(n):
            if j != k:
                out[i, m] = (1.0 if i == j else 0.0) - w[i] * w[j] * f
                m += 1
    return out


def project(G: F64, e: F64, pn: F64, rho: F64) -> tuple[F64, F64]:
    """Warp (29): q = G p* + ρ* e and p = (q₁/q₃, q₂/q₃).  Returns (p (N, 2), q₃ (N,)); p is ±inf or NaN
    where q₃ = 0."""
    f = np.float64
    return _project(np.asarray(G, f), np.asarray(e, f), np.asarray(pn, f).reshape(-1, 2), np.asarray(rho, f))


@numba.njit(cache=True, error_model="numpy")
def _project(G: F64, e: F64, pn: F64, rho: F64) -> tuple[F64, F64]:  # pragma: no cover - jitted
    n = pn.shape[0]
    p = np.empty((n, 2))
    q3 = np.empty(n)
    for i in range(n):
        u, v, r = pn[i, 0], pn[i, 1], rho[i]
        w = G[2, 0] * u + G[2, 1] * v + G[2, 2] + r * e[2]
        p[i, 0] = (G[0, 0] * u + G[0, 1] * v + G[0, 2] + r * e[0]) / w
        p[i, 1] = (G[1, 0] * u + G[1, 1] * v + G[1, 2] + r * e[1]) / w
        q3[i] = w
    return p, q3
