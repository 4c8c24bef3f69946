"""The warp (29) restricted to sparse features: Jacobians, robust Gauss–Newton and the ρ* gauge.

Each reference feature i has a position p*_i and a parallax ρ*_i; its current position is
p_i = π(G p*_i + ρ*_i e) (29), π(q) = (q₁/q₃, q₂/q₃).  All in normalised template coordinates
(:mod:`dvs_core.estimation.template`); residuals and noise are in pixels (× the template scale s).
G is updated on SL(3), G ← G·exp(Σ x_k A_k) (the generators of :data:`dvs_core.geometry.SL3_GENERATORS`),
e additively.  Derivatives, written out per block:

    ∂p/∂q   = (1/q₃) [[1, 0, −p₁], [0, 1, −p₂]]
    ∂q/∂x_k = G A_k p*          (k = 1..8)
    ∂q/∂e   = ρ* I₃
    ∂q/∂ρ*  = e
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dvs_core.estimation.bases import PolyBasis
from dvs_core.estimation.warp import project
from dvs_core.geometry import SL3_GENERATORS, sl3_exp

F64 = NDArray[np.float64]

__all__ = ["Fit", "fit_pose", "jacobians", "refine_parallax", "regauge"]


def _homog(pn: F64) -> F64:
    return np.concatenate([pn, np.ones((len(pn), 1))], axis=1)


def jacobians(G: F64, e: F64, pn: F64, rho: F64, e_free: bool) -> tuple[F64, F64, F64, F64]:
    """(p (N, 2), q₃ (N,), J (N, 2, 8[+3]) = ∂p/∂(x_G[, e]), j_ρ (N, 2) = ∂p/∂ρ*), normalised units."""
    p, q3 = project(G, e, pn, rho)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / q3
    dpdq = np.zeros((len(pn), 2, 3))
    dpdq[:, 0, 0] = dpdq[:, 1, 1] = inv
    dpdq[:, :, 2] = -p * inv[:, None]
    GA = np.einsum("ij,kjl->kil", G, SL3_GENERATORS)  # G A_k
    dq = np.einsum("kil,nl->nik", GA, _homog(pn))  # (N, 3, 8): ∂q/∂x_k = G A_k p*
    if e_free:
        dq = np.concatenate([dq, rho[:, None, None] * np.eye(3)[None]], axis=2)  # ∂q/∂e = ρ* I
    J = np.einsum("nij,njk->nik", dpdq, dq)
    j_rho = np.einsum("nij,j->ni", dpdq, e)  # ∂q/∂ρ* = e
    return p, q3, J, j_rho


@dataclass(frozen=True)
class Fit:
    """Result of :func:`fit_pose`: the estimate, its covariance and diagnostics (pixels).

    ``cov`` is the covariance of the tangent parameters (x_G[, δe]) at the estimate, σ̂²(JᵀWJ)⁻¹ in
    normalised units.  ``costs`` is the mean Huber cost per pairing after each accepted iteration.
    """

    G: F64
    e: F64
    cov: F64
    residuals: F64
    weights: F64
    costs: list[float]
    iterations: int
    converged: bool
    failure: str | None


def _huber(r_px: F64, delta: float) -> tuple[F64, float]:
    n = np.linalg.norm(r_px, axis=1)
    w = np.where(n <= delta, 1.0, delta / np.maximum(n, 1e-300))
    cost = np.where(n <= delta, 0.5 * n**2, delta * (n - 0.5 * delta))
    return w, float(cost.mean())


def fit_pose(
    G: F64, e: F64, pn: F64, rho: F64, z: F64, *, scale: float, e_free: bool, huber_px: float,
    max_iterations: int = 30, tol_px: float = 1e-4,
) -> Fit:  # fmt: skip
    """Robust Gauss–Newton (Huber IRLS) on the reprojection errors z_i − p_i of paired features.

    ``pn`` (N, 2) reference features, ``rho`` (N,) their parallaxes (held), ``z`` (N, 2) the paired
    current positions, all normalised; ``scale`` converts to pixels.  A step that raises the cost is
    halved (up to 10 times); iterations stop when the step moves no feature by more than ``tol_px``.
    """
    n_par = 11 if e_free else 8
    if len(pn) * 2 < n_par + 2:
        raise ValueError(f"{len(pn)} pairings cannot determine {n_par} parameters")

    def evaluate(G: F64, e: F64) -> tuple[F64, F64, F64, F64, float]:
        p, q3, J, _ = jacobians(G, e, pn, rho, e_free)
        r = (z - p) * scale
        if not (np.all(np.isfinite(r)) and np.all(q3 > 0)):
            return r, J, q3, np.zeros(len(pn)), np.inf
        w, cost = _huber(r, huber_px)
        return r, J * scale, q3, w, cost

    r, J, _, w, cost = evaluate(G, e)
    if not np.isfinite(cost):
        return Fit(G, e, np.eye(n_par), r, w, [], 0, False, "features behind the camera or not finite")
    costs, converged, it = [cost], False, 0
    for it in range(1, max_iterations + 1):
        Jw = J * w[:, None, None]
        A = np.einsum("nik,nil->kl", Jw, J)
        b = np.einsum("nik,ni->k", Jw, r)
        try:
            dx = np.linalg.solve(A, b)
        except np.linalg.LinAlgError:
            failure = "degenerate pairings (singular normal equations)"
            return Fit(G, e, np.eye(n_par), r, w, costs, it, False, failure)
        for _ in range(10):
            G_new = G @ sl3_exp(dx[:8])
            e_new = e + dx[8:] if e_free else e
            r_new, J_new, _, w_new, cost_new = evaluate(G_new, e_new)
            if cost_new <= cost:
                break
            dx = 0.5 * dx
        else:
            converged = True  # no descent direction left: at the minimum to rounding
            break
        moved = float(np.abs(np.einsum("nik,k->ni", J, dx)).max())
        G, e, r, J, w, cost = G_new, e_new, r_new, J_new, w_new, cost_new
        costs.append(cost)
        if moved < tol_px:
            converged = True
            break
    Jw = J * w[:, None, None]
    A = np.einsum("nik,nil->kl", Jw, J)
    dof = max(2 * len(pn) - n_par, 1)
    sigma2 = float(np.sum(w[:, None] * r**2)) / dof
    cov = sigma2 * np.linalg.pinv(A)  # J and r in pixels: the covariance of the tangent parameters
    return Fit(G, e, 0.5 * (cov + cov.T), r, w, costs, it, converged, None)


def refine_parallax(
    G: F64, e: F64, pn: F64, rho: F64, info: F64, z: F64, *, scale: float, sigma_px: float, prior: F64,
    prior_info: float,
) -> tuple[F64, F64]:  # fmt: skip
    """Recursive update of the parallaxes ρ*_i of paired features from one image, with (G, e) held.

    One Gauss–Newton step on |z_i − p_i(ρ*_i)|² per feature (1-D, along the epipolar direction
    j_ρ = ∂p/∂ρ*), fused with the accumulated information ``info`` (a Gaussian prior centred on the
    current ρ*_i; features never observed are pulled toward ``prior`` with ``prior_info``).
    Returns (ρ*, information).
    """
    p, _, _, j = jacobians(G, e, pn, rho, False)
    r = (z - p) * scale
    j = j * scale
    obs_info = np.sum(j**2, axis=1) / sigma_px**2
    grad = np.sum(j * r, axis=1) / sigma_px**2
    prior_w = np.where(info > 0, 0.0, prior_info)
    new_info = info + obs_info + prior_w
    delta = (grad + prior_w * (prior - rho)) / np.maximum(new_info, 1e-300)
    return rho + delta, info + obs_info


def regauge(
    G: F64, e: F64, pn: F64, rho: F64, basis: PolyBasis, fit_mask: NDArray[np.bool_], ridge: float = 1e-3
) -> tuple[F64, F64, F64, F64]:
    """Fix the two gauge freedoms of (29) as the direct estimator does; returns (G, e, ρ*, c).

    A smooth field ρ*(p*) ≈ a₀ + a₁u + a₂v + Σ c_k b_k(p*) is fitted to the parallaxes of the features
    in ``fit_mask`` (``basis`` orthonormal over the template and orthogonal to {1, u, v}).  The plane
    part is absorbed by the homography, (G + e aᵀ, ρ* − aᵀp*), so the field is orthogonal to {1, u, v}
    over the template (plane gauge); then ‖c‖ = RMS of the field over the template is set to 1 (scale
    gauge: (s e, ρ*/s)), and det G = 1.  The warp of every feature is unchanged.
    """
    ph = _homog(pn)
    B = basis.values(pn)
    X = np.concatenate([ph, B], axis=1)[fit_mask]
    reg = np.diag(np.r_[0.0, 0.0, 0.0, np.full(B.shape[1], ridge * max(int(fit_mask.sum()), 1))])
    coef = np.linalg.solve(X.T @ X + reg, X.T @ rho[fit_mask])
    plane, c = coef[:3], coef[3:]  # ρ* = planeᵀ(u, v, 1) + Σ c_k b_k
    G = G + np.outer(e, plane)
    rho = rho - ph @ plane
    s = float(np.linalg.norm(c))
    if s < 1e-12:
        raise ValueError("the parallax field vanishes: the features do not show a non-planar scene")
    e, rho, c = e * s, rho / s, c / s
    k = np.cbrt(np.linalg.det(G))
    return G / k, e / k, rho, c
