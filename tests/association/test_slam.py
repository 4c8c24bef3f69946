import numpy as np
import pytest

from dvs_core.association.slam import EKFSlam, SlamConfig, make_world, move, observe, simulate
from dvs_core.bench import association as bench


def test_world_is_one_closed_loop_with_observations_in_the_field():
    cfg = SlamConfig(steps=60, spurious=1.0)
    world = make_world(cfg, np.random.default_rng(0))
    np.testing.assert_allclose(world.poses[-1, :2], world.poses[0, :2], atol=1e-9)  # loop closes
    np.testing.assert_allclose(np.hypot(*world.poses[:, :2].T), cfg.loop_radius)
    for t in (0, 30, 59):
        real = world.ids[t] >= 0
        rb = observe(world.poses[t + 1], world.landmarks[world.ids[t][real]])
        assert np.all(np.abs(world.z[t][real] - rb) < 5 * np.array([0.03, np.deg2rad(0.5)]))
        assert np.all((rb[:, 0] >= 0.5) & (rb[:, 0] <= 5.0) & (np.abs(rb[:, 1]) <= np.deg2rad(70)))


def test_ekf_jacobian_matches_finite_differences():
    ekf = EKFSlam(np.array([0.3, -0.2, 0.4]), Q=np.eye(2), R=np.eye(2))
    ekf.add_landmarks(np.array([[2.0, 0.3], [3.5, -0.6]]), np.array([0, 1]))
    ms = np.array([1, 0])
    h, H = ekf.jacobian(ms)
    cols = ekf.columns(ms)
    num = np.zeros_like(H)
    for c_i, c in enumerate(cols):
        dx = np.zeros(ekf.dim)
        dx[c] = 1e-6
        ekf.x[:] += dx
        hp, _ = ekf.jacobian(ms)
        ekf.x[:] -= 2 * dx
        hm, _ = ekf.jacobian(ms)
        ekf.x[:] += dx
        num[:, c_i] = (hp - hm).ravel() / 2e-6
    np.testing.assert_allclose(H, num, atol=1e-6)
    np.testing.assert_allclose(h[1], [2.0, 0.3])  # the inverse model round-trips
    np.testing.assert_allclose(move(np.zeros(3), np.array([1.0, 0.5])), [1.0, 0.0, 0.5])


@pytest.mark.parametrize("method", ["nn", "jcbb"])
def test_short_slam_runs_associate_correctly(method):
    cfg = SlamConfig(steps=40, spurious=1.0)
    for seed in (1, 2):
        world = make_world(cfg, np.random.default_rng(seed))
        r = simulate(world, cfg, method=method, metric="ml")
        n_obs = np.array([len(z) for z in world.z])
        assert np.array_equal(r.tp + r.fp + r.fn + r.tn, n_obs)  # every observation is scored once
        assert r.tp.sum() / (r.tp.sum() + r.fn.sum()) > 0.9  # re-observed landmarks are recognised
        assert r.fp.sum() / (r.tp.sum() + r.fp.sum()) < 0.1
        assert r.tn.sum() >= np.count_nonzero(np.concatenate(world.ids) < 0) - r.fp.sum()
        assert r.final_error < 0.3
        if method == "jcbb":
            assert np.all(r.nodes >= 1)


def test_bench_tables_and_plot_render(tmp_path):
    cfg = SlamConfig(steps=15, spurious=1.0)
    batches = {s: [bench.one_run((cfg, s))] for s in (0, 1, 2)}
    results = [r for b in batches.values() for r in b]
    text = bench.table(results)
    assert text.count("\n") == 5 and "| JCBB | ML |" in text
    text = bench.fp_reduction(batches)
    per_seed = [bench.reduction(b, "jcbb") for b in batches.values()]
    mean, sd = np.mean(per_seed), np.std(per_seed, ddof=1)
    assert "| seed 0 | seed 1 | seed 2 | mean ± sd over 3 seeds | pooled (3 runs) |" in text
    assert f"| {mean:.1f} ± {sd:.1f} % | {bench.reduction(results, 'jcbb'):.1f} % |" in text
    path = tmp_path / "fp.png"
    bench.plot(results, str(path))
    assert path.stat().st_size > 10_000
    z, preds, truth = bench.timing_case(np.random.default_rng(0))
    assert z.shape == (30, 2) and preds.M == 100 and sorted(truth) == list(range(30))
    curve = bench.scaling(1, 0, 200, sizes=((10, 20), (60, 100))).splitlines()
    assert len(curve) == 2 + 2 * 2 * 2  # header + {tracking, loop closure} x sizes x {SMD, ML}
    assert "| loop closure | 60 x 100 | ML |" in curve[-1] and "| 200 | 1/1 |" in curve[-1]
