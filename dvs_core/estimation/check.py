"""Self-check of a registration without ground truth: ``ok=True`` must mean the estimate is usable.

The estimator sees only the images and its estimate, so the check uses the residuals of (32) at the
estimate on the finest level, the current image sampled at the warp, the template and the warp (29)
itself.  "Usable" means off by at most 1 px over the template (the bench's ok-but-wrong limit); the
thresholds are fractions of it or statistics of the residuals, none fitted to a pair:

0. **What can be read.**  Pixels where the warped current image is clipped (≤ 0.5 or ≥ 254.5) are left
   out: saturation flattens the image, so their residual says nothing about the warp.  At least
   :data:`_MIN_USABLE` of the template must remain.  The median absolute residual must stay below
   0.35 × the template's contrast (and 4 grey levels): above it the fit has diverged, or much of the
   template shows what the photometric model (30) cannot explain (most occluded pairs it refuses are
   within 1 px: the occluder's residuals, not a divergence, so the verdict says both).
1. **Warp sanity.**  The warp must be an orientation-preserving, unfolded map of the template: q₃ keeps
   the sign it has at the centre and det ∂p/∂p* stays positive and within a factor
   :data:`_MAX_AREA_SPREAD` of its median over a grid of template pixels (a fold or a near-degenerate
   warp makes it vanish or change sign somewhere).
2. **Inliers.**  A pixel is an inlier when its residual is what the noise and a misregistration of
   :data:`_SLACK_PX` (half the usable limit) can leave: |r| ≤ 4.685 σ + 0.5 px·|∇I*| (σ = 1.4826·MAD,
   4.685 Tukey's rejection point).  Without the gradient term a correct registration of a photograph
   fails: its flat parts set σ near the quantisation floor and resampling leaves residuals ∝ |∇I*| on
   its edges (on the shipped photographs, registrations a few hundredths of a pixel off keep far less
   than the required share of their gradient energy within 4.685 σ).  The inliers must hold
   :data:`_MIN_INLIERS` of the visible template's information, counted as its gradient energy Σ|∇I*|²
   (the information of (32) about a shift): below it the template is mostly occluded, or the fit
   explains less than half of it.  Counting pixels instead would let the flat parts of a photograph
   (sky), which fit any warp, vouch for a registration their textured parts reject.
3. **Local consistency.**  The template is cut into 16 × 16 tiles (:mod:`~dvs_core.estimation.tiles`).
   In each, the inlier residuals are regressed on the template gradient, a local bias and a local gain,
   r ≈ ∇I*ᵀδ + α + γ(I* − Ī*) (the first-order expansion of (32) for a local shift δ of the warp and a
   local error of (30): a light the gain surface cannot follow, a nearly clipped patch, which
   otherwise read as shifts of pixels at registrations a tenth of a pixel off): δ is the misregistration the
   warp leaves there.  At the optimum the global parameters have removed every shift the model can
   represent, so δ measures what it cannot (a wrong model, an occluder that pulled the fit).  The
   pixel-weighted RMS of δ over the tiles with enough texture, less the part the noise alone gives,
   must stay below :data:`_MAX_MISREGISTRATION_PX`, half the 1 px an estimate may be off: the read
   is about a lower bound (a tile reads the mean of the error field over it, less than its RMS on
   relief the polynomial ρ* cannot follow), and shifts of
   several pixels leave residuals beyond the rejection point instead, which test 2 counts.
4. **What cannot be read.**  Where the template has no texture (the tiles test 3 cannot read), or the
   current image shows less than :data:`_MIN_CONTRAST` of its contrast at the warp (an occluder: the
   local gain of test 3 explains r ≈ α − I* as registered), no residual checks the warp, and the
   parallax field ρ* e of (29) is free to bend it there (over a photograph's flat sky, 4–8 px off while
   every textured tile read < 0.3 px; 60–70 px off over a sky whose textured strip was half occluded;
   4–7 px under occluders over a saddle and a sphere cap).  At the centres of those tiles the warp may
   depart from the homography that best fits it at the checked tiles' centres by at most
   :data:`_MAX_BEND_PX` more than it does at the checked tiles themselves (the bend the residuals
   confirm); a planar warp passes by construction.  A true parallax that grows beyond that over a
   flat region is rejected too (a curved surface seen at a large motion): nothing in the images
   confirms it, and giving the extrapolation credit (a quadratic growth with the distance) let the
   60–70 px cases through.
5. **Features** (``initialise`` only).  The SIFT matches consistent with the RANSAC homography or
   fundamental matrix are evidence independent of the residuals: the warp must pass within
   :data:`_MAX_FEATURE_PX` of them (median).  A registration locked onto the wrong part of a
   low-texture image (an occluder over its texture, 111 px off) fits its residuals, not its matches.
6. **Searched tiles** (``initialise`` only).  Each textured tile is moved over
   the integer shifts of [−4, 4]² px and compared with the template under its own gain and bias
   (:mod:`dvs_core.estimation.tile_search`); the RMS of the shifts that fit it best, refined to
   subpixel, must stay within :data:`MAX_SEARCHED_PX`, the usable limit (terrain bumps 3–7 px off at
   a large motion, where test 3 read 0.43 px RMS, read 1.7 px for a 2.25 px error); and the tiles whose
   texture is found must hold :data:`_MIN_INLIERS` of the template's gradient energy, as in test 2 (over
   a smooth marble texture, registrations 30–90 px off passed tests 0–5).
7. **A second explanation** (``initialise``).  ``initialise`` fits the parallax model from several
   seeds (and the planar one).  When another parallax fit's residuals pass tests 0–3 as well, the
   residuals accept both warps, and whatever tells them apart lies where no residual reads it (no
   texture, hidden, clipped): test 4 shows only that a parallax fit's departure from a homography is
   unconfirmed there, and the absence of that departure in a planar fit, or another departure in
   another parallax fit, is unconfirmed just as much (a planar warp passes test 4 by construction).
   If the other fit were the right one, the returned one would be off by the distance between the two
   warps, so it is usable only if that distance, RMS over the template (the measure of the usable
   limit), stays within :data:`MAX_DISAGREEMENT_PX`, the limit itself, for every such fit.  Where the
   images do decide (the other fit fails tests 0–3), the returned fit stands.  Without this test,
   planar fits of a cylinder seen at a large motion (2.3 px off: the parallax fit, 0.12 px off, was
   2.3 px RMS away) and of an occluded saddle (1.4 px off; the parallax fit bent 14 px RMS under the
   occluder) passed tests 0–6; and a parallax fit of a sphere cap under an occluder, 1.39 px off, passed
   tests 0–6 and 8: the seed of lowest cost, 0.57 px off and 1.65 px RMS from it, had failed test 4
   only.  Their error lay where no tile reads it.
8. **Each tile's own scale** (``initialise``).  Test 3's noise term σ² tr [A⁻¹]_δδ assumes white
   residuals of the global scale σ.  An occluder that pulls the gain surface of (30) misfits the visible
   part as well: σ grows to tens of grey levels, every pixel counts as an inlier and the noise term
   swallows the tiles' shifts (0.00 px read for a cylinder 1.56 px off, whose tiles left 3.6 grey levels
   each to their own fit against σ = 31.8).  Test 3's bound is applied again to the read whose noise
   term takes each tile's own scale, the variance its local fit leaves.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property, partial
from typing import NamedTuple

import cv2
import numba
import numpy as np
from numpy.typing import NDArray

from dvs_core.estimation.bases import PolyBasis
from dvs_core.estimation.template import Level
from dvs_core.estimation.tile_search import Search, searched_misregistration
from dvs_core.estimation.tiles import TILES, add_residual, add_terms, tile_moments
from dvs_core.estimation.warp import GeoState, project

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]

__all__ = [
    "Check", "ambiguity_failure", "clipped_mask", "feature_failure", "inlier_mask", "local_scale_failure",
    "robust_scale",
    "search_failure", "search_tiles", "self_check", "shift_slack", "warp_failure",
]

TUKEY = 4.685
"""Tukey's biweight rejection point, in units of the robust scale σ."""
_MIN_INLIERS = 0.5
_SLACK_PX = 0.5
"""Misregistration (full-resolution px) a pixel's residual may show, on top of the noise, and still count
as an inlier (test 2): half the usable limit; resampling and blur leave residuals ∝ |∇I*| at a correct
estimate."""
_MAX_MEDIAN, _MIN_MEDIAN = 0.35, 4.0
"""Divergence: a median absolute residual above 0.35 × the template's contrast (std) and 4 grey levels."""
_MIN_USABLE = 0.25
"""Share of the template that must be visible and unclipped for the check to read it."""
_CLIP_LOW, _CLIP_HIGH = 0.5, 254.5
_MAX_BEND_PX = 1.0
_MIN_CONTRAST = 0.5
"""Test 4: share κ of the template's local contrast a tile of the current image must show at the warp for
its texture to check the warp, κ = 1 + γ (γ the local gain error of test 3) over its median over the
textured tiles: an occluder or a patch the warp misses shows none (1 + γ ≈ 0: r ≈ α − I*), a light the
gain surface cannot follow changes it by tens of %, and an occluder that pulls the gain of (30) to
0.5 lowers every tile's 1 + γ alike."""
_MAX_FEATURE_PX, _MIN_FEATURES = 2.0, 15
"""Test 5: 1 px the estimate may be off plus 1 px for the localisation of SIFT keypoints."""
"""Test 4: the warp the residuals cannot check may depart this far (full-resolution px) from the rigid
extrapolation of the part they check: as far as an estimate may be off and still be used."""
_MAX_MISREGISTRATION_PX = 0.5
MAX_SEARCHED_PX = 1.0
"""Test 6: the usable limit itself, on the RMS of the searched shifts (current-image pixels), which is
not a lower bound."""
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
    residuals_fit: bool = False
    """Tests 0–3 pass: the residuals accept the warp (test 4 may still refuse what they cannot see)."""
    local_read: Callable[[], float] | None = field(default=None, repr=False, compare=False)
    """Makes test 8's read from tests 2–3's tile moments (kept by the check, ≈ 0.5 ms to run)."""

    @cached_property
    def local_misregistration_px(self) -> float:
        """Test 3's read with each tile's own residual scale for the noise term (test 8), made on first
        use (``initialise`` reads it; a tracked frame does not)."""
        return self.local_read() if self.local_read is not None else float("nan")


def robust_scale(r: F32) -> float:
    """σ = 1.4826·MAD of the finite residuals (at least 0.5 grey level, the quantisation floor)."""
    v = r[np.isfinite(r)]
    if v.size == 0:
        return float("nan")
    return max(1.4826 * float(np.median(np.abs(v - np.median(v)))), 0.5)


def inlier_mask(r: F32, sigma: float, slack: F64 | float = 0.0) -> NDArray[np.bool_]:
    """Pixels (N,) visible and within 4.685 σ + ``slack`` (per channel and pixel, or one number) in every
    channel."""
    with np.errstate(invalid="ignore"):
        return np.all(np.abs(r) <= TUKEY * sigma + slack, axis=0)


def shift_slack(level: Level, px_per_level_px: float) -> F64:
    """The residual (C, N) a misregistration of :data:`_SLACK_PX` full-resolution pixels leaves on a level:
    0.5 px·|∇I*| (resampling and blur leave residuals ∝ |∇I*| at a correct estimate)."""
    return _SLACK_PX / px_per_level_px * level.tiles.grad_norm  # |∇I*| in level pixels, cached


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


def clipped_mask(warped: F32) -> NDArray[np.bool_]:
    """Template pixels (N,) whose warped current intensity (C, N) is clipped in some channel (≤ 0.5 or
    ≥ 254.5 grey levels): saturation flattens the image there, so its residual says nothing about the
    warp (and (30) cannot follow it)."""
    with np.errstate(invalid="ignore"):
        return np.any((warped <= _CLIP_LOW) | (warped >= _CLIP_HIGH), axis=0)


def self_check(
    level: Level, geo: GeoState, r: F32, basis: PolyBasis, px_per_level_px: float, warped: F32 | None = None
) -> Check:
    """Tests 0–3 of the module docstring on a level (``r`` its residuals (C, N) at ``geo``; ``warped`` the
    current image sampled at the warp, for the clipped pixels); ``px_per_level_px`` converts the level's
    pixels to full-resolution ones (2^level)."""
    failure = warp_failure(geo, _grid_points(level), basis)
    finite = np.all(np.isfinite(r), axis=0)
    visible = finite & ~clipped_mask(warped) if warped is not None else finite
    n_vis = int(visible.sum())
    if n_vis < _MIN_USABLE * len(visible):
        share = 100 * n_vis / max(len(visible), 1)
        failure = failure or f"only {share:.0f} % of the template is visible and unclipped"
        return Check(failure, 0.0, float("nan"))
    seen = r if n_vis == len(visible) else r[:, visible]
    rv = seen[:, ::4]  # every 4th pixel: the scale to 1 %, 4x cheaper
    median = float(np.median(np.abs(rv)))
    contrast = level.contrast if n_vis == len(visible) else float(np.std(level.ref[:, visible]))
    if failure is None and median > max(_MAX_MEDIAN * contrast, _MIN_MEDIAN):
        failure = (
            f"unexplained: the median absolute residual is {median:.1f} grey levels after registration "
            f"(> {_MAX_MEDIAN} x the template's contrast and {_MIN_MEDIAN:.0f}): the fit diverged, or much "
            f"of the template shows what the photometric model cannot explain (an occluder, clipping)"
        )
    sigma = robust_scale(rv)
    parallax = bool(np.any(geo.e != 0))  # test 4 reads the moments of every finite pixel
    ts = level.tiles
    e_inl, e_vis, A, b, count, q, *finite_moments = _check_moments(
        ts.tile, ts.energy, ts.grad_norm, ts.A, ts.count, ts.centre, level.pn, level.grad, level.ref, r,
        visible, finite, parallax, TUKEY * sigma, _SLACK_PX / px_per_level_px, np.float32(level.to_level),
    )  # Σ|∇I*|² over the inliers and the visible pixels (the information about a shift); tile moments
    frac = e_inl / max(e_vis, 1e-12)
    fits = _tile_fits(A, b, count, _min_count(level))
    shift = _read(fits, sigma**2) * px_per_level_px
    local = partial(_own_scale_read, fits, q, px_per_level_px)
    if failure is None and frac < _MIN_INLIERS:
        failure = (
            f"inconsistent: only {100 * frac:.0f} % of the visible template's gradient energy fits the "
            f"estimate (residual within {TUKEY} sigma + {_SLACK_PX} px of gradient; "
            f"< {100 * _MIN_INLIERS:.0f} %)"
        )
    if failure is None and shift > _MAX_MISREGISTRATION_PX:
        failure = (
            f"inconsistent: the residuals show a local misregistration of {shift:.2f} px RMS over the "
            f"template (> {_MAX_MISREGISTRATION_PX} px)"
        )
    residuals_fit = failure is None
    px = level.to_level * px_per_level_px
    bend, supported = (  # a planar warp is a homography
        _unverified_bend(level, geo, basis, tuple(finite_moments), r.shape[0], px) if parallax else (0.0, 0.0)
    )
    if failure is None and bend > _MAX_BEND_PX + supported:
        failure = (
            f"unverified: where the template has no texture or is hidden the parallax field bends the warp "
            f"{bend:.1f} px away from the homography of the checked part (> {_MAX_BEND_PX} px more than the "
            f"{supported:.1f} px it bends there)"
        )
    return Check(failure, frac, shift, residuals_fit, local)


def local_scale_failure(check: Check | None) -> str | None:
    """Test 8 (``initialise``): test 3's bound on the read that takes each tile's own residual scale."""
    if check is None or not check.local_misregistration_px > _MAX_MISREGISTRATION_PX:
        return None
    return (
        f"inconsistent: against each tile's own residual scale the residuals show a local misregistration "
        f"of {check.local_misregistration_px:.2f} px RMS over the template (> {_MAX_MISREGISTRATION_PX} px)"
    )


def search_failure(
    level: Level, geo: GeoState, r: F32, basis: PolyBasis, px_per_level_px: float, warped: F32
) -> str | None:
    """Test 6 (``initialise``) on the tiles searched for their texture (:func:`search_tiles`)."""
    return _search_verdict(search_tiles(level, geo, r, basis, px_per_level_px, warped))


def search_tiles(
    level: Level, geo: GeoState, r: F32, basis: PolyBasis, px_per_level_px: float, warped: F32
) -> Search:
    """Test 6's measurement (:mod:`dvs_core.estimation.tile_search`), shifts in full-resolution px of the
    current image over the tiles test 3 calls textured; ``r`` the residuals (C, N) at ``geo`` (for the
    visible pixels), ``warped`` the current image sampled at the warp (for the clipped ones)."""
    visible = np.all(np.isfinite(r), axis=0) & ~clipped_mask(warped)
    if visible.all():  # the template's own sums over every pixel (the same sums: no pass)
        A, count = level.tiles.A, level.tiles.count
    else:
        A, _, count, _ = _moments(level, np.zeros_like(warped), visible)
    textured = _textured(A, count)
    seen = np.where(visible, warped, np.float32(np.nan))
    scale = _magnification(geo, basis) * px_per_level_px  # current full-resolution px per level px
    energy = A[:, 0, 0] + A[:, 1, 1]
    return searched_misregistration(level, seen, textured, energy, TILES, _min_count(level), scale)


def _search_verdict(s: Search) -> str | None:
    if s.found < _MIN_INLIERS:
        return (
            f"inconsistent: the template's texture is found at the warp in only {100 * s.found:.0f} % of "
            f"its gradient energy (< {100 * _MIN_INLIERS:.0f} %)"
        )
    if s.rms_px > MAX_SEARCHED_PX:
        return (
            f"inconsistent: searched tile by tile, the template's texture lies {s.rms_px:.2f} px RMS away "
            f"from the warp (> {MAX_SEARCHED_PX} px)"
        )
    return None


def _magnification(geo: GeoState, basis: PolyBasis) -> float:
    """Linear magnification of the warp (29) at the template's centre (current per template length)."""
    h = 0.05
    pts = np.array([[0.0, 0.0], [h, 0.0], [0.0, h]])
    p, _ = project(geo.G, geo.e, pts, basis.values(pts) @ geo.c)
    a, b = p[1] - p[0], p[2] - p[0]
    return float(np.sqrt(abs(a[0] * b[1] - a[1] * b[0])) / h)


def feature_failure(
    geo: GeoState, basis: PolyBasis, ref_n: F64, cur_n: F64, px_per_unit: float
) -> str | None:
    """Test 5 (``initialise``): the RANSAC-consistent SIFT matches (template points ``ref_n``, current
    points ``cur_n``, normalised) are evidence the residuals do not give; the warp must pass within
    :data:`_MAX_FEATURE_PX` of them (median over at least :data:`_MIN_FEATURES` matches)."""
    if len(ref_n) < _MIN_FEATURES:
        return None
    rho = basis.values(ref_n) @ geo.c if np.any(geo.e != 0) else np.zeros(len(ref_n))
    p, _ = project(geo.G, geo.e, ref_n, rho)
    d = float(np.median(np.linalg.norm(p - cur_n, axis=1))) * px_per_unit
    if np.isfinite(d) and d <= _MAX_FEATURE_PX:
        return None
    return (
        f"inconsistent: the warp passes {d:.1f} px (median) from the {len(ref_n)} RANSAC-consistent feature "
        f"matches (> {_MAX_FEATURE_PX} px)"
    )


MAX_DISAGREEMENT_PX = 1.0
"""Test 7: RMS distance (full-resolution px) over the template between the returned fit and another
parallax fit the residuals accept as well: the usable limit, the returned fit's error if the other one is
right."""


def ambiguity_failure(
    kept: GeoState, alternative: GeoState, basis: PolyBasis, pn: F64, px_per_unit: float
) -> str | None:
    """Test 7 (``initialise``): None if the warp of ``alternative`` (another parallax fit whose residuals
    pass tests 0–3) stays within :data:`MAX_DISAGREEMENT_PX` RMS of the ``kept`` one (planar or
    parallax) over the template points ``pn`` (normalised; ``px_per_unit`` converts to pixels)."""
    rho = basis.values(pn)
    p_kept, _ = project(kept.G, kept.e, pn, rho @ kept.c)  # e = 0: the planar warp, whatever ρ*
    p_alt, _ = project(alternative.G, alternative.e, pn, rho @ alternative.c)
    d = float(np.sqrt(np.mean(np.sum((p_kept - p_alt) ** 2, axis=1)))) * px_per_unit
    if np.isfinite(d) and d <= MAX_DISAGREEMENT_PX:
        return None
    model = "planar" if not np.any(kept.e) else "parallax"
    return (
        f"ambiguous: another parallax warp the residuals accept as well lies {d:.1f} px RMS from the "
        f"{model} one returned (> {MAX_DISAGREEMENT_PX} px); what tells them apart is not seen or not "
        f"textured"
    )


def _unverified_bend(
    level: Level,
    geo: GeoState,
    basis: PolyBasis,
    moments: tuple[F64, F64, F64, F64],
    channels: int,
    px_per_unit: float,
) -> tuple[float, float]:
    """Test 4 of a parallax warp: (bend, supported), from the tile moments (A, b, count, Σ p_n) of
    :func:`~dvs_core.estimation.tiles.tile_moments` over the pixels whose residuals (``channels`` of
    them) are finite.  ``bend``:
    the largest distance (full-resolution px) at the centres of the unchecked tiles (untextured, or
    without the template's contrast at the warp) between the warp (29) and the homography that best fits
    it at the centres of the checked ones.  ``supported``: the largest distance at those (the bend the
    residuals confirm)."""
    A, b, count, centre = moments
    present = count >= _min_count(level)
    textured = present & _textured(A, count)
    gain = 1.0 + np.linalg.solve(A + 1e-9 * np.eye(4), b[:, :, None])[:, 3, 0]  # 1 + γ of test 3
    if textured.any():  # κ: against the typical tile (an occluder pulls the global gain of (30) to 0.5)
        textured &= gain >= _MIN_CONTRAST * float(np.median(gain[textured]))
    flat = present & ~textured
    if not flat.any() or textured.sum() < 4:
        return 0.0, 0.0
    centre = centre / np.maximum(count / channels, 1.0)[:, None]
    p, _ = project(geo.G, geo.e, centre, basis.values(centre) @ geo.c)
    H, _ = cv2.findHomography(centre[textured], p[textured], 0)
    if H is None:
        return float("inf"), float("inf")
    q = np.c_[centre, np.ones(len(centre))] @ H.T
    d = np.linalg.norm(q[:, :2] / q[:, 2:] - p, axis=1) * px_per_unit
    return float(np.max(d[flat])), float(np.max(d[textured]))


def _own_scale_read(fits: _TileFits, rr: F64, px: float) -> float:
    """Test 8's read (full-resolution px): :func:`_read` with each tile's own scale, the variance its local
    fit leaves, s² = (Σ r² − bᵀA⁻¹b) / (count − 4) (``rr`` the inliers' Σ r² per tile)."""
    left = rr[fits.tiles] - np.einsum("ti,ti->t", fits.b, fits.x)  # Σ r² − bᵀA⁻¹b
    return _read(fits, np.maximum(left, 0.0) / np.maximum(fits.weight - 4.0, 1.0)) * px


def _min_count(level: Level) -> float:
    """(pixel, channel) terms a tile needs to be read: a quarter of a full tile's share of the template."""
    return 0.25 * level.ref.shape[0] * len(level.pn) / TILES**2


def _moments(level: Level, r: F32, sel: NDArray[np.bool_]) -> tuple[F64, F64, F64, F64]:
    """:func:`~dvs_core.estimation.tiles.tile_moments` of a level over the pixels ``sel``."""
    return tile_moments(level.pn, level.grad, level.ref, r, sel, np.float32(level.to_level), TILES)


def _textured(A: F64, count: F64) -> NDArray[np.bool_]:
    """Tiles whose template gradient reads a shift in every direction: the weakest eigenvalue of their
    gradient moments (A's δ block) at least :data:`_MIN_GRADIENT` per (pixel, channel) term."""
    return _weakest(A[:, :2, :2]) >= _MIN_GRADIENT * np.maximum(count, 1.0)


def _weakest(S: F64) -> F64:
    """Smaller eigenvalue of each symmetric 2 × 2 matrix of S (m, 2, 2)."""
    tr, det = S[:, 0, 0] + S[:, 1, 1], S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] ** 2
    return 0.5 * (tr - np.sqrt(np.maximum(tr * tr - 4.0 * det, 0.0)))


class _TileFits(NamedTuple):
    """Test 3's local fits r ≈ ∇I*ᵀδ + α + γ·I* (level px; α, γ a local bias and gain error: a light the
    gain surface cannot follow, the clipping of a nearly saturated patch) over the textured tiles it
    reads: their indices, b, (δ, α, γ) = A⁻¹b, tr [A⁻¹]_δδ and the count of (pixel, channel) terms
    (the weight)."""

    tiles: NDArray[np.intp]
    b: F64
    x: F64
    trace: F64
    weight: F64


def _tile_fits(A: F64, b: F64, count: F64, min_count: float) -> _TileFits:
    """The local fits of the tiles of at least ``min_count`` terms whose template gradient reads a shift
    in every direction once α and γ are free; A, b, count: the inliers' tile moments
    (:func:`_check_moments`)."""
    use = np.flatnonzero(count >= min_count)
    inv = np.linalg.inv(A[use] + 1e-9 * np.eye(4))
    cov = inv[:, :2, :2]  # (A⁻¹)_δδ: its inverse is the information about δ with α, γ free
    textured = _weakest(np.linalg.inv(cov)) >= _MIN_GRADIENT * count[use]
    bt = b[use][textured]
    x = np.einsum("tij,tj->ti", inv[textured], bt)
    trace = cov[textured, 0, 0] + cov[textured, 1, 1]
    return _TileFits(use[textured], bt, x, trace, count[use][textured])


def _read(fits: _TileFits, var: F64 | float) -> float:
    """Pixel-weighted RMS over the tiles of ``fits`` of their shift δ, less the part noise alone would
    give, E‖δ‖² = var · tr [A⁻¹]_δδ (white residuals of variance ``var``: σ² in test 3, each tile's own
    in test 8); 0 without a tile to read."""
    if not len(fits.tiles):
        return 0.0
    x, w = fits.x, fits.weight
    noise = var * fits.trace
    return float(np.sqrt(max(np.sum(w * (x[:, 0] ** 2 + x[:, 1] ** 2 - noise)), 0.0) / np.sum(w)))


@numba.njit(cache=True, nogil=True)
def _check_moments(  # type: ignore[no-untyped-def]  # pragma: no cover - jitted
    tile, energy, grad_norm, A_all, count_all, centre_all, pn, grad, ref, r, visible, finite, with_finite,
    tukey_sigma, slack_per_grad, to_level,
):
    """Tests 2–3 in one pass over the pixels, and with ``with_finite`` the tile moments test 4 reads,
    from the template's tile sums (:class:`~dvs_core.estimation.tiles.TileSums`: ``tile``, ``energy``,
    ``grad_norm``, ``A_all``, ``count_all``, ``centre_all``).  A visible pixel is an inlier when
    |r| ≤ 4.685 σ (``tukey_sigma``) + ``slack_per_grad``·|∇I*| (level pixels) in every channel.
    Returns Σ|∇I*|² (normalised units) over the inliers and over the visible pixels, the inliers' tile
    moments of :func:`~dvs_core.estimation.tiles.tile_moments` (A, b, count) and Σ r², and those of the
    ``finite`` pixels (A, b, count, Σ p_n; zero without ``with_finite``).  A and the counts are the
    template's sums less the pixels left out (outliers, hidden pixels: a few), b is summed over the
    pixels kept."""
    C, N = r.shape
    A, count = A_all.copy(), count_all.copy()
    b = np.zeros((A.shape[0], 4))
    if with_finite:
        A_f, count_f, centre_f = A_all.copy(), count_all.copy(), centre_all.copy()
    else:
        A_f, count_f, centre_f = np.zeros_like(A), np.zeros_like(count), np.zeros_like(centre_all)
    b_f = np.zeros_like(b)
    q = np.zeros(A.shape[0])  # the inliers' Σ r² per tile (test 8)
    left = np.empty(N, np.int64)  # pixels left out of the inliers' moments
    hidden = np.empty(N, np.int64)  # of the finite pixels' (subtracted after the loop: it runs 8x faster)
    n_left = n_hidden = 0
    e_inl = e_vis = 0.0
    for n in range(N):
        t = tile[n]
        if with_finite:
            if finite[n]:
                add_residual(b_f, t, grad, ref, r, n, to_level)
            else:
                hidden[n_hidden] = n
                n_hidden += 1
        inlier = visible[n]
        if inlier:
            e_vis += energy[n]
            for ch in range(C):
                inlier = inlier and abs(float(r[ch, n])) <= tukey_sigma + slack_per_grad * grad_norm[ch, n]
        if inlier:
            e_inl += energy[n]
            add_residual(b, t, grad, ref, r, n, to_level)
            for ch in range(C):
                rr = np.float64(r[ch, n])
                q[t] += rr * rr
        else:
            left[n_left] = n
            n_left += 1
    f = np.empty(4)
    for i in range(n_left):
        add_terms(A, count, tile[left[i]], grad, ref, left[i], to_level, -1.0, f)
    for i in range(n_hidden):
        n = hidden[i]
        add_terms(A_f, count_f, tile[n], grad, ref, n, to_level, -1.0, f)
        centre_f[tile[n], 0] -= pn[n, 0]
        centre_f[tile[n], 1] -= pn[n, 1]
    return e_inl, e_vis, A, b, count, q, A_f, b_f, count_f, centre_f
