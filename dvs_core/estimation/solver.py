"""ESM solver of the photogeometric registration (32) on one pyramid level.

Each iteration is one fused pass (:func:`dvs_core.estimation.kernels.esm_pass`): warp (29), bilinear
sampling of the current level and its gradient, model (30), residual, ESM Jacobian and the Gauss–Newton
system, all at once; the cost of a trial step and the system for the next step come from the same pass.
Levenberg damping is used only after a step that raises the cost beyond the floating-point noise; the
level stops where the next step, solved from the system of the last pass, would move the template
control points by less than ``tol_px`` (full-resolution pixels): that step is not taken, which saves the
pass that would only confirm it (but from e = 0 with e free, the saddle of ρ*e, a first step is taken:
the model would otherwise stay planar).  Optional IRLS
M-estimator weights (scale from the MAD of the last accepted residuals) and an optional Gaussian prior
on the parallax coefficients (recursive refinement of ρ*).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numba
import numpy as np
from numpy.typing import NDArray

from dvs_core.estimation.kernels import esm_pass
from dvs_core.estimation.photometric import PhotometricModel
from dvs_core.estimation.template import Level
from dvs_core.estimation.warp import GeoState, project, tangent_basis
from dvs_core.parallel import share, two_cores

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]

__all__ = ["Evaluation", "LevelResult", "Prior", "Problem", "Window", "evaluate", "solve_level"]

_CONTROL = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0], [0.0, 0.0]])
_ROBUST = {None: 0, "huber": 1, "tukey": 2}


_SPLIT_MIN = 4000
"""Pixels per part of the fused pass at least: smaller levels run in one call on the calling thread."""
_PARTS = 4
"""Parts of a larger level's pass, taken in turn by two threads (:func:`dvs_core.parallel.share`)."""
_NOISE = 1e-5
"""Relative cost increase still accepted: the rounding noise of the float32 sums near the minimum."""
_FLOOR = 5.0
"""A step below _FLOOR·tol_px that raises the cost ends the level: the ESM step (mean gradient) and the
cost (32) disagree at that scale near the minimum, so damping it further only spends iterations."""


@dataclass(frozen=True)
class Prior:
    """Gaussian prior ½(c − c₀)ᵀ Λ (c − c₀) on the parallax coefficients (information Λ)."""

    c0: F64
    info: F64


@dataclass(frozen=True)
class Window:
    """Where a :class:`Problem`'s stack lies in its level: level pixels from (x0, y0) of a level
    ``width`` × ``height``; ``full`` returns the whole level's stack (made once, for the rare pass whose
    warp leaves the window: :func:`evaluate` then runs on it, so a window never changes a result)."""

    x0: int
    y0: int
    width: int
    height: int
    full: Callable[[], F32]


@dataclass(frozen=True)
class Problem:
    """One level: template data, the current level ``stack`` = [I, ∂I/∂u, ∂I/∂v] (H, W, 3C) float32 —
    the whole level, or with ``window`` the part of it the template warps to (tracking)."""

    level: Level
    stack: F32
    model: PhotometricModel
    control_rho: F64
    robust: str | None
    min_visible: float
    max_iterations: int
    tol_px: float
    px_per_unit: float
    prior: Prior | None = None
    window: Window | None = None


@dataclass(frozen=True)
class Evaluation:
    """Cost (32) per template pixel (with the prior), the data system H, b (sums), the residuals and the
    current image sampled at the warp."""

    cost: float
    H: F64
    b: F64
    r: F32
    warped: F32
    """I(w(p*)) (C, N), the current level at the warp (29) before the photometric model (30); NaN where
    not visible."""
    visible: NDArray[np.bool_]
    n_visible: int
    """Count of True in ``visible`` (the kernel's own count)."""

    @property
    def visible_fraction(self) -> float:
        return self.n_visible / len(self.visible)


@dataclass
class LevelResult:
    geo: GeoState
    theta: F64
    iterations: int
    costs: list[float]
    converged: bool
    failure: str | None
    visible_fraction: float
    rms: float
    median_abs: float = float("nan")
    c_information: F64 | None = None
    residuals: F32 | None = None
    """Residuals (C, N) of (32) at the returned estimate (NaN where not visible), for the self-check."""
    warped: F32 | None = None
    """I(w(p*)) (C, N) at the returned estimate (:attr:`Evaluation.warped`): the self-check's clipped
    pixels and the restart of h, without another pass."""
    sigma: float = 1.0
    """Robust scale of the last IRLS pass (1 without robust weights)."""


def evaluate(
    pb: Problem, geo: GeoState, theta: F64, sigma: float = 1.0, *, system: bool = True
) -> Evaluation:
    """Residual of (32) at (g, h) and its Gauss–Newton system (one fused pass), the parallax
    coefficients in the tangent coordinates of c (:func:`_to_tangent`).  Without ``system``, the
    residuals, the sample at the warp and the visibility alone (a third of the pass): ``H`` and ``b``
    are empty and ``cost`` is NaN."""
    lv = pb.level
    parallax = geo.e_free or bool(np.any(geo.e != 0.0))
    sign = 1.0 if geo.G[2, 2] + float(pb.control_rho[4] @ geo.c) * geo.e[2] >= 0 else -1.0  # q₃ at the centre
    mix, a, beta = pb.model.split(theta)
    N = len(lv.pn)
    r = np.empty((lv.ref.shape[0], N), np.float32)
    warped = np.empty_like(r)
    vis = np.empty(N, np.bool_)
    x0, y0 = (pb.window.x0, pb.window.y0) if pb.window is not None else (0, 0)
    args = (
        pb.stack, lv.to_level, lv.origin[0] - x0, lv.origin[1] - y0, geo.G, geo.e, geo.c, parallax,
        geo.e_free, geo.c_free, sign, lv.pn, lv.rho, lv.rho_du, lv.rho_dv, lv.ref, lv.grad, lv.phi,
        np.ascontiguousarray(mix), np.ascontiguousarray(a), np.ascontiguousarray(beta),
        pb.model.n_params, _ROBUST[pb.robust], sigma, system,
    )  # fmt: skip
    parts = min(_PARTS, N // _SPLIT_MIN) if two_cores() else 1
    if parts <= 1:
        H, b, cost, n_vis = esm_pass(*args, 0, N, r, warped, vis)
    else:  # disjoint pixel ranges on two threads (the kernel releases the GIL), summed in part order
        sums = share(lambda k, n: esm_pass(*args, N * k // n, N * (k + 1) // n, r, warped, vis), parts)
        H, b, cost, n_vis = sums[0]
        for H2, b2, cost2, n2 in sums[1:]:
            H, b, cost, n_vis = H + H2, b + b2, cost + cost2, n_vis + n2
    if pb.window is not None and n_vis < N and _left_window(pb, geo, sign, ~vis):
        return evaluate(replace(pb, stack=pb.window.full(), window=None), geo, theta, sigma, system=system)
    if not system:
        return Evaluation(float("nan"), np.zeros((0, 0)), np.zeros(0), r, warped, vis, int(n_vis))
    if geo.c_free:
        H, b = _to_tangent(H, b, tangent_basis(geo.c), 8 + (3 if geo.e_free else 0))
    cost = cost / n_vis if n_vis else float("inf")
    if pb.prior is not None and geo.c_free:
        d = geo.c - pb.prior.c0
        cost += 0.5 * float(d @ pb.prior.info @ d) / len(vis)
    return Evaluation(cost=cost, H=H, b=b, r=r, warped=warped, visible=vis, n_visible=int(n_vis))


def _left_window(pb: Problem, geo: GeoState, sign: float, hidden: NDArray[np.bool_]) -> bool:
    """Whether a pixel the pass found outside the window of ``pb`` would be seen in the whole level
    (the pass's own test: q₃ on the side of the centre's, 1 ≤ x ≤ W − 2, 1 ≤ y ≤ H − 2)."""
    assert pb.window is not None
    lv, w = pb.level, pb.window
    p, q3 = project(geo.G, geo.e, lv.pn[hidden], lv.rho[hidden] @ geo.c)
    x, y = (p * lv.to_level + lv.origin).T
    with np.errstate(invalid="ignore"):
        seen = (q3 * sign > 1e-12) & (x >= 1.0) & (x <= w.width - 2.0) & (y >= 1.0) & (y <= w.height - 2.0)
    return bool(np.any(seen))


def _to_tangent(H: F64, b: F64, T: F64, k: int) -> tuple[F64, F64]:
    """The system of the pass, whose rows k … k + nb − 1 are the basis coefficients c, in the tangent
    coordinates δ of c = c + T δ instead: J_T = J_c T, so H → Pᵀ H P and b → Pᵀ b with P the identity
    but for the block T (nb × nt)."""
    nb, nt = T.shape
    P = np.zeros((len(b), len(b) - nb + nt))
    P[:k, :k] = np.eye(k)
    P[k : k + nb, k : k + nt] = T
    P[k + nb :, k + nt :] = np.eye(len(b) - k - nb)
    return P.T @ H @ P, P.T @ b


def _sigma(ev: Evaluation) -> float:
    r = ev.r[:, ev.visible]
    mad = float(np.median(np.abs(r - np.median(r)))) if r.size else 0.0
    return max(1.4826 * mad, 0.5)


def _system(pb: Problem, ev: Evaluation, geo: GeoState) -> tuple[F64, F64]:
    """Gauss–Newton system per visible pixel, plus the parallax prior (tangent coordinates of c)."""
    n = float(max(ev.n_visible, 1))
    H, b = ev.H / n, ev.b / n
    if pb.prior is not None and geo.c_free:
        T = tangent_basis(geo.c)
        k = 8 + (3 if geo.e_free else 0)
        m = len(ev.visible)
        H[k : k + T.shape[1], k : k + T.shape[1]] += T.T @ pb.prior.info @ T / m
        b[k : k + T.shape[1]] += T.T @ pb.prior.info @ (geo.c - pb.prior.c0) / m
    return H, b


def c_information(ev: Evaluation, geo: GeoState) -> F64:
    """Information Λ (sum over pixels) that an evaluation with ``c_free`` carries about c."""
    k = 8 + (3 if geo.e_free else 0)
    T = tangent_basis(geo.c)
    nt = T.shape[1]
    return T @ ev.H[k : k + nt, k : k + nt] @ T.T


def control_points(geo: GeoState, control_rho: F64, px_per_unit: float) -> F64:
    """Warped template corners and centre in full-resolution pixels (for the step-size tests);
    ``control_rho`` holds the ρ* basis at the control points :data:`_CONTROL`."""
    p, _ = project(geo.G, geo.e, _CONTROL, control_rho @ geo.c)
    return p * px_per_unit


def solve_level(pb: Problem, geo: GeoState, theta: F64) -> LevelResult:
    """Minimise (32) on one level from (geo, theta); stops where the next step would move the control
    points < tol_px (that step not taken), or where a step below _FLOOR·tol_px raises the cost."""
    sigma = 1.0
    if pb.robust:  # the weights' scale from the residuals at the start, then the weighted pass
        first = evaluate(pb, geo, theta, system=False)
        sigma = _sigma(first) if first.n_visible else sigma
    ev = evaluate(pb, geo, theta, sigma)
    costs: list[float] = []
    failure = _check(pb, ev, geo)
    if failure:
        return LevelResult(geo, theta, 0, costs, False, failure, ev.visible_fraction, float("nan"))
    costs.append(ev.cost)
    ng = geo.n_params
    lam, converged, it = 0.0, False, 0
    H, b = _system(pb, ev, geo)
    cp = control_points(geo, pb.control_rho, pb.px_per_unit)
    while it < pb.max_iterations:
        A = H + lam * np.diag(np.maximum(np.diag(H), 1e-9)) if lam else H
        try:
            step = np.linalg.solve(A, b)
        except np.linalg.LinAlgError:
            step = np.linalg.lstsq(A, b, rcond=None)[0]
        dx = -np.asarray(step, dtype=np.float64)  # numpy's stubs type the solutions as any floating
        if not np.all(np.isfinite(dx)):
            failure = "non-finite step (singular system)"
            break
        try:
            geo_new, theta_new = geo.updated(dx[:ng]), theta + dx[ng:]
        except ValueError:  # exp(Σx_k A_k) overflows: a step far too long, damped like a costlier one
            lam = max(10.0 * lam, 1e-4)
            if lam > 1e6:
                break
            continue
        cp_new = control_points(geo_new, pb.control_rho, pb.px_per_unit)
        shift = float(np.abs(cp_new - cp).max())
        saddle = geo.e_free and not np.any(geo.e)  # e = 0 exactly: a step must leave the saddle of ρ*e
        if shift < pb.tol_px and not saddle:  # the step from here moves the template < tol: converged here
            converged = True
            break
        it += 1
        ev_new = evaluate(pb, geo_new, theta_new, sigma)
        if np.isfinite(ev_new.cost) and ev_new.cost <= ev.cost * (1.0 + _NOISE):
            geo, theta, ev, cp = geo_new, theta_new, ev_new, cp_new
            lam = lam / 10.0 if lam > 1e-6 else 0.0
            failure = _check(pb, ev, geo)
            if failure:
                break
            costs.append(ev.cost)
            if pb.robust:
                sigma = min(sigma, _sigma(ev))  # IRLS: the next pass weighs with the scale of these residuals
            H, b = _system(pb, ev, geo)
        elif shift < _FLOOR * pb.tol_px:  # a small step that raises the cost: the noise floor of the minimum
            converged = True
            break
        else:  # a long one: damp
            lam = max(10.0 * lam, 1e-4)
            if lam > 1e6:
                break
    vis = ev.visible
    rv = ev.r[:, vis]
    rms = float(np.sqrt(np.mean(rv.astype(np.float64) ** 2))) if vis.any() else float("nan")
    med = float(np.median(np.abs(rv[:, ::4]))) if vis.any() else float("nan")  # divergence test, seed score
    info = c_information(ev, geo) if geo.c_free and failure is None else None
    return LevelResult(
        geo, theta, it, costs, converged and failure is None, failure, ev.visible_fraction, rms, med, info,
        ev.r, ev.warped, sigma,
    )  # fmt: skip


def _check(pb: Problem, ev: Evaluation, geo: GeoState) -> str | None:
    if not np.isfinite(geo.e).all():
        return "NaN or infinite values in the estimate"
    cond = _condition(geo.G)
    if np.isnan(cond):
        return "NaN or infinite values in the estimate"
    if cond > 1e7:
        return "degenerate homography G (condition number above 1e7)"
    if ev.visible_fraction < pb.min_visible:
        seen, need = 100 * ev.visible_fraction, 100 * pb.min_visible
        return f"only {seen:.0f} % of the template is visible (< {need:.0f} %)"
    if not np.isfinite(ev.cost):
        return "NaN or infinite values in the residuals"
    return None


@numba.njit(cache=True)
def _condition(G: F64) -> float:  # pragma: no cover - jitted
    """2-norm condition number of G; NaN when G has a non-finite entry (4 µs instead of 25 with numpy)."""
    for i in range(3):
        for j in range(3):
            if not np.isfinite(G[i, j]):
                return np.nan
    sv = np.linalg.svd(G)[1]
    return sv[0] / sv[2] if sv[2] > 0.0 else np.inf
