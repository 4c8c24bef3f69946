"""Smooth 2-D polynomial bases over the template, in normalised template coordinates.

Used for the parallax field ρ*(p*) of the warp (29) and for the gain surfaces S of the photometric
model (30).  A basis is orthonormalised over the template pixels (RMS inner product), so that
coefficient vectors have a direct meaning: RMS(Σ c_k b_k) = ‖c‖.

Evaluation is one table of the monomials u^i v^j (built from the power tables of u and v by products,
no pow) times coefficient matrices: the derivatives of a polynomial are polynomials of the same
monomials, so ∂b/∂u and ∂b/∂v reuse the values' table with the coefficients D_u W and D_v W.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

__all__ = ["PolyBasis", "monomial_table", "parallax_basis", "surface_basis"]


def _powers(x: F64, degree: int) -> F64:
    """(degree + 1, N) table of x^0 … x^degree by repeated products (rows contiguous)."""
    out = np.empty((degree + 1, len(x)))
    out[0] = 1.0
    for k in range(1, degree + 1):
        np.multiply(out[k - 1], x, out=out[k])
    return out


def _monomials(pn: F64, exps: NDArray[np.int_]) -> F64:
    """Values (M, N) of the monomials u^i v^j listed in ``exps`` (M, 2) at the N points ``pn``."""
    d = int(exps.max())
    U, V = _powers(pn[:, 0], d), _powers(pn[:, 1], d)
    return U[exps[:, 0]] * V[exps[:, 1]]


def monomial_table(pn: F64, degree: int) -> F64:
    """(M, N) values at the N points ``pn`` of every monomial up to ``degree``, in the order of the bases'
    ``exps``: a basis of lower degree reads the first rows (:meth:`PolyBasis.values_on`)."""
    return _monomials(pn, _exponents(degree))


def _derivative(exps: NDArray[np.int_], axis: int) -> F64:
    """D (M, M) with ∂/∂x_axis Σ_m a_m u^i_m v^j_m = Σ_m (D a)_m u^i_m v^j_m (``exps`` must hold every
    monomial up to its degree, as :func:`_exponents` lists them)."""
    index = {(int(i), int(j)): m for m, (i, j) in enumerate(exps)}
    D = np.zeros((len(exps), len(exps)))
    for m, e in enumerate(exps):
        if e[axis] > 0:
            lower = list(map(int, e))
            lower[axis] -= 1
            D[index[(lower[0], lower[1])], m] = e[axis]
    return D


@dataclass(frozen=True)
class PolyBasis:
    """Functions b_k(p_n) = Σ_m W[m, k] u^i_m v^j_m, orthonormal over the template pixels;
    ``W_du`` = D_u W and ``W_dv`` = D_v W are the coefficients of their derivatives."""

    exps: NDArray[np.int_]
    W: F64
    W_du: F64
    W_dv: F64

    @property
    def size(self) -> int:
        return int(self.W.shape[1])

    def values(self, pn: F64) -> F64:
        """(N, K) basis values at the N points ``pn`` (normalised coordinates)."""
        return self.values_on(_monomials(pn, self.exps))

    def gradients(self, pn: F64) -> tuple[F64, F64]:
        """(N, K) u- and v-derivatives of the basis functions at ``pn``."""
        return self.gradients_on(_monomials(pn, self.exps))

    def values_on(self, table: F64) -> F64:
        """:meth:`values` at the points of a :func:`monomial_table` of this degree or higher."""
        return table[: len(self.exps)].T @ self.W

    def gradients_on(self, table: F64) -> tuple[F64, F64]:
        """:meth:`gradients` at the points of a :func:`monomial_table` of this degree or higher."""
        mono = table[: len(self.exps)].T
        return mono @ self.W_du, mono @ self.W_dv


def _orthonormal(pn: F64, exps: NDArray[np.int_], drop: int) -> PolyBasis:
    """W = R⁻¹ (first ``drop`` columns dropped) with RᵀR the Gram matrix of the monomials over the
    points, so that the functions are orthonormal under the RMS inner product.

    R is the Cholesky factor (upper, positive diagonal: the R of the QR factorisation of the monomial
    matrix).  The Gram matrix needs only the moments mean(u^a v^b), a, b ≤ 2·degree, which are one
    small matrix product of the power tables: G[m, n] = moment(i_m + i_n, j_m + j_n).
    """
    d = 2 * int(exps.max())
    moments = _powers(pn[:, 0], d) @ _powers(pn[:, 1], d).T / len(pn)
    i, j = exps[:, 0], exps[:, 1]
    gram = moments[i[:, None] + i[None, :], j[:, None] + j[None, :]]
    try:
        R = np.linalg.cholesky(gram).T
    except np.linalg.LinAlgError:
        R = None
    if R is None or np.min(np.diag(R)) < 1e-9 * R[0, 0]:
        raise ValueError("template too small or degenerate for the requested polynomial degree")
    W = np.linalg.inv(R)[:, drop:]
    return PolyBasis(exps=exps, W=W, W_du=_derivative(exps, 0) @ W, W_dv=_derivative(exps, 1) @ W)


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
