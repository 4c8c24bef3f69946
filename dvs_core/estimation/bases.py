"""Smooth 2-D polynomial bases over the template, in normalised template coordinates.

Used for the parallax field ρ*(p*) of the warp (29) and for the gain surfaces S of the photometric
model (30).  A basis is orthonormalised over the template pixels (RMS inner product), so that
coefficient vectors have a direct meaning: RMS(Σ c_k b_k) = ‖c‖.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

__all__ = ["PolyBasis", "parallax_basis", "surface_basis"]


def _monomials(pn: F64, exps: NDArray[np.int_]) -> tuple[F64, F64, F64]:
    """Values and u-, v-derivatives (N, M) of the monomials u^i v^j listed in ``exps`` (M, 2)."""
    u, v = pn[:, 0:1], pn[:, 1:2]
    i, j = exps[:, 0], exps[:, 1]
    val = u**i * v**j
    du = np.where(i > 0, i * u ** np.maximum(i - 1, 0), 0.0) * v**j
    dv = np.where(j > 0, j * v ** np.maximum(j - 1, 0), 0.0) * u**i
    return val, du, dv


@dataclass(frozen=True)
class PolyBasis:
    """Functions b_k(p_n) = Σ_m W[m, k] u^i_m v^j_m, orthonormal over the template pixels."""

    exps: NDArray[np.int_]
    W: F64

    @property
    def size(self) -> int:
        return int(self.W.shape[1])

    def values(self, pn: F64) -> F64:
        return _monomials(pn, self.exps)[0] @ self.W

    def gradients(self, pn: F64) -> tuple[F64, F64]:
        _, du, dv = _monomials(pn, self.exps)
        return du @ self.W, dv @ self.W


def _orthonormal(pn: F64, exps: NDArray[np.int_], drop: int) -> PolyBasis:
    V = _monomials(pn, exps)[0] / np.sqrt(len(pn))
    R = np.linalg.qr(V, mode="r")
    sign = np.sign(np.diag(R))
    sign[sign == 0] = 1.0
    R = R * sign[:, None]
    if np.min(np.abs(np.diag(R))) < 1e-9 * np.abs(R[0, 0]):
        raise ValueError("template too small or degenerate for the requested polynomial degree")
    Rinv = np.linalg.inv(R)
    return PolyBasis(exps=exps, W=Rinv[:, drop:])


def _exponents(degree: int) -> NDArray[np.int_]:
    return np.array([(i, d - i) for d in range(degree + 1) for i in range(d, -1, -1)], dtype=int)


def parallax_basis(pn_template: F64, degree: int) -> PolyBasis:
    """Basis of ρ* up to ``degree``, orthogonal to {1, u, v} over the template (plane gauge of (29)).

    Any field a₀ + a₁u + a₂v is absorbed by the homography, (G + e aᵀ, ρ* − aᵀp*); removing it makes
    the dominant plane Φ the least-squares plane of the scene over the template.
    """
    return _orthonormal(pn_template, _exponents(degree), drop=3)


def surface_basis(pn_template: F64, degree: int) -> PolyBasis:
    """Gain-surface basis of (30) up to ``degree``; the first function is the constant 1."""
    return _orthonormal(pn_template, _exponents(degree), drop=0)
