"""API behaviour: validation, failures, gauges of ρ*, error image, tracking with the twist predictor."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import K_HAT, TRUE_CAMERA, Scene, displaced, reference, render, template_pixels, warp_error

from dvs_core.estimation import DirectEstimator, EstimatorOptions
from dvs_core.geometry import se3_exp

REGION = (200, 120, 240, 240)
SADDLE = Scene(k=1.0, size=0.5)


@pytest.fixture(scope="module")
def ref() -> np.ndarray:
    return reference(SADDLE)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"parallax": "maybe"}, "parallax"),
        ({"photometric": "gamma"}, "photometric"),
        ({"pyramid_levels": 0}, "pyramid_levels"),
        ({"tolerance": -1.0}, "tolerance"),
        ({"min_visible": 1.5}, "min_visible"),
        ({"max_pixels": 10}, "max_pixels"),
        ({"color": "yes"}, "color"),
    ],
)
def test_options_are_validated_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        EstimatorOptions(**kwargs)


def test_bad_inputs_raise_clear_errors(ref):
    with pytest.raises(ValueError, match="region"):
        DirectEstimator(ref, (600, 400, 100, 100), K_HAT)
    with pytest.raises(ValueError, match="K_hat"):
        DirectEstimator(ref, REGION, K_HAT.K)
    with pytest.raises(ValueError, match="grey"):
        DirectEstimator(ref, REGION, K_HAT, options=EstimatorOptions(color=True))
    est = DirectEstimator(ref, REGION, K_HAT)
    bad = ref.copy()
    bad[10, 10] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        est.initialise(bad)
    with pytest.raises(ValueError, match="size"):
        est.initialise(ref[:100])
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        est.initialise(ref).warp(np.zeros(3))


def test_unrelated_image_gives_a_failure_result_not_an_exception(ref):
    noise = np.random.default_rng(1).uniform(0, 255, ref.shape).astype(np.float32)
    r = DirectEstimator(ref, REGION, K_HAT).initialise(noise)
    assert not r.ok and isinstance(r.failure, str) and r.failure


def test_template_out_of_view_is_reported(ref):
    T = displaced([60.0, 0.0, 0.0], [0.0, 0.0, 0.0])  # object leaves the image
    r = DirectEstimator(ref, REGION, K_HAT, options=EstimatorOptions(parallax="off")).initialise(
        render(SADDLE, T)
    )
    assert not r.ok


def test_parallax_gauges_and_maps(ref):
    T = displaced([14.0, -10.0, -4.0], [2.0, 3.0, 4.0])
    est = DirectEstimator(ref, REGION, K_HAT, options=EstimatorOptions(parallax="on", parallax_degree=4))
    r = est.initialise(render(SADDLE, T))
    assert r.ok and not r.planar
    assert abs(np.linalg.det(r.G) - 1.0) < 1e-9
    p = template_pixels(REGION)
    rho = r.rho_at(p)
    A = np.c_[np.ones(len(p)), p - p.mean(axis=0)]
    assert np.abs(A.T @ rho / len(p)).max() < 1e-6  # plane gauge: orthogonal to {1, u, v}
    assert np.sqrt(np.mean(rho**2)) == pytest.approx(1.0, abs=1e-6)  # scale gauge: unit RMS
    _, _, w, h = REGION
    assert r.rho_map.shape == (h, w) and r.rho_map.dtype == np.float32
    np.testing.assert_allclose(r.rho_map.ravel(), rho, atol=1e-4)
    err = est.error_image(render(SADDLE, T), r)
    assert err.shape == (h, w) and err.dtype == np.float32
    ident = DirectEstimator(
        ref, REGION, K_HAT, options=EstimatorOptions(parallax="off", max_iterations=1, pyramid_levels=1)
    ).initialise(ref)
    err_id = est.error_image(render(SADDLE, T), ident)
    rms = float(np.sqrt(np.nanmean(err**2)))
    assert rms < 0.25 * float(np.sqrt(np.nanmean(err_id**2)))
    assert rms == pytest.approx(r.rms, rel=0.3)


def test_tracking_with_the_twist_predictor_keeps_rho_and_follows_the_motion(ref):
    T0 = displaced([14.0, -10.0, -4.0], [2.0, 3.0, 4.0])
    twist, dt = np.array([0.02, -0.01, 0.03, 0.05, -0.08, 0.1]), 0.1
    frames, T = [], T0
    for _ in range(3):
        T = T @ se3_exp(twist * dt)
        frames.append((T, render(SADDLE, T)))
    runs = {}
    for use_twist in (True, False):  # calibrated K̂ here: with K̂ = 900/800 the rotation prediction overshoots
        opts = EstimatorOptions(parallax="on", parallax_degree=4)
        est = DirectEstimator(ref, REGION, TRUE_CAMERA, options=opts)
        r0 = est.initialise(render(SADDLE, T0))
        its, errs = 0, []
        for Tk, img in frames:
            r = est.track(img, twist=twist if use_twist else None, dt=dt if use_twist else None)
            assert r.ok and r.converged
            its += r.cost_history[0]  # cost (32) at the start of the coarsest level
            errs.append(warp_error(r, SADDLE, Tk, REGION))
        runs[use_twist] = (its, max(errs), float(np.linalg.norm(r.coefficients - r0.coefficients)))
    print("tracking (summed starting cost, max error px, |Δc|):", runs)
    for _, err, dc in runs.values():
        assert err <= 0.1
        assert dc < 0.2  # ρ* is refined, not re-solved
    assert runs[True][0] < 0.8 * runs[False][0]  # the predicted start is closer


def test_refine_registers_from_an_outside_seed_and_leaves_the_tracking_state(ref):
    """``refine`` from the identity (a small motion) as ``dvs bench registration`` seeds it: accurate,
    and the estimator then tracks as a twin that never refined."""
    T_far, T_near = (
        displaced([14.0, -10.0, -4.0], [2.0, 3.0, 4.0]),
        displaced([1.0, -1.0, -1.0], [0.5, -0.5, 1.0]),
    )
    opts = EstimatorOptions(parallax="on", parallax_degree=4)
    est, twin = (DirectEstimator(ref, REGION, K_HAT, options=opts) for _ in range(2))
    far, near = render(SADDLE, T_far), render(SADDLE, T_near)
    assert est.initialise(far).ok and twin.initialise(far).ok
    r = est.refine(near, np.eye(3))
    assert r.ok and not r.planar and r.iterations > 0
    assert warp_error(r, SADDLE, T_near, REGION) < 0.05
    a, b = est.track(far), twin.track(far)
    np.testing.assert_array_equal(a.G, b.G)
    np.testing.assert_array_equal(a.coefficients, b.coefficients)
    planar = DirectEstimator(ref, REGION, K_HAT, options=EstimatorOptions(parallax="off")).refine(
        near, np.eye(3)
    )
    assert planar.planar and np.all(planar.e == 0)
    with pytest.raises(ValueError, match="3×3"):
        est.refine(near, np.eye(2))
    with pytest.raises(ValueError, match="finite"):
        est.refine(near, np.full((3, 3), np.nan))


def test_level_problem_is_the_problem_track_solves(ref):
    """Solving the finest level's problem from a converged registration stays at its minimum."""
    from dvs_core.estimation.solver import solve_level
    from dvs_core.estimation.warp import GeoState

    T = displaced([1.0, -1.0, -1.0], [0.5, -0.5, 1.0])
    est = DirectEstimator(ref, REGION, K_HAT, options=EstimatorOptions(parallax="off"))
    img = render(SADDLE, T)
    r = est.initialise(img)
    t = est.template
    geo = GeoState(t.N @ r.G @ t.N_inv, t.N @ r.e, r.coefficients, e_free=False, c_free=False)
    res = solve_level(est.level_problem(img), geo, np.asarray(r.photometric["theta"]))
    assert res.failure is None and res.rms == pytest.approx(r.rms, rel=0.02)
    assert est.level_problem(img, 2).level.index == 2
    with pytest.raises(ValueError, match="level"):
        est.level_problem(img, len(t.levels))


@pytest.mark.parametrize("parallax", ["auto", "on"])
def test_initialise_defers_the_self_checks_without_changing_the_result(monkeypatch, parallax):
    """The Fig. 2 start pair: initialise self-checks a fit only when a verdict needs it (the planar fit
    if chosen, the finished parallax fits up to the first usable one); with every fit checked as it
    ends, the registration is bitwise the same, with the same verdict, and it is usable."""
    from pairs import FIG2, pair
    from pairs import REGION as FIG2_REGION
    from pairs import displaced as fig2_displaced

    p = pair("saddle", fig2_displaced(*FIG2))
    options = EstimatorOptions(parallax=parallax)
    from dvs_core.estimation import estimator

    calls: list[int] = []
    self_check = estimator.self_check
    monkeypatch.setattr(estimator, "self_check", lambda *a: calls.append(1) or self_check(*a))
    deferred = DirectEstimator(p.ref.image, FIG2_REGION, K_HAT, options=options).initialise(p.cur.image)
    n_deferred = len(calls)
    register = DirectEstimator._register
    monkeypatch.setattr(DirectEstimator, "_register", lambda self, *a, check=True: register(self, *a))
    eager = DirectEstimator(p.ref.image, FIG2_REGION, K_HAT, options=options).initialise(p.cur.image)
    n_eager = len(calls) - n_deferred
    a, b = deferred, eager
    print(f"{parallax}: ok={a.ok} error {p.error(a):.4f} px; {n_deferred} of {n_eager} self-checks")
    assert a.ok and a.failure is None and p.error(a) < 0.1
    assert n_deferred < n_eager
    for x, y in [(a.G, b.G), (a.e, b.e), (a.coefficients, b.coefficients)]:
        np.testing.assert_array_equal(x, y)
    assert (a.rms, a.iterations, a.planar, a.failure) == (b.rms, b.iterations, b.planar, b.failure)
    assert a.inlier_fraction == b.inlier_fraction and a.misregistration_px == b.misregistration_px
