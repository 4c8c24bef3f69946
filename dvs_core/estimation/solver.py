"""ESM solver of the photogeometric registration (32) on one pyramid level.

Each iteration warps the current image patch with (29) (one ``cv2.remap``), applies (30), and solves
the Gauss–Newton system of the ESM Jacobian J = [½(∇I* + S•∇I_w)·M, ∂(S•I+β)/∂h] (Benhimane & Malis),
with Levenberg damping only when a step fails to decrease the cost, optional IRLS M-estimator weights
and an optional Gaussian prior on the parallax coefficients (recursive refinement of ρ*).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from dvs_core.estimation.kernels import normal_equations, warp_maps
from dvs_core.estimation.photometric import PhotometricModel
from dvs_core.estimation.template import Level, _flat, sobel
from dvs_core.estimation.warp import GeoState, project, tangent_basis, warp_jacobian

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]

__all__ = ["LevelResult", "Prior", "Problem", "evaluate", "solve_level"]

_CONTROL = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0], [0.0, 0.0]])


@dataclass(frozen=True)
class Prior:
    """Gaussian prior ½(c − c₀)ᵀ Λ (c − c₀) on the parallax coefficients (information Λ)."""

    c0: F64
    info: F64


@dataclass(frozen=True)
class Problem:
    level: Level
    image: F32
    model: PhotometricModel
    control_rho: F64
    robust: str | None
    min_visible: float
    max_iterations: int
    tol_px: float
    px_per_unit: float
    prior: Prior | None = None


@dataclass
class Evaluation:
    r: F64
    visible: NDArray[np.bool_]
    warped: F32
    grad_w: F32
    gains: F64
    p: F64

    @property
    def visible_fraction(self) -> float:
        return float(self.visible.mean())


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


def evaluate(pb: Problem, geo: GeoState, theta: F64) -> Evaluation:
    """Warp the current patch with (29), apply (30) and return the residual of (32)."""
    lv = pb.level
    _, _, w, h = lv.box
    sign = 1.0 if geo.G[2, 2] + float(pb.control_rho[4] @ geo.c) * geo.e[2] >= 0 else -1.0  # q₃ at the centre
    mx, my, pw, ok = warp_maps(
        geo.G,
        geo.e,
        lv.pn_box,
        lv.rho_box,
        geo.c,
        bool(np.any(geo.e != 0.0)),
        lv.to_level,
        lv.origin[0],
        lv.origin[1],
        sign,
    )
    mx, my = mx.reshape(h, w), my.reshape(h, w)
    patch = cv2.remap(pb.image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    gx, gy = sobel(patch)
    warped = _flat(patch, lv.sel)
    grad_w = np.stack([_flat(gx, lv.sel), _flat(gy, lv.sel)], axis=2) * np.float32(lv.to_level)
    H, W = pb.image.shape[:2]
    sx, sy = mx.ravel()[lv.sel], my.ravel()[lv.sel]
    visible = ok[lv.sel] & (sx >= 1) & (sx <= W - 2) & (sy >= 1) & (sy <= H - 2)
    pred, gains = pb.model.apply(theta, lv.phi, warped)
    return Evaluation(
        r=pred - lv.ref, visible=visible, warped=warped, grad_w=grad_w, gains=gains, p=pw[lv.sel]
    )


def _sigma(ev: Evaluation) -> float:
    r = ev.r[:, ev.visible]
    mad = float(np.median(np.abs(r - np.median(r)))) if r.size else 0.0
    return max(1.4826 * mad, 0.5)


def _weights(r: F64, kind: str | None, sigma: float) -> F64:
    if kind is None:
        return np.ones_like(r)
    a = np.abs(r) / sigma
    if kind == "huber":
        return np.where(a <= 1.345, 1.0, 1.345 / np.maximum(a, 1e-12))
    return np.where(a < 4.685, (1.0 - (a / 4.685) ** 2) ** 2, 0.0)


def _rho(r: F64, kind: str | None, sigma: float) -> F64:
    if kind is None:
        return 0.5 * r**2
    a = np.abs(r) / sigma
    if kind == "huber":
        k = 1.345
        return sigma**2 * np.where(a <= k, 0.5 * a**2, k * a - 0.5 * k**2)
    c = 4.685
    return sigma**2 * c**2 / 6.0 * np.where(a < c, 1.0 - (1.0 - (a / c) ** 2) ** 3, 1.0)


def _cost(pb: Problem, ev: Evaluation, geo: GeoState, sigma: float) -> float:
    """Cost (32) (or its M-estimator form) per template pixel, plus the parallax prior."""
    n_vis = int(ev.visible.sum())
    if n_vis == 0:
        return float("inf")
    data = float(_rho(ev.r[:, ev.visible], pb.robust, sigma).sum()) / n_vis
    if pb.prior is not None and geo.c_free:
        d = geo.c - pb.prior.c0
        data += 0.5 * float(d @ pb.prior.info @ d) / len(ev.visible)
    return data


def _normal_equations(
    pb: Problem, ev: Evaluation, geo: GeoState, theta: F64, sigma: float
) -> tuple[F64, F64]:
    """Gauss–Newton system per visible pixel with the ESM Jacobian J = [½(∇I* + S•∇I_w)·M, ∂I'/∂h]."""
    lv = pb.level
    if np.any(geo.e != 0.0) or geo.e_free:
        M = warp_jacobian(geo, ev.p, lv.Ap, lv.rho, lv.rho_du, lv.rho_dv)
    else:
        M = lv.M0
    if ev.gains.shape[0] == 1:
        g = 0.5 * (lv.grad + (ev.gains[0, 0][:, None] * ev.grad_w[0])[None]).astype(np.float32)
    else:
        g = 0.5 * (lv.grad + np.einsum("ijn,jnd->ind", ev.gains, ev.grad_w)).astype(np.float32)
    Jp = pb.model.jacobian(theta, lv.phi, ev.warped)
    w = _weights(ev.r, pb.robust, sigma)
    H, b = normal_equations(g, M, Jp, ev.r, w, ev.visible)
    n = float(ev.visible.sum())
    H, b = H / n, b / n
    if pb.prior is not None and geo.c_free:
        T = tangent_basis(geo.c)
        k = 8 + (3 if geo.e_free else 0)
        m = len(ev.visible)
        H[k : k + T.shape[1], k : k + T.shape[1]] += T.T @ pb.prior.info @ T / m
        b[k : k + T.shape[1]] += T.T @ pb.prior.info @ (geo.c - pb.prior.c0) / m
    return H, b


def control_points(geo: GeoState, pb: Problem) -> F64:
    """Warped template corners and centre in full-resolution pixels (for the step-size test)."""
    p, _ = project(geo.G, geo.e, _CONTROL, pb.control_rho @ geo.c)
    return p * pb.px_per_unit


def solve_level(pb: Problem, geo: GeoState, theta: F64) -> LevelResult:
    """Minimise (32) on one level from (geo, theta); stops on step size, stalled cost or the guard."""
    ev = evaluate(pb, geo, theta)
    costs: list[float] = []
    failure = _check(pb, ev, geo)
    if failure:
        return LevelResult(geo, theta, 0, costs, False, failure, ev.visible_fraction, float("nan"))
    sigma = _sigma(ev) if pb.robust else 1.0
    cost = _cost(pb, ev, geo, sigma)
    costs.append(cost)
    ng = geo.n_params
    lam, converged, it = 0.0, False, 0
    H, b = _normal_equations(pb, ev, geo, theta, sigma)
    while it < pb.max_iterations and not converged:
        it += 1
        A = H + lam * np.diag(np.maximum(np.diag(H), 1e-9))
        try:
            dx = -np.linalg.solve(A, b)
        except np.linalg.LinAlgError:
            dx = -np.linalg.lstsq(A, b, rcond=None)[0]
        if not np.all(np.isfinite(dx)):
            return LevelResult(
                geo,
                theta,
                it,
                costs,
                False,
                "non-finite step (singular system)",
                ev.visible_fraction,
                float("nan"),
            )
        geo_new, theta_new = geo.updated(dx[:ng]), theta + dx[ng:]
        shift = float(np.abs(control_points(geo_new, pb) - control_points(geo, pb)).max())
        ev_new = evaluate(pb, geo_new, theta_new)
        cost_new = _cost(pb, ev_new, geo_new, sigma) if ev_new.visible.any() else float("inf")
        if np.isfinite(cost_new) and cost_new <= cost:
            stalled = cost - cost_new <= 1e-6 * cost
            geo, theta, ev = geo_new, theta_new, ev_new
            lam = lam / 10.0 if lam > 1e-6 else 0.0
            failure = _check(pb, ev, geo)
            if failure:
                break
            if pb.robust:
                sigma = _sigma(ev)
                cost_new = _cost(pb, ev, geo, sigma)
            cost = cost_new
            costs.append(cost)
            converged = shift < pb.tol_px or stalled
            if not converged:
                H, b = _normal_equations(pb, ev, geo, theta, sigma)
        else:  # a small step that does not lower the cost: at the noise floor of the minimum
            converged = shift < 5.0 * pb.tol_px
            lam = max(10.0 * lam, 1e-4)
            if lam > 1e6:
                break
    vis = ev.visible
    rv = ev.r[:, vis]
    rms = float(np.sqrt(np.mean(rv**2))) if vis.any() else float("nan")
    med = float(np.median(np.abs(rv))) if vis.any() else float("nan")
    return LevelResult(
        geo, theta, it, costs, converged and failure is None, failure, ev.visible_fraction, rms, med
    )


def _check(pb: Problem, ev: Evaluation, geo: GeoState) -> str | None:
    if not (np.all(np.isfinite(geo.G)) and np.all(np.isfinite(geo.e)) and np.all(np.isfinite(ev.r))):
        return "NaN or infinite values in the estimate"
    if np.linalg.cond(geo.G) > 1e7:
        return "degenerate homography G (condition number above 1e7)"
    if ev.visible_fraction < pb.min_visible:
        seen, need = 100 * ev.visible_fraction, 100 * pb.min_visible
        return f"only {seen:.0f} % of the template is visible (< {need:.0f} %)"
    return None
