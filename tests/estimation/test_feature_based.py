"""The feature-based baseline (dvs_core.estimation.feature_based) on rendered saddle / plane images.

Real renderer (dvs_core.world), 320×240, α = 250 px; the estimators get K̂ = (275, 260).  Ground truth
(true correspondences) is used only to score: RMS over the template of |w(p*) − true p|.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from dvs_core.camera import Camera
from dvs_core.estimation import DirectEstimator, FeatureEstimator, FeatureEstimatorOptions
from dvs_core.geometry import make_pose, so3_exp
from dvs_core.scenarios import load_scenario, small_images
from dvs_core.sim.loop import Simulation
from dvs_core.world import Renderer, make_scene, reference_pose
from dvs_core.world.groundtruth import true_correspondences

CAMERA = Camera.centred(320, 240, 250.0)
K_HAT = CAMERA.with_intrinsics(au=275.0, av=260.0)
BOX = (110, 70, 100, 100)  # x0, y0, w, h: inside the 0.5 m saddle seen from 1 m


def _pose(t_m: list[float], theta_u_deg: list[float]) -> np.ndarray:
    """T_wc of a camera displaced by T_c*c from the reference pose (docs/design.md §2)."""
    return reference_pose(1.0) @ make_pose(so3_exp(np.radians(theta_u_deg)), t_m)


@pytest.fixture(scope="module")
def world():
    rd = Renderer(make_scene("saddle"), CAMERA)
    return rd, rd.render(reference_pose(1.0))


def _truth(ref, T_wc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reference template pixels and their true current positions."""
    pix, ok = true_correspondences(ref, T_wc)
    x0, y0, w, h = BOX
    grid = np.zeros(ref.image.shape[:2], dtype=bool)
    grid[y0 : y0 + h, x0 : x0 + w] = True
    sel = grid.ravel() & ok
    return CAMERA.pixel_grid()[sel], pix[sel]


def _error(reg, ref, T_wc: np.ndarray) -> float:
    p_star, p_true = _truth(ref, T_wc)
    return float(np.sqrt(np.mean(np.sum((reg.warp(p_star) - p_true) ** 2, axis=1))))


def _true_positions(ref, T_wc: np.ndarray, points: np.ndarray) -> np.ndarray:
    """True current positions of sub-pixel reference points (bilinear in the correspondence map)."""
    pix, _ = true_correspondences(ref, T_wc)
    H, W = ref.image.shape[:2]
    maps = pix.reshape(H, W, 2).astype(np.float32)
    mx, my = (points[:, k].astype(np.float32).reshape(1, -1) for k in (0, 1))
    return np.stack([cv2.remap(maps[..., k], mx, my, cv2.INTER_LINEAR)[0] for k in (0, 1)], axis=1)


def test_saddle_pair_sub_pixel_and_compared_with_the_direct_estimator(world):
    rd, ref = world
    T1 = _pose([0.05, -0.04, -0.08], [3.0, -2.0, 5.0])
    cur = rd.render(T1)
    fe = FeatureEstimator(ref.image, BOX, K_HAT)
    r = fe.initialise(cur.image)
    de = DirectEstimator(ref.image, BOX, K_HAT)
    rd_ = de.initialise(cur.image)
    err_f, err_d = _error(r, ref, T1), _error(rd_, ref, T1)
    n = len(fe.last_pairs[0])
    print(f"\ncorrespondence RMS over the template: features {err_f:.3f} px ({n} matches, "
          f"planar={r.planar}), direct {err_d:.3f} px (planar={rd_.planar}); photometric RMS "
          f"{r.rms:.2f} vs {rd_.rms:.2f}")  # fmt: skip
    assert r.ok and rd_.ok
    assert err_f < 1.0
    assert err_d < 1.0
    assert r.visible_fraction == pytest.approx(1.0)
    # The Registration interface: det G = 1, rho_at, warp, error image over the template.
    assert np.linalg.det(r.G) == pytest.approx(1.0)
    assert r.rho_at(np.array([[160.0, 120.0]])).shape == (1,)
    err_img = fe.error_image(cur.image, r)
    inside = err_img[fe.template.mask[70:170, 110:210]]
    assert np.isfinite(inside).all()
    assert float(np.sqrt(np.mean(inside**2))) == pytest.approx(r.rms, rel=1e-3)


def test_parallax_gauge_and_planar_detection(world):
    rd, ref = world
    fe = FeatureEstimator(ref.image, BOX, K_HAT, options=FeatureEstimatorOptions(refine_parallax=True))
    r = fe.initialise(rd.render(_pose([0.05, -0.04, -0.08], [3.0, -2.0, 5.0])).image)
    assert not r.planar  # the saddle's parallax is detected: the smooth field beats the homography
    t = fe.template
    ys, xs = np.nonzero(t.mask)
    rho = r.rho_at(np.stack([xs, ys], axis=1).astype(float))
    basis = np.stack([np.ones_like(rho), xs, ys], axis=1)
    # plane gauge: ρ* ⟂ {1, u, v} over the template; scale gauge: unit RMS
    assert np.abs(basis.T @ rho / len(rho)).max() < 1e-6 * max(xs.max(), ys.max())
    assert np.sqrt(np.mean(rho**2)) == pytest.approx(1.0, rel=1e-6)
    # recursive refinement of ρ*_i while tracking (refine_parallax): more information, the same gauge
    info0 = fe.rho_info.copy()
    T2 = _pose([0.055, -0.04, -0.08], [3.0, -2.0, 5.2])
    r2 = fe.track(rd.render(T2).image)
    assert r2.ok and not r2.planar and np.all(fe.rho_info >= info0) and np.any(fe.rho_info > info0)
    rho2 = r2.rho_at(np.stack([xs, ys], axis=1).astype(float))
    assert np.abs(basis.T @ rho2 / len(rho2)).max() < 1e-6 * max(xs.max(), ys.max())
    assert np.sqrt(np.mean(rho2**2)) == pytest.approx(1.0, rel=1e-6)
    assert _error(r2, ref, T2) < 1.0
    plane = Renderer(make_scene("plane"), CAMERA)
    fp = FeatureEstimator(plane.render(reference_pose(1.0)).image, BOX, K_HAT)
    rp = fp.initialise(plane.render(_pose([0.05, -0.04, -0.08], [3.0, -2.0, 5.0])).image)
    assert rp.ok and rp.planar and np.all(rp.e == 0)


@pytest.mark.parametrize(("metric", "budget"), [("ml", 5000), ("smd", 5000), ("ml", 60)])
def test_tracking_pairs_detections_with_the_right_features(world, metric, budget):
    rd, ref = world
    T1 = _pose([0.05, -0.04, -0.08], [3.0, -2.0, 5.0])
    twist = np.array([0.2, 0.1, 0.3, 0.02, -0.03, 0.05])  # (v, ω) in the current frame, dt = 0.02 s
    T2 = T1 @ make_pose(so3_exp(twist[3:] * 0.02), twist[:3] * 0.02)
    opts = FeatureEstimatorOptions(method="jcbb", metric=metric, jcbb_nodes=budget)
    fe = FeatureEstimator(ref.image, BOX, K_HAT, options=opts)
    assert fe.initialise(rd.render(T1).image).ok
    r = fe.track(rd.render(T2).image, twist=twist, dt=0.02)
    assert r.ok, r.failure
    a = fe.last_association
    feat, z = fe.last_pairs
    assert a is not None and a.n_paired == len(feat)
    truth = _true_positions(ref, T2, fe.points[feat])
    wrong = np.linalg.norm(z - truth, axis=1) > 1.5
    core = fe.core_association
    assert core is not None and core.method == "jcbb" and core.nodes <= budget
    print(f"\n{metric}, budget {budget}: {len(feat)} pairings of {len(a.pairing)} detections, {wrong.sum()} "
          f"wrong, JCBB nodes {core.nodes} (hit: {core.budget_hit}), error {_error(r, ref, T2):.3f} px")
    if budget > len(core.pairing):  # all the detections in one search, complete within the budget
        assert not core.budget_hit and a is core and len(feat) >= 100
    else:  # stopped on the first descent: fitted to the best so far, associated again with refined gates
        assert core.budget_hit and a is not core and a.budget_hit and len(feat) >= 40
    assert wrong.mean() < 0.03
    assert _error(r, ref, T2) < 1.0


def test_ml_and_smd_disagree_on_a_constructed_ambiguous_detection(world):
    """One detection between two predictions of different covariance (Blanco et al. 2012).

    SMD favours the prediction with the larger covariance; the matching likelihood, with its
    1/sqrt(det 2πS) factor, picks the other one when the SMDs are close.
    """
    rd, ref = world
    opts = {m: FeatureEstimatorOptions(method="nn", metric=m) for m in ("ml", "smd")}
    fe = {m: FeatureEstimator(ref.image, BOX, K_HAT, options=o) for m, o in opts.items()}
    img = rd.render(_pose([0.05, -0.04, -0.08], [3.0, -2.0, 5.0])).image
    for est in fe.values():
        assert est.initialise(img).ok
    vis, h, cov = fe["ml"].predictions()
    n = len(vis)
    S = cov.reshape(n, 2, n, 2)[np.arange(n), :, np.arange(n)] + fe["ml"].options.sigma_px**2 * np.eye(2)
    Si, logdet = np.linalg.inv(S), np.log(np.linalg.det(S))
    found = None
    for a in range(n):  # the closest pairs of predictions whose covariances differ
        for b in np.argsort(np.linalg.norm(h - h[a], axis=1))[1:4]:
            if logdet[b] - logdet[a] < 0.05:
                continue
            for alpha in np.linspace(0.0, 1.0, 2001):
                z = h[a] + alpha * (h[b] - h[a])
                da, db = ((z - h[k]) @ Si[k] @ (z - h[k]) for k in (a, b))
                if max(da, db) < 9.0 and 0 < da - db < logdet[b] - logdet[a]:
                    found = (a, b, z)
                    break
            if found:
                break
        if found:
            break
    assert found is not None, "no pair of overlapping gates with different covariances"
    a, b, z = found
    picks = {m: est.associate(z[None])[0] for m, est in fe.items()}
    assert picks["smd"].tolist() == [vis[b]]  # the larger covariance
    assert picks["ml"].tolist() == [vis[a]]


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"method": "greedy"}, "method"),
        ({"metric": "euclid"}, "metric"),
        ({"detector": "surf"}, "detector"),
        ({"n_features": 11}, "n_features"),
        ({"n_features": True}, "n_features"),
        ({"ratio": 0.0}, "ratio"),
        ({"sigma_px": float("nan")}, "sigma_px"),
        ({"huber_px": -1.0}, "huber_px"),
        ({"motion_gain": -0.1}, "motion_gain"),
        ({"min_separation_px": float("inf")}, "min_separation_px"),
        ({"gate": 1.0}, "gate"),
        ({"min_pairings": 5}, "min_pairings"),
        ({"max_ambiguous": -1}, "max_ambiguous"),
        ({"jcbb_nodes": 0}, "jcbb_nodes"),
        ({"parallax_gain": 1.0}, "parallax_gain"),
        ({"reinitialise": "yes"}, "reinitialise"),
    ],
)
def test_options_are_validated_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        FeatureEstimatorOptions(**kwargs)


def test_clear_failures_and_bad_input(world):
    rd, ref = world
    fe = FeatureEstimator(ref.image, BOX, K_HAT, options=FeatureEstimatorOptions(reinitialise=False))
    assert fe.initialise(rd.render(_pose([0.05, -0.04, -0.08], [3.0, -2.0, 5.0])).image).ok
    blank = np.full(ref.image.shape, 128.0, dtype=np.float32)
    r = fe.track(blank, twist=np.zeros(6), dt=0.01)
    assert not r.ok and "too few pairings" in r.failure
    assert not fe.initialise(blank).ok and "too few descriptor matches" in fe.initialise(blank).failure
    fe.intrinsics.camera = K_HAT.with_intrinsics(au=300.0)  # live change of K̂ reaches the twist predictor
    assert fe.predictor.K[0, 0] == 300.0
    with pytest.raises(ValueError, match="K_hat"):
        fe.intrinsics.camera = "K"
    with pytest.raises(ValueError, match="FeatureEstimatorOptions"):
        FeatureEstimator(ref.image, BOX, K_HAT, options={"method": "nn"})
    with pytest.raises(ValueError, match="K_hat"):
        FeatureEstimator(ref.image, BOX, K_HAT.K)
    with pytest.raises(ValueError, match="keypoints"):
        FeatureEstimator(blank, BOX, K_HAT)
    bad = ref.image.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        fe.track(bad)
    with pytest.raises(ValueError, match="dt"):
        fe.initialise(ref.image)
        fe.track(ref.image, twist=np.zeros(6))


def test_short_closed_loop_on_the_plane_converges_with_the_feature_estimator():
    overrides = {**small_images(275.0, 260.0), "estimator.kind": "features", "stop.max_steps": 150}
    sim = Simulation(load_scenario("plane").with_overrides(overrides))
    assert isinstance(sim.estimator, FeatureEstimator)
    res = sim.run()
    t_err, r_err = res.arrays["t_err_norm"], res.arrays["r_err_deg"]
    print(f"\nplane, features: {res.status} after {res.steps} steps; ‖t‖ {100 * t_err[0]:.1f} → "
          f"{100 * t_err[-1]:.2f} cm, θ {r_err[0]:.1f} → {r_err[-1]:.3f}°")  # fmt: skip
    assert res.status in ("budget", "converged")
    assert t_err[-1] < 0.05 * t_err[0]
    assert r_err[-1] < 0.05 * r_err[0]
