"""Tracking: planar to parallax as the parallax becomes observable; the planar predictor; the
stopping rule and the tracking window."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from pairs import K_HAT, REGION, TRUE_CAMERA, Pair, displaced, renderer

from dvs_core.estimation import DirectEstimator, EstimatorOptions, solver
from dvs_core.estimation.solver import control_points, evaluate, solve_level
from dvs_core.geometry import se3_exp, sl3_exp
from dvs_core.world.scene import reference_pose


@pytest.mark.parametrize("parallax", ["auto", "on"])
def test_tracking_from_the_reference_takes_up_the_parallax_as_the_baseline_grows(parallax):
    """Initialised at the reference (no parallax visible), the tracker stayed planar for good (auto) or
    kept the ρ* of the reference (on): 0.024 px rising to 0.27 px over 30 frames."""
    rd = renderer("saddle")
    ref = rd.render(reference_pose())
    est = DirectEstimator(ref.image, REGION, K_HAT, options=EstimatorOptions(parallax=parallax))
    assert est.initialise(ref.image).ok
    twist, dt, T = np.array([0.06, -0.04, 0.05, 0.02, 0.03, -0.02]), 0.1, reference_pose()
    errors, planar = [], []
    for _ in range(8):
        T = T @ se3_exp(twist * dt)
        cur = rd.render(T)
        r = est.track(cur.image, twist=twist, dt=dt)
        assert r.ok
        errors.append(Pair(ref, cur, "saddle").error(r))
        planar.append(r.planar)
    print(f"parallax={parallax}: planar {planar}, errors {np.round(errors, 3)}")
    assert not planar[-1] and max(errors[2:]) <= 0.03 and max(errors) <= 0.1  # planar lock-in: 0.64 px


def test_planar_tracking_predicts_the_translation_through_the_plane():
    """A camera circling the plane (translation and rotation cancel in the image): the rotation-only
    prediction was worse than none; with the learnt plane vector the predicted start is 3x closer."""
    rd = renderer("plane")
    ref = rd.render(reference_pose())
    twist, dt = np.array([0.3, 0.0, 0.0, 0.0, -0.3, 0.0]), 0.1
    starts = {}
    for use in (True, False):
        est = DirectEstimator(ref.image, REGION, TRUE_CAMERA, options=EstimatorOptions(parallax="off"))
        T = reference_pose() @ se3_exp(twist * dt)
        assert est.initialise(rd.render(T).image).ok
        costs = []
        for _ in range(6):
            T = T @ se3_exp(twist * dt)
            cur = rd.render(T)
            r = est.track(cur.image, twist=twist if use else None, dt=dt if use else None)
            assert r.ok and r.planar and Pair(ref, cur, "plane").error(r) < 0.02
            costs.append(r.cost_history[0])  # cost (32) at the predicted start
        starts[use] = costs
    print("starting costs with / without the twist:", np.round(starts[True], 1), np.round(starts[False], 1))
    assert max(starts[True][2:]) < np.median(starts[False][2:]) / 3
    assert starts[True][0] <= starts[False][0] * 1.01  # no translation prediction before b is learnt


def _tracked_saddle(frames: int = 3) -> tuple[DirectEstimator, np.ndarray]:
    """An estimator tracking the saddle from a Fig. 2-like start 5 cm / 3.6° away, and its last image."""
    rd = renderer("saddle")
    T = displaced([4.0, -3.0, -5.0], [2.0, 1.5, 3.0])
    est = DirectEstimator(rd.render(reference_pose()).image, REGION, K_HAT)
    image = rd.render(T).image
    assert est.initialise(image).ok
    twist, dt = np.array([0.03, -0.02, 0.04, 0.02, 0.01, -0.02]), 0.05
    for _ in range(frames):
        T = T @ se3_exp(twist * dt)
        image = rd.render(T).image
        assert est.track(image, twist=twist, dt=dt).ok
    return est, image


def test_a_level_stops_before_the_step_below_tolerance_without_a_pass_to_confirm_it(monkeypatch):
    """The stopping rule on a real tracked frame: the level returns where the next step (solved from the
    last pass) moves the control points < tol, without the pass that would take it; iterating on to the
    minimum (tol 0) moves them less than 2·tol more, and the last step it took was not below tol."""
    est, image = _tracked_saddle()
    geo, theta = est._state
    geo = replace(geo, c_free=True, G=geo.G @ sl3_exp(np.array([4e-3, -3e-3, 0, 0, 2e-3, 0, 0, 0])))
    pb = est._problem(est._pyramid(image, 1, geo), 0, None)
    passes = []
    monkeypatch.setattr(solver, "evaluate", lambda *a: passes.append(1) or evaluate(*a))
    res = solve_level(pb, geo, theta)
    assert res.converged and res.failure is None and 2 <= res.iterations <= 6
    assert len(passes) == res.iterations + 1  # the start and one pass per step taken, none more
    ev = evaluate(pb, res.geo, res.theta)
    H, b = solver._system(pb, ev, res.geo)
    dx = -np.linalg.solve(H, b)
    cp = control_points(res.geo, pb.control_rho, pb.px_per_unit)
    nxt = control_points(res.geo.updated(dx[: res.geo.n_params]), pb.control_rho, pb.px_per_unit)
    assert np.abs(nxt - cp).max() < pb.tol_px
    before = solve_level(replace(pb, max_iterations=res.iterations - 1), geo, theta)  # the last step: needed
    assert np.abs(control_points(before.geo, pb.control_rho, pb.px_per_unit) - cp).max() >= pb.tol_px
    full = solve_level(replace(pb, tol_px=0.0, max_iterations=res.iterations + 4), geo, theta)
    far = np.abs(control_points(full.geo, pb.control_rho, pb.px_per_unit) - cp).max()
    print(f"iterations {res.iterations}, next step {np.abs(nxt - cp).max():.4f} px, minimum {far:.4f} px")
    assert far < 2 * pb.tol_px


F32_GREY = 1e-3  # float32 carries ≈ 1.5e-5 grey at 255: ample for a few roundings, far below the noise


def test_the_tracking_window_gives_the_whole_level_pass_and_falls_back_when_the_warp_leaves_it():
    """Tracking takes the gradients on the window the template warps to: the pass equals the whole
    level's, also for a warp 40 px away that leaves the window (the pass then runs on the whole level).
    Equal to float32 rounding, not bit for bit: the window's pyramid is filtered over another extent,
    and the vectorised loops of the two paths may add in another order on another CPU."""
    est, image = _tracked_saddle(frames=1)
    geo, theta = est._state
    geo = replace(geo, c_free=True)
    img = np.asarray(image, dtype=np.float32)
    whole = est._problem(est._pyramid(img, 1), 0, None)
    win = est._problem(est._pyramid(img, 1, geo), 0, None)
    assert win.window is not None and win.stack.size < whole.stack.size / 3
    for dx_px in (0.0, 40.0):
        g = replace(geo, G=geo.G @ np.array([[1.0, 0.0, dx_px / est.template.scale], [0, 1, 0], [0, 0, 1]]))
        a, b = evaluate(whole, g, theta), evaluate(win, g, theta)
        np.testing.assert_allclose(b.r, a.r, rtol=0, atol=F32_GREY)  # NaN (not seen) at the same pixels
        np.testing.assert_allclose(b.warped, a.warped, rtol=0, atol=F32_GREY)
        assert a.n_visible == b.n_visible == len(whole.level.pn)
        np.testing.assert_allclose(b.H, a.H, rtol=1e-6, atol=1e-9 * np.abs(a.H).max())
        np.testing.assert_allclose(b.b, a.b, rtol=1e-6, atol=1e-9 * np.abs(a.b).max())


def test_tracking_carries_the_correction_of_the_predicted_g_to_the_next_frame():
    """K̂ = 900/800 for a 500 px camera biases the twist prediction steadily: each frame needed 3-5 ESM
    iterations to correct the same error.  Carried to the next frame (G only), the correction leaves
    1-2, and the estimate stays as accurate."""
    rd = renderer("saddle")
    ref = rd.render(reference_pose())
    T = displaced([4.0, -3.0, -5.0], [2.0, 1.5, 3.0])
    est = DirectEstimator(ref.image, REGION, K_HAT)
    assert est.initialise(rd.render(T).image).ok
    twist, dt = np.array([0.03, -0.02, 0.04, 0.02, 0.01, -0.02]), 0.05
    iterations, errors = [], []
    for _ in range(6):
        T = T @ se3_exp(twist * dt)
        cur = rd.render(T)
        r = est.track(cur.image, twist=twist, dt=dt)
        assert r.ok
        iterations.append(r.iterations)
        errors.append(Pair(ref, cur, "saddle").error(r))
    print(f"iterations {iterations}, errors {np.round(errors, 4)}")
    assert iterations[0] >= 3 and max(iterations[1:]) <= 2
    assert max(errors) <= 0.02


def _robust_track(rd: object, occluded: bool) -> list[float]:
    """Errors of Tukey-weighted tracking of the plane from the reference over 12 frames; with
    ``occluded`` a constant square over a quarter of the template appears at frame 4 and changes its
    grey at frame 9 (every frame must be ok)."""
    ref = rd.render(reference_pose())  # type: ignore[attr-defined]
    opts = EstimatorOptions(parallax="auto", robust=True, robust_kernel="tukey")
    est = DirectEstimator(ref.image, REGION, K_HAT, options=opts)
    assert est.initialise(ref.image).ok
    twist, dt, T = np.array([0.06, -0.04, 0.05, 0.02, 0.03, -0.02]), 0.1, reference_pose()
    x0, y0, w, h = REGION
    errors = []
    for k in range(12):
        T = T @ se3_exp(twist * dt)
        cur = rd.render(T)  # type: ignore[attr-defined]
        img = cur.image.copy()
        if occluded and k >= 4:
            img[y0 : y0 + h // 2, x0 : x0 + w // 2] = 200.0 if k < 9 else 40.0
        r = est.track(img, twist=twist, dt=dt)
        assert r.ok, (k, r.failure)
        errors.append(Pair(ref, cur, "plane").error(r))
    return errors


def test_robust_tracking_holds_through_an_occluder_that_appears_and_changes():
    """Tukey weights while tracking (a tracked frame keeps its h warm: no trimmed restart): the square
    that appears over a quarter of the template and changes its grey moves no frame's error by more
    than 0.01 px from the same run without it, and every error stays within 0.02 px."""
    rd = renderer("plane")
    clean, occluded = _robust_track(rd, False), _robust_track(rd, True)
    print(f"errors clean {np.round(clean, 3)}, occluded {np.round(occluded, 3)}")
    assert max(occluded) <= 0.02 and np.max(np.abs(np.subtract(occluded, clean))) <= 0.01
