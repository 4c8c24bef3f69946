"""The model choice by the penalised direct cost, and ok=True only for usable estimates."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from pairs import FIG2, K_HAT, REGION, displaced, pair

from dvs_core.bench import generalisation
from dvs_core.estimation import DirectEstimator, EstimatorOptions
from dvs_core.estimation.check import self_check
from dvs_core.estimation.solver import evaluate
from dvs_core.estimation.warp import GeoState, project
from dvs_core.world.groundtruth import true_correspondences
from dvs_core.world.lighting import Lighting, Spot

SMALL = ([3.0, -2.0, -3.0], [1.0, 2.0, 3.0])
SPOT = Lighting(spot=Spot((0.05, -0.05, 0.0), 0.08, 0.8))


@pytest.mark.parametrize("shape", ["saddle", "plane"])
def test_auto_model_choice_with_a_local_light_spot(shape):
    """The saddle with a light spot was registered planar (0.30 px where parallax gives 0.03 px)."""
    pr = pair(shape, displaced(*SMALL), lighting=SPOT)
    opts = EstimatorOptions(parallax="auto", photometric="surface")
    r = DirectEstimator(pr.ref.image, REGION, K_HAT, options=opts).initialise(pr.cur.image)
    err = pr.error(r)
    print(f"{shape} with a spot: planar={r.planar}, error {err:.4f} px")
    assert r.ok
    assert r.planar == (shape == "plane")
    assert err <= 0.06


def _occluded_fig2(fraction: float = 0.25) -> tuple[object, np.ndarray, float]:
    """The Fig. 2 start pair with a bright square over ``fraction`` of the template's current pixels."""
    pr = pair("saddle", displaced(*FIG2))
    pix, ok = true_correspondences(pr.ref, pr.cur.T_wc)
    x0, y0, w, h = REGION
    grid = np.zeros(pr.ref.image.shape[:2], dtype=bool)
    grid[y0 : y0 + h, x0 : x0 + w] = True
    q = pix[grid.ravel() & ok]
    c = q.mean(axis=0)

    def covered(side: float) -> tuple[float, np.ndarray, np.ndarray]:
        a, b = (c - side / 2).astype(int), (c + side / 2).astype(int)
        inside = (q[:, 0] >= a[0]) & (q[:, 0] < b[0]) & (q[:, 1] >= a[1]) & (q[:, 1] < b[1])
        return float(inside.mean()), a, b

    lo, hi = 1.0, 400.0
    for _ in range(25):
        lo, hi = ((lo + hi) / 2, hi) if covered((lo + hi) / 2)[0] < fraction else (lo, (lo + hi) / 2)
    frac, a, b = covered(hi)
    img = pr.cur.image.copy()
    img[a[1] : b[1], a[0] : b[0]] = 200.0
    return pr, img, frac


def test_occluded_fig2_start_is_not_reported_ok_when_wrong():
    """Robust weights off, the 25 % occluder returned ok=True with a 15 000 px error."""
    pr, img, frac = _occluded_fig2()
    r = DirectEstimator(pr.ref.image, REGION, K_HAT).initialise(img)
    err = pr.error(r)
    print(f"occluded {100 * frac:.0f} %: ok={r.ok} ({r.failure}), error {err:.2f} px")
    assert frac >= 0.24
    assert r.ok is False or err <= 1.0


def test_occluded_fig2_start_registers_with_tukey_weights():
    """With Tukey weights the 25 % occluder returned ok=False: the gain collapsed to 0.3–0.5."""
    pr, img, _ = _occluded_fig2()
    opts = EstimatorOptions(robust=True, robust_kernel="tukey")
    r = DirectEstimator(pr.ref.image, REGION, K_HAT, options=opts).initialise(img)
    err = pr.error(r)
    print(f"occluded, Tukey: ok={r.ok} ({r.failure}), error {err:.3f} px, inliers {r.inlier_fraction:.2f}")
    assert r.ok and not r.planar and err <= 0.2
    assert 0.6 < r.inlier_fraction < 0.9  # the occluder's pixels are the outliers


def test_self_check_reads_a_misregistration_from_the_residuals_alone():
    """A correct estimate passes; the same estimate moved by 1.5 px is read as ≈ 1.5 px and rejected;
    a mirrored warp is rejected as folded."""
    pr = pair("plane", displaced([1.5, -1.0, -2.0], [1.0, -1.5, 2.0]))
    est = DirectEstimator(pr.ref.image, REGION, K_HAT, options=EstimatorOptions(parallax="off"))
    r = est.initialise(pr.cur.image)
    assert r.ok and pr.error(r) < 0.05 and r.misregistration_px < 0.1 and r.inlier_fraction > 0.9
    t = est.template
    lv = t.levels[0]
    pyr = est._pyramid(np.asarray(pr.cur.image, np.float32), 1)
    geo = GeoState(t.N @ r.G @ t.N_inv, np.zeros(3), np.eye(t.rho_basis.size)[0], False, False)
    theta = np.asarray(r.photometric["theta"])
    shift = np.array([[1.0, 0.0, 1.5 / t.scale], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    moved = replace(geo, G=shift @ geo.G)
    ev = evaluate(est._problem(pyr, 0, None), moved, theta)
    check = self_check(lv, moved, ev.r, t.rho_basis, 1.0)
    print(f"1.5 px shift: read {check.misregistration_px:.2f} px, {check.failure}")
    assert 1.0 < check.misregistration_px < 2.0 and check.failure is not None
    mirror = replace(geo, G=np.diag([-1.0, 1.0, -1.0]) @ geo.G)
    assert "folded" in (self_check(lv, mirror, ev.r, t.rho_basis, 1.0).failure or "")


_BENCH = EstimatorOptions(parallax="auto", photometric="surface")


def _bench_pair(seed: int, kind: str, index: int, parallax: str = "auto") -> generalisation.Outcome:
    """Pair ``kind:index`` of ``dvs bench generalisation --seed seed``, registered and scored."""
    rng = generalisation.pair_rng(seed, kind, index)
    return generalisation.run_pair(kind, rng, replace(_BENCH, parallax=parallax), ecc=False)


def test_saturated_photograph_registered_right_is_ok():
    """Saturation on the rocket photograph, 0.05 px off: the previous check found 38 % of the gradient
    energy beyond 4.685 sigma (the edges' resampling residuals) and rejected it."""
    o = _bench_pair(1, "plane", 1)
    print(f"{o.condition} / {o.texture}: ok={o.ok}, planar={o.planar}, error {o.error:.3f} px; {o.failure}")
    assert o.condition == "saturation" and o.ok and o.planar and o.error < 0.1


def test_parallax_bent_where_the_template_has_no_texture_is_not_ok():
    """A plane with a light spot: the parallax model bends the warp 4–8 px over the rocket photograph's
    flat sky, where no residual can check it; chosen by the penalised cost, it was reported ok."""
    o = _bench_pair(1, "plane", 3, parallax="on")
    print(f"ok={o.ok}, planar={o.planar}, error {o.error:.2f} px; {o.failure}")
    assert o.error > 1.0 and not o.ok and "unverified" in (o.failure or "")


def test_registration_far_off_over_an_occluded_low_texture_photograph_is_not_ok():
    """An occluder over the rocket photograph's texture: the warp, 111 px off, fitted its residuals (read
    0.50 px, 64 % inliers) and was reported ok; it passes 27 px from the RANSAC-consistent matches
    (test 5), and the tile read with a local bias and gain is 0.54 px (test 3)."""
    o = _bench_pair(22, "cylinder", 7)
    print(f"{o.condition} / {o.texture}: ok={o.ok}, error {o.error:.1f} px; {o.failure}")
    assert o.error > 10.0 and not o.ok and "inconsistent" in (o.failure or "")


def test_a_step_too_long_for_exp_is_damped_not_raised():
    """A lit cylinder (granite): a coarse multistart pass proposed a step whose exp(Σx_k A_k) overflows;
    the solver raised ValueError out of ``initialise``. It now damps that step like one that raises
    the cost, and the pair registers."""
    o = _bench_pair(52, "cylinder", 14)
    print(f"{o.condition} / {o.texture}: ok={o.ok}, error {o.error:.3f} px; {o.failure}")
    assert o.ok and o.error < 0.1


def test_clipped_pixels_are_left_out_of_the_check():
    """A current image clipped at 255 over part of the template: the clipped pixels leave residuals the
    model (30) cannot explain; the check reads the rest, and reports too little unclipped template."""
    pr = pair("plane", displaced([1.5, -1.0, -2.0], [1.0, -1.5, 2.0]))
    est = DirectEstimator(pr.ref.image, REGION, K_HAT, options=EstimatorOptions(parallax="off"))
    img = np.minimum(pr.cur.image * 1.6 + 40.0, 255.0)
    r = est.initialise(img)
    clipped = float(np.mean(img[REGION[1] : REGION[1] + REGION[3], REGION[0] : REGION[0] + REGION[2]] >= 255))
    err = pr.error(r)
    print(f"{100 * clipped:.0f} % clipped: ok={r.ok}, error {err:.3f} px, read {r.misregistration_px:.2f}")
    assert 0.1 < clipped < 0.7 and r.ok and err < 0.05
    white = np.minimum(pr.cur.image * 4.0 + 100.0, 255.0)
    assert "unclipped" in (est.initialise(white).failure or "")


@pytest.mark.parametrize("channels", [1, 3])
def test_tile_moments_equal_the_bincount_of_the_products(channels):
    """The one-pass tile moments of tests 3–4 give numpy's per-tile bincounts of the same products."""
    from dvs_core.estimation.tiles import tile_moments

    rng = np.random.default_rng(3)
    n, k = 5000, 16
    pn = rng.uniform(-1.2, 1.2, (n, 2))  # some outside [-1, 1]: clipped to the border tiles
    grad = rng.normal(0.0, 30.0, (channels, n, 2)).astype(np.float32)
    ref = rng.uniform(0.0, 255.0, (channels, n)).astype(np.float32)
    r = rng.normal(0.0, 2.0, (channels, n)).astype(np.float32)
    r[0, :10] = np.nan  # not visible: no residual
    inl = rng.uniform(size=n) < 0.8
    to_level = np.float32(37.5)
    A, b, count, centre = tile_moments(pn, grad, ref, r, inl, to_level, k)
    t = np.clip(((pn + 1.0) * 0.5 * k).astype(np.intp), 0, k - 1)
    tile = (t[:, 1] * k + t[:, 0])[inl]
    g = (grad[:, inl, :] / to_level).astype(np.float64)  # the kernel divides in float32
    f = [g[..., 0], g[..., 1], np.ones_like(g[..., 0]), ref[:, inl].astype(np.float64)]
    rr = np.nan_to_num(r[:, inl].astype(np.float64))

    def tsum(x):
        return np.bincount(tile, weights=x.sum(axis=0), minlength=k * k)

    want_A = np.stack([np.stack([tsum(u * v) for v in f], -1) for u in f], -2)
    np.testing.assert_allclose(A, want_A, rtol=1e-9)
    np.testing.assert_allclose(b, np.stack([tsum(u * rr) for u in f], -1), rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(count, np.bincount(tile, minlength=k * k) * channels)
    want = np.stack([np.bincount(tile, weights=pn[inl, j], minlength=k * k) for j in (0, 1)], -1)
    np.testing.assert_allclose(centre, want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("channels", [1, 3])
def test_check_pass_equals_the_numpy_inlier_mask_energies_and_moments(channels):
    """The one-pass inliers, gradient energies and tile moments of tests 2–3, made from the template's
    tile sums less the pixels left out, give what the separate steps give: ``inlier_mask`` with the
    slack 0.5 px·|∇I*|, Σ|∇I*|², ``tile_moments`` of the inliers (test 3) and of the finite pixels
    (test 4), and the inliers' Σ r² per tile (test 8), to rounding."""
    from dvs_core.estimation.check import TUKEY, _check_moments, inlier_mask
    from dvs_core.estimation.tiles import tile_moments, tile_sums

    rng = np.random.default_rng(5)
    n, k, sigma, px = 6000, 16, 1.7, 2.0
    pn = rng.uniform(-1.1, 1.1, (n, 2))
    grad = rng.normal(0.0, 40.0, (channels, n, 2)).astype(np.float32)
    ref = rng.uniform(0.0, 255.0, (channels, n)).astype(np.float32)
    r = rng.standard_t(2.0, (channels, n)).astype(np.float32) * 3.0  # heavy tails: many outliers
    r[:, :20] = np.nan
    finite = np.all(np.isfinite(r), axis=0)
    visible = finite & (rng.uniform(size=n) < 0.9)  # less the clipped pixels
    to_level = np.float32(41.5)
    ts = tile_sums(pn, grad, ref, to_level, k)
    e_inl, e_vis, A, b, count, q, *finite_moments = _check_moments(
        ts.tile, ts.energy, ts.grad_norm, ts.A, ts.count, ts.centre, pn, grad, ref, r, visible, finite,
        True, TUKEY * sigma, 0.5 / px, to_level,
    )
    g = grad / to_level
    inl = inlier_mask(r, sigma, 0.5 / px * np.sqrt(np.sum(g.astype(np.float64) ** 2, axis=2))) & visible
    assert 0.3 < inl.sum() / visible.sum() < 0.95
    energy = np.sum(grad.astype(np.float64) ** 2, axis=(0, 2))
    np.testing.assert_allclose([e_inl, e_vis], [energy[inl].sum(), energy[visible].sum()], rtol=1e-12)
    for got, want in [((A, b, count), tile_moments(pn, grad, ref, r, inl, to_level, k)[:3]),
                      (finite_moments, tile_moments(pn, grad, ref, r, finite, to_level, k))]:  # fmt: skip
        for x, w in zip(got, want, strict=True):
            np.testing.assert_allclose(x, w, rtol=1e-9, atol=1e-9 * np.abs(w).max())
    assert finite_moments[2].sum() > count.sum()
    tile = ts.tile[inl]  # test 8's Σ r² of the inliers per tile
    want_q = np.bincount(tile, weights=np.sum(r[:, inl].astype(np.float64) ** 2, axis=0), minlength=k * k)
    np.testing.assert_allclose(q, want_q, rtol=1e-12)
    e_inl2, e_vis2, *_, count_f, _ = _check_moments(
        ts.tile, ts.energy, ts.grad_norm, ts.A, ts.count, ts.centre, pn, grad, ref, r, visible, finite,
        False, TUKEY * sigma, 0.5 / px, to_level,
    )
    assert (e_inl2, e_vis2) == (e_inl, e_vis) and not count_f.any()  # without test 4's moments: zero


def test_searched_tiles_measure_a_shift_the_linear_read_only_bounds():
    """Test 6 on a real rendered pair: the correct planar estimate reads < 0.1 px; moved by 0.7 px it
    reads 0.7 ± 0.15 px and passes (test 3 reads it above its 0.5 px bound and rejects it); moved by
    3 px, beyond test 3's linear range, it reads 3 ± 0.4 px and fails; moved by 30 px, beyond the
    search window, no tile finds its texture and it fails."""
    from dvs_core.estimation.check import search_failure, search_tiles

    pr = pair("plane", displaced([1.5, -1.0, -2.0], [1.0, -1.5, 2.0]))
    est = DirectEstimator(pr.ref.image, REGION, K_HAT, options=EstimatorOptions(parallax="off"))
    r = est.initialise(pr.cur.image)
    assert r.ok and pr.error(r) < 0.05
    t = est.template
    pb = est._problem(est._pyramid(np.asarray(pr.cur.image, np.float32), 1), 0, None)
    geo = GeoState(t.N @ r.G @ t.N_inv, np.zeros(3), np.eye(t.rho_basis.size)[0], False, False)
    theta = np.asarray(r.photometric["theta"])
    reads = {}
    for px in (0.0, 0.7, 3.0, 30.0):
        moved = replace(geo, G=np.array([[1.0, 0.0, 0.0], [0.0, 1.0, px / t.scale], [0.0, 0.0, 1.0]]) @ geo.G)
        res = evaluate(pb, moved, theta).r
        warped = evaluate(pb, moved, est.model.identity()).r + pb.level.ref
        check = self_check(pb.level, moved, res, t.rho_basis, 1.0, warped)
        failure = search_failure(pb.level, moved, res, t.rho_basis, 1.0, warped)
        searched = search_tiles(pb.level, moved, res, t.rho_basis, 1.0, warped).rms_px
        reads[px] = (check.misregistration_px, searched, check.failure, failure)
        print(
            f"moved {px} px: test 3 reads {check.misregistration_px:.2f}, searched {searched:.2f}; {failure}"
        )
    assert reads[0.0][3] is None and reads[0.0][0] < 0.1
    test3, searched, verdict, _ = reads[0.7]
    assert test3 > 0.5 and abs(searched - 0.7) < 0.15 and verdict is not None and reads[0.7][3] is None
    assert abs(reads[3.0][1] - 3.0) < 0.4 and "searched" in (reads[3.0][3] or "")
    assert "found at the warp" in (reads[30.0][3] or "")  # beyond the window: the texture is not found


def test_terrain_bumps_off_by_pixels_are_not_ok():
    """Terrain at a large motion (brick): the polynomial ρ* misses bumps 3–7 px off while test 3 read
    0.43 px RMS; reported ok at 2.25 px. The searched tiles read 1.7 px (test 6), and the bumps, which
    lose the template's contrast at the warp, are unchecked tiles the parallax field bends (test 4)."""
    o = _bench_pair(52, "terrain", 1)
    print(f"{o.condition} / {o.texture}: ok={o.ok}, error {o.error:.2f} px; {o.failure}")
    assert o.error > 1.0 and not o.ok
    assert (o.failure or "").startswith(("unverified", "inconsistent: searched"))


def test_parallax_bent_under_an_occluder_is_not_ok():
    """A saddle (pebbles) with an occluder: the local gain of test 3 explains the occluded tiles
    (r ≈ α − I*) as registered, and the parallax field bent the warp 4–6 px under the occluder; reported
    ok at 1.08 px. Tiles without the template's contrast (against the typical tile's) are now
    unverified (test 4)."""
    o = _bench_pair(52, "saddle", 28)
    print(f"{o.condition} / {o.texture}: ok={o.ok}, error {o.error:.2f} px; {o.failure}")
    assert o.condition == "occluder" and o.error > 1.0 and not o.ok and "unverified" in (o.failure or "")


def _warp_at(geo: GeoState, t, pn: np.ndarray) -> np.ndarray:
    """The warp (29) of ``geo`` at the normalised template points ``pn``."""
    return project(geo.G, geo.e, pn, t.rho_basis.values(pn) @ geo.c)[0]


def test_ambiguity_reads_the_planar_fits_error_when_the_parallax_fit_is_right():
    """Test 7 on a real rendered saddle pair: the distance between the planar and the parallax fit
    (0.03 px off) is the planar fit's error to within the parallax fit's; the planar warp moved 1.5 px
    away from the parallax one is refused as ambiguous."""
    from dvs_core.estimation.check import ambiguity_failure

    pr = pair("saddle", displaced(*SMALL))
    fits = {}
    for mode in ("off", "on"):
        est = DirectEstimator(pr.ref.image, REGION, K_HAT, options=EstimatorOptions(parallax=mode))
        r = est.initialise(pr.cur.image)
        t = est.template
        geo = GeoState(t.N @ r.G @ t.N_inv, t.N @ r.e, r.coefficients, False, False)
        fits[mode] = (geo, pr.error(r))
    (planar, err_pl), (parallax, err_par) = fits["off"], fits["on"]
    pn = t.levels[0].pn
    d = float(np.sqrt(np.mean(np.sum((_warp_at(planar, t, pn) - _warp_at(parallax, t, pn)) ** 2, axis=1))))
    print(f"planar {err_pl:.3f} px off, parallax {err_par:.3f} px off, {d * t.scale:.3f} px apart")
    assert err_par < 0.05 and 0.1 < err_pl < 1.0
    assert abs(d * t.scale - err_pl) < err_par + 0.01
    assert ambiguity_failure(planar, parallax, t.rho_basis, pn, t.scale) is None
    shift = np.array([[1.0, 0.0, 1.5 / t.scale], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    moved = replace(planar, G=shift @ planar.G)
    assert "ambiguous" in (ambiguity_failure(moved, parallax, t.rho_basis, pn, t.scale) or "")


def test_planar_fit_of_an_occluded_saddle_a_parallax_fit_contradicts_is_not_ok():
    """An occluded saddle (astronaut), fresh seed 57: the planar fit, 1.37 px off, passed tests 0–6 (the
    error lies under the occluder); the parallax fit, which its residuals accept as well, lies 15 px RMS
    away, so nothing seen tells the two apart (test 7)."""
    o = _bench_pair(57, "saddle", 8)
    print(f"{o.condition} / {o.texture}: ok={o.ok}, planar={o.planar}, error {o.error:.2f} px; {o.failure}")
    assert o.condition == "occluder" and o.error > 1.0 and not o.ok and "ambiguous" in (o.failure or "")


def test_refused_planar_start_gives_way_to_a_usable_parallax_fit():
    """A random Fig. 2-sized start of the sweep (320×240, sweep seed 3, sample 52): the penalised cost chose
    the planar fit, 0.60 px off, which test 3 reads at 0.66 px and refuses, and the run stopped at step 1;
    the parallax fit, 0.03 px off, passes every test and is now returned."""
    from dvs_core.scenarios import load_scenario
    from dvs_core.sim.loop import Simulation

    start = {
        "camera.width": 320, "camera.height": 240, "camera.au": 250, "camera.av": 250, "world.seed": 3,
        "initial.translation_cm": [-29.052, -16.782, -60.240],
        "initial.rotation_deg": [-5.333, 16.560, 6.708],
        "assumed.au": 372.63, "assumed.av": 272.78, "assumed.u0": 154.17, "assumed.v0": 102.41,
    }  # fmt: skip
    sim = Simulation(load_scenario("paper-fig2-saddle").with_overrides(start))
    reg = sim.step().registration
    ref, cur = sim.reference_frame, sim.current_frame
    pix, ok = true_correspondences(ref, cur.T_wc, renderer=sim.renderer)
    x0, y0, w, h = sim.template_box
    grid = np.zeros(ref.image.shape[:2], dtype=bool)
    grid[y0 : y0 + h, x0 : x0 + w] = True
    sel = grid.ravel() & ok
    err = float(np.sqrt(np.mean(np.sum((reg.warp(ref.camera.pixel_grid()[sel]) - pix[sel]) ** 2, axis=1))))
    print(f"ok={reg.ok}, planar={reg.planar}, error {err:.3f} px; {reg.failure}")
    assert reg.ok and not reg.planar and err < 0.1


def test_the_tile_search_sums_are_those_of_their_definition():
    """The kernel of test 6 (tile_search._shift_costs) against its definition evaluated by numpy, tile by
    tile and shift by shift, on random images with NaN holes and tiles cut by the image's edge and by
    a mask (both of its paths: shifted boxes inside and finite, and checked pixel by pixel)."""
    from dvs_core.estimation.tile_search import _shift_costs

    rng = np.random.default_rng(3)
    C, H, W, k, R = 2, 40, 36, 4, 4
    T = rng.normal(100, 30, (C, H, W)).astype(np.float32)
    B = (0.8 * np.roll(T, 1, axis=2) + 5 + rng.normal(0, 3, T.shape)).astype(np.float32)
    B[:, 3:6, 20:24] = np.nan  # a hole in one tile's search window
    T[0, 30, 5] = np.nan
    ys, xs = np.mgrid[0:H, 0:W]
    tile = (np.minimum(ys * k // H, k - 1) * k + np.minimum(xs * k // W, k - 1)).astype(np.int64)
    tile[(ys - 20) ** 2 + (xs - 18) ** 2 > 19**2] = -1  # a round template
    mse, rho2, count = _shift_costs(T, B, tile, k, R)
    side = 2 * R + 1
    for tt in range(k * k):
        for j in range(side * side):
            dy, dx = j // side - R, j % side - R
            sse = var = n_all = 0.0
            for ch in range(C):
                shifted = np.full((H, W), np.nan)
                shifted[max(0, -dy) : H - max(0, dy), max(0, -dx) : W - max(0, dx)] = B[
                    ch, max(0, dy) : H + min(0, dy), max(0, dx) : W + min(0, dx)
                ]
                use = (tile == tt) & np.isfinite(T[ch]) & np.isfinite(shifted)
                t, b = T[ch][use].astype(float), shifted[use]
                if use.sum() < 8:
                    continue
                stt, sbb = np.sum((t - t.mean()) ** 2), np.sum((b - b.mean()) ** 2)
                stb = np.sum((t - t.mean()) * (b - b.mean()))
                sse += (stt - stb**2 / sbb) / len(t)
                var += stt / len(t)
                n_all += len(t)
            if n_all == 0:
                assert mse[j, tt] == np.inf
                continue
            assert mse[j, tt] == pytest.approx(sse, rel=1e-3)  # float32 products: 1e-5 here, a pixel 1e-2
            assert rho2[j, tt] == pytest.approx(1 - sse / var, abs=1e-4)
            if dy == dx == 0:
                assert count[tt] == n_all
    best = np.argmin(mse.reshape(side * side, -1), axis=0)
    assert np.mean(best == R * side + R + 1) > 0.8  # B is T moved one pixel right: found at dx = 1


def test_each_tiles_own_scale_refuses_a_fit_whose_occluder_inflated_the_global_one():
    """Test 8 on a generalisation pair that passed tests 0–7 (seed 73, plane 17: an occluder over a
    photograph, 1.002 px off): the global robust scale is inflated, so test 3 reads under its 0.5 px bound;
    with each tile's own scale the read is above it, and ``initialise`` refuses the fit."""
    from dvs_core.bench.generalisation import pair_rng, run_pair
    from dvs_core.estimation import EstimatorOptions

    opts = EstimatorOptions(parallax="auto", photometric="surface", robust=False, robust_kernel="tukey")
    o = run_pair("plane", pair_rng(73, "plane", 17), opts, ecc=False)
    print(f"{o.condition}: ok={o.ok}, error {o.error:.3f} px, read {o.misregistration_px:.2f}; {o.failure}")
    assert o.condition == "occluder" and o.error > 1.0
    assert not o.ok and "own residual scale" in (o.failure or "")
    assert o.misregistration_px < 0.5  # what tests 0–7 saw


def test_a_parallax_fit_another_accepted_parallax_fit_contradicts_is_not_ok():
    """Test 7 between parallax fits, on a generalisation pair that passed tests 0–6 and 8 (seed 78,
    sphere cap 5: an occluder over a photograph, 1.39 px off): the seed of lowest cost failed test 4
    only, its residuals accept it too, and it lies 1.7 px RMS from the fit returned, so ``initialise``
    refuses that fit."""
    from dvs_core.bench.generalisation import pair_rng, run_pair
    from dvs_core.estimation import EstimatorOptions

    opts = EstimatorOptions(parallax="auto", photometric="surface", robust=False, robust_kernel="tukey")
    o = run_pair("sphere_cap", pair_rng(78, "sphere_cap", 5), opts, ecc=False)
    print(f"{o.condition}: ok={o.ok}, planar={o.planar}, error {o.error:.3f} px; {o.failure}")
    assert o.condition == "occluder" and o.error > 1.0 and not o.planar
    assert not o.ok and "ambiguous: another parallax warp" in (o.failure or "")
    assert o.misregistration_px < 0.5 and o.inliers > 0.9  # what tests 2–3 saw


@pytest.mark.parametrize("index", [1, 6])
def test_robust_model_choice_keeps_planes_planar(index):
    """Under robust weights the fits minimise a weighted cost and stop where their steps get short: on
    these planes (fresh seed 79 / 80, saturation over gravel and bark) the robust planar fit's RSS over
    the common pixels was 17 % / 35 % above the parallax fit's, and Schwarz's test chose the parallax
    model.  Refitted by least squares over those pixels, the two agree and the plane stays planar."""
    from dvs_core.bench.generalisation import pair_rng, run_pair

    seed = {1: 79, 6: 80}[index]
    opts = EstimatorOptions(parallax="auto", photometric="surface", robust=True, robust_kernel="tukey")
    o = run_pair("plane", pair_rng(seed, "plane", index), opts, ecc=False)
    print(f"{o.condition}/{o.texture}: ok={o.ok}, planar={o.planar}, error {o.error:.3f} px")
    assert o.condition == "saturation"
    assert o.ok and o.planar and o.error < 0.05
