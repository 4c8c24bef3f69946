"""Self-check of a registration without ground truth: ``ok=True`` must mean the estimate is usable.

The estimator sees only the images and its estimate, so the check uses the residuals of (32) at the
estimate on the finest level and the warp (29) itself:

1. **Warp sanity.**  The warp must be an orientation-preserving, unfolded map of the template: q₃ keeps
   the sign it has at the centre and det ∂p/∂p* stays positive and within a factor
   :data:`_MAX_AREA_SPREAD` of its median over a grid of template pixels (a fold or a near-degenerate
   warp makes it vanish or change sign somewhere).
2. **Inliers.**  The pixels whose residual lies within Tukey's rejection point 4.685 σ (σ = 1.4826·MAD
   of the residuals) must hold :data:`_MIN_INLIERS` of the visible template's information, counted as
   its gradient energy Σ|∇I*|² (the information of (32) about a shift): below it the template is
   mostly occluded, or the fit explains less than half of it.  Counting pixels instead would let the
   flat parts of a photograph (sky), which fit any warp, vouch for a registration their textured
   parts reject.
3. **Local consistency.**  The template is cut into :data:`_TILES` × :data:`_TILES` tiles.  In each, the
   inlier residuals are regressed on the template gradient, r ≈ ∇I*ᵀδ (the first-order expansion of
   (32) for a local shift δ of the warp): δ is the misregistration the warp leaves there.  At the
   optimum the global parameters have removed every shift the model can represent, so δ measures
   what it cannot (a wrong model, an occluder that pulled the fit).  The pixel-weighted RMS of δ over
   the tiles with enough texture, less the part the noise alone gives, must stay below
   :data:`_MAX_MISREGISTRATION_PX`, half the 1 px an estimate may be off and still be used: the read
   is about a lower bound (a tile reads the mean of the error field over it; 16 × 16 tiles of ~13 px
   read 0.4–1.0 of the true RMS error on relief the polynomial ρ* cannot follow), and shifts of
   several pixels leave residuals beyond the rejection point instead, which test 2 counts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from dvs_core.estimation.bases import PolyBasis
from dvs_core.estimation.template import Level
from dvs_core.estimation.warp import GeoState, project

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]

__all__ = ["Check", "inlier_mask", "robust_scale", "self_check", "warp_failure"]

TUKEY = 4.685
"""Tukey's biweight rejection point, in units of the robust scale σ."""
_MIN_INLIERS = 0.5
_TILES = 16
_MAX_MISREGISTRATION_PX = 0.5
_MIN_GRADIENT = 1.0
"""Mean squared template gradient (grey²/px²) a tile needs in its weakest direction to be read: a 1 px
shift then leaves a residual of at least 1 grey level RMS."""
_MAX_AREA_SPREAD = 100.0
_GRID = 9


@dataclass(frozen=True)
class Check:
    """Verdict of :func:`self_check`: ``failure`` is None when the estimate is usable."""

    failure: str | None
    inlier_fraction: float
    """Share of the visible template's gradient energy within the rejection point (test 2)."""
    misregistration_px: float
    """Pixel-weighted RMS of the tiles' residual shifts δ (full-resolution pixels)."""


def robust_scale(r: F32) -> float:
    """σ = 1.4826·MAD of the finite residuals (at least 0.5 grey level, the quantisation floor)."""
    v = r[np.isfinite(r)]
    if v.size == 0:
        return float("nan")
    return max(1.4826 * float(np.median(np.abs(v - np.median(v)))), 0.5)


def inlier_mask(r: F32, sigma: float) -> NDArray[np.bool_]:
    """Pixels (N,) visible and within 4.685 σ in every channel."""
    with np.errstate(invalid="ignore"):
        return np.all(np.abs(r) <= TUKEY * sigma, axis=0)


def warp_failure(geo: GeoState, pn: F64, basis: PolyBasis) -> str | None:
    """Test 1: None if the warp is an orientation-preserving unfolded map over the points ``pn``."""
    h = 1e-3
    pts = np.concatenate([pn, pn + np.array([h, 0.0]), pn + np.array([0.0, h])])
    rho = basis.values(pts) @ geo.c if np.any(geo.e != 0) else np.zeros(len(pts))
    p, q3 = project(geo.G, geo.e, pts, rho)
    n = len(pn)
    centre_sign = np.sign(geo.G[2, 2] + (basis.values(np.zeros((1, 2))) @ geo.c)[0] * geo.e[2])
    if not np.all(np.isfinite(p)) or not np.all(q3 * centre_sign > 0):
        return "invalid warp: part of the template maps behind the camera (q3 changes sign)"
    du, dv = (p[n : 2 * n] - p[:n]) / h, (p[2 * n :] - p[:n]) / h
    det = du[:, 0] * dv[:, 1] - du[:, 1] * dv[:, 0]
    if not np.all(det > 0):
        return "invalid warp: the template is folded or mirrored (det ∂p/∂p* ≤ 0 somewhere)"
    med = float(np.median(det))
    if det.max() > _MAX_AREA_SPREAD * med or det.min() < med / _MAX_AREA_SPREAD:
        spread = f"{_MAX_AREA_SPREAD:.0f}x"
        return f"invalid warp: the local magnification varies by more than {spread} over the template"
    return None


def _grid_points(level: Level) -> F64:
    """About _GRID² template pixels of a level spread over the template (for :func:`warp_failure`)."""
    step = max(len(level.pn) // _GRID**2, 1)
    return level.pn[::step]


def self_check(level: Level, geo: GeoState, r: F32, basis: PolyBasis, px_per_level_px: float) -> Check:
    """Tests 1–3 of the module docstring on a level (``r`` its residuals (C, N) at ``geo``);
    ``px_per_level_px`` converts the level's pixels to full-resolution ones (2^level)."""
    failure = warp_failure(geo, _grid_points(level), basis)
    visible = np.all(np.isfinite(r), axis=0)
    n_vis = int(visible.sum())
    if n_vis == 0:
        return Check(failure or "no template pixel visible", 0.0, float("nan"))
    sigma = robust_scale(r[:, visible][:, ::4])  # every 4th pixel: the scale to 1 %, 4x cheaper
    inl = inlier_mask(r, sigma)
    e_inl, e_vis = _energies(level.grad, inl, visible)
    frac = e_inl / max(e_vis, 1e-12)
    shift = _tile_misregistration(level, r, inl, sigma) * px_per_level_px
    if failure is None and frac < _MIN_INLIERS:
        failure = (
            f"inconsistent: only {100 * frac:.0f} % of the visible template's gradient energy fits the "
            f"estimate (residual within {TUKEY} sigma; < {100 * _MIN_INLIERS:.0f} %)"
        )
    if failure is None and shift > _MAX_MISREGISTRATION_PX:
        failure = (
            f"inconsistent: the residuals show a local misregistration of {shift:.2f} px RMS over the "
            f"template (> {_MAX_MISREGISTRATION_PX} px)"
        )
    return Check(failure, frac, shift)


def _tile_misregistration(level: Level, r: F32, inl: NDArray[np.bool_], sigma: float) -> float:
    """Pixel-weighted RMS over the textured tiles of the shift δ solving Σ g gᵀ δ = Σ g r (level px),
    less the part noise alone would give, E‖δ‖² = σ² tr (Σ g gᵀ)⁻¹ (white residuals of scale σ)."""
    k = _TILES
    a, b, c, bu, bv, count = _tile_sums(level.pn, level.grad, r, inl, np.float32(level.to_level), k)
    tr, det = a + c, a * c - b * b
    lam_min = 0.5 * (tr - np.sqrt(np.maximum(tr * tr - 4.0 * det, 0.0)))
    expected = len(level.pn) / (k * k)
    use = (count >= 0.25 * expected * r.shape[0]) & (lam_min >= _MIN_GRADIENT * np.maximum(count, 1.0))
    if not use.any():
        return 0.0
    du = (c * bu - b * bv)[use] / det[use]
    dv = (a * bv - b * bu)[use] / det[use]
    noise = sigma**2 * tr[use] / det[use]
    w = count[use]
    return float(np.sqrt(max(np.sum(w * (du**2 + dv**2 - noise)), 0.0) / np.sum(w)))


@numba.njit(cache=True, nogil=True)
def _energies(grad, inl, visible):  # type: ignore[no-untyped-def]  # pragma: no cover - jitted
    """Σ|∇I*|² (the information of (32) about a shift) over the inlier and over the visible pixels."""
    e_inl = e_vis = 0.0
    for n in range(grad.shape[1]):
        if not visible[n]:
            continue
        e = 0.0
        for ch in range(grad.shape[0]):
            e += float(grad[ch, n, 0]) ** 2 + float(grad[ch, n, 1]) ** 2
        e_vis += e
        if inl[n]:
            e_inl += e
    return e_inl, e_vis


@numba.njit(cache=True, nogil=True)
def _tile_sums(pn, grad, r, inl, to_level, k):  # type: ignore[no-untyped-def]  # pragma: no cover - jitted
    """Per tile of the k × k grid over the template, the sums over its inlier pixels and channels of
    g_u², g_u g_v, g_v², g_u r, g_v r (g = ∇I* in level pixels) and the count of (pixel, channel)
    terms: (6, k²).  One pass in pixel order, each pixel's channel sum in float32 as numpy would form it
    (so the figures equal numpy's bincount of the same products)."""
    C, N = r.shape
    out = np.zeros((6, k * k))
    for n in range(N):
        if not inl[n]:
            continue
        tu = min(max(int((pn[n, 0] + 1.0) * 0.5 * k), 0), k - 1)
        tv = min(max(int((pn[n, 1] + 1.0) * 0.5 * k), 0), k - 1)
        t = tv * k + tu
        s0 = s1 = s2 = s3 = s4 = np.float32(0.0)
        for ch in range(C):
            gu = grad[ch, n, 0] / to_level
            gv = grad[ch, n, 1] / to_level
            rr = r[ch, n]
            s0 += gu * gu
            s1 += gu * gv
            s2 += gv * gv
            s3 += gu * rr
            s4 += gv * rr
        out[0, t] += s0
        out[1, t] += s1
        out[2, t] += s2
        out[3, t] += s3
        out[4, t] += s4
        out[5, t] += C
    return out
