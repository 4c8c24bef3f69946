"""The warp (29) p ∝ G p* + ρ*(p*) e and its ESM derivatives, in normalised template coordinates.

Geometric parameters g = {G, e, ρ*}: G ∈ SL(3) updated on the group, G ← G·exp(Σ x_k A_k) with the
generators of :data:`dvs_core.geometry.SL3_GENERATORS` (in normalised coordinates: a fixed change of
basis N⁻¹A_kN of the pixel generators); e ∈ R³ additive; ρ*(p*) = Σ c_k b_k(p*) with the basis
orthogonal to {1, u, v} (plane gauge) and ‖c‖ = RMS(ρ*) = 1 (scale gauge), so c moves on the unit sphere.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from dvs_core.geometry import sl3_exp

F64 = NDArray[np.float64]

__all__ = ["GeoState", "project", "tangent_basis", "warp_jacobian"]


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
    """Orthonormal basis (n, n−1) of the tangent space of the unit sphere at c."""
    Q, _ = np.linalg.qr(np.concatenate([c[:, None], np.eye(len(c))], axis=1))
    return Q[:, 1 : len(c)]


def project(G: F64, e: F64, pn: F64, rho: F64) -> tuple[F64, F64]:
    """Warp (29): q = G p* + ρ* e and p = (q₁/q₃, q₂/q₃).  Returns (p (N, 2), q₃ (N,))."""
    q = pn @ G[:, :2].T + G[:, 2] + rho[:, None] * e
    q3 = q[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return q[:, :2] / q3[:, None], q3


def warp_jacobian(state: GeoState, p: F64, Ap: F64, rho_basis: F64, du: F64, dv: F64) -> F64:
    """M = (∂p/∂p*)⁻¹ ∂p/∂x (N, 2, P): parameter derivatives pulled back to the reference image.

    With it the ESM Jacobian is J = ½(∇I* + ∇I_w)·M, ∇I_w the gradient of the warped current image in
    reference coordinates (Benhimane & Malis).  For ρ* ≡ 0 this reduces to the constant ∂w(exp(A x))/∂x
    at the identity; the 1/q₃ of the projection cancels between the two factors.
    """
    G, e = state.G, state.e
    cols = [np.einsum("ij,njk->nik", G, Ap)]
    if state.e_free:
        cols.append(np.broadcast_to(np.eye(3), (len(p), 3, 3)))
    if state.c_free:
        bt = rho_basis @ tangent_basis(state.c)
        cols.append(e[None, :, None] * bt[:, None, :])
    dq = np.concatenate(cols, axis=2)
    u, v = p[:, 0:1], p[:, 1:2]
    m1 = dq[:, 0] - u * dq[:, 2]
    m2 = dq[:, 1] - v * dq[:, 2]
    rho_u, rho_v = du @ state.c, dv @ state.c
    qa = G[:, 0][None] + rho_u[:, None] * e  # ∂q/∂u*
    qb = G[:, 1][None] + rho_v[:, None] * e  # ∂q/∂v*
    a11, a21 = qa[:, 0] - p[:, 0] * qa[:, 2], qa[:, 1] - p[:, 1] * qa[:, 2]
    a12, a22 = qb[:, 0] - p[:, 0] * qb[:, 2], qb[:, 1] - p[:, 1] * qb[:, 2]
    det = a11 * a22 - a12 * a21
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
    r1 = (a22 * inv)[:, None] * m1 - (a12 * inv)[:, None] * m2
    r2 = (a11 * inv)[:, None] * m2 - (a21 * inv)[:, None] * m1
    return np.stack([r1, r2], axis=1)
