"""``dvs bench association``: matching likelihood vs Mahalanobis distance in 2-D EKF-SLAM.

Reproduces the experiment of Blanco et al. (T-RO 2012; MRPT's bench, DESIGN.md §5): Monte-Carlo runs
of :mod:`dvs_core.association.slam` for {NN, JCBB} × {SMD, ML} on the same worlds (common random
numbers), true/false positives/negatives per step with 95 % confidence intervals over the runs, the
false-positive reduction of ML over SMD, and the time of JCBB for 30 observations against 100
landmarks (median over repeats).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import time
from dataclasses import replace

import numpy as np
from scipy.stats import t as student_t

from dvs_core.association import associate
from dvs_core.association.slam import EKFSlam, SlamConfig, make_world, observe, simulate
from dvs_core.bench import machine_line

COMBOS = (("nn", "smd"), ("nn", "ml"), ("jcbb", "smd"), ("jcbb", "ml"))
FIELDS = ("tp", "fp", "fp_clutter", "fn", "tn")


def one_run(args: tuple[SlamConfig, int]) -> dict[str, dict[str, float]]:
    """All four combinations on one world; per-step means of the counts, nodes and the final error."""
    cfg, seed = args
    world = make_world(cfg, np.random.default_rng(seed))
    out = {}
    for method, metric in COMBOS:
        r = simulate(world, cfg, method=method, metric=metric)
        out[f"{method}-{metric}"] = {
            **{f: float(getattr(r, f).mean()) for f in FIELDS},
            "nodes": float(r.nodes.mean()),
            "final_error": r.final_error,
        }
    return out


def mean_ci(x: np.ndarray) -> tuple[float, float]:
    """Mean and half-width of its 95 % Student-t confidence interval."""
    if x.size < 2:
        return float(x.mean()), float("nan")
    return float(x.mean()), float(student_t.ppf(0.975, x.size - 1) * x.std(ddof=1) / np.sqrt(x.size))


def run_monte_carlo(cfg: SlamConfig, runs: int, seed: int, workers: int) -> list[dict[str, dict[str, float]]]:
    jobs = [(cfg, seed + r) for r in range(runs)]
    if workers <= 1:
        return [one_run(j) for j in jobs]
    os.environ.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    with mp.get_context("spawn").Pool(workers) as pool:
        return pool.map(one_run, jobs)


def table(results: list[dict[str, dict[str, float]]]) -> str:
    lines = [
        "| method | metric | TP/step | FP/step | of which clutter | FN/step | TN/step | JCBB nodes/step "
        "| final error (m) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for method, metric in COMBOS:
        key = f"{method}-{metric}"
        cells = []
        for f in (*FIELDS, "nodes", "final_error"):
            m, h = mean_ci(np.array([r[key][f] for r in results]))
            if f in FIELDS:
                cells.append(f"{m:.3f} ± {h:.3f}")
            else:
                cells.append("–" if f == "nodes" and method == "nn" else f"{m:.3g}")
        lines.append(f"| {method.upper()} | {metric.upper()} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def fp_reduction(results: list[dict[str, dict[str, float]]]) -> str:
    """FP reduction of ML over SMD per method: ratio of the means, and the paired per-run difference."""
    lines = []
    for method in ("nn", "jcbb"):
        smd = np.array([r[f"{method}-smd"]["fp"] for r in results])
        ml = np.array([r[f"{method}-ml"]["fp"] for r in results])
        red = 100.0 * (1.0 - ml.mean() / smd.mean()) if smd.mean() > 0 else float("nan")
        d, h = mean_ci(smd - ml)
        lines.append(
            f"{method.upper()}: FP/step SMD {smd.mean():.4f} -> ML {ml.mean():.4f}: reduction {red:.1f} % "
            f"(paired difference {d:.4f} ± {h:.4f} per step; ML better in {np.sum(ml < smd)}/{smd.size} "
            f"runs, worse in {np.sum(ml > smd)})"
        )
    return "\n".join(lines)


def timing_case(rng: np.random.Generator, n_obs: int = 30, n_landmarks: int = 100):
    """A mapped scene: 100 landmarks initialised by the EKF (correlated through the pose), 30 of them
    in the sensor field and observed again; returns (z, predictions)."""
    cfg = SlamConfig()
    ekf = EKFSlam(np.zeros(3), Q=cfg.Q_true, R=4.0 * cfg.R_true)
    ekf.P[:3, :3] = np.diag([0.05, 0.05, np.deg2rad(1.0)]) ** 2
    half_fov = np.deg2rad(cfg.fov_deg) / 2
    seen = np.column_stack([rng.uniform(0.8, 4.8, n_obs), rng.uniform(-half_fov, half_fov, n_obs) * 0.95])
    n_out = n_landmarks - n_obs
    unseen = np.column_stack(
        [rng.uniform(0.5, 8.0, n_out), rng.uniform(half_fov * 1.1, 2 * np.pi - half_fov * 1.1, n_out)]
    )
    rb = np.vstack([seen, unseen])
    ekf.add_landmarks(rb, np.arange(n_landmarks))
    preds = ekf.predictions(np.arange(n_landmarks))
    truth = ekf.x[3:].reshape(-1, 2)[:n_obs]
    z = observe(np.zeros(3), truth) + rng.normal(size=(n_obs, 2)) * np.sqrt(np.diag(cfg.R_true))
    return z[rng.permutation(n_obs)], preds


def time_jcbb(repeats: int, seed: int) -> str:
    rng = np.random.default_rng(seed)
    z, preds = timing_case(rng)
    lines = []
    for method, metric in COMBOS:
        times, res = [], None
        for _ in range(repeats):
            t0 = time.perf_counter()
            res = associate(z, preds, method=method, metric=metric)
            times.append(time.perf_counter() - t0)
        assert res is not None
        lines.append(
            f"{method.upper()}-{metric.upper()}: 30 observations x 100 landmarks: median "
            f"{1e3 * np.median(times):.2f} ms over {repeats} (paired {res.n_paired}/30, nodes {res.nodes})"
        )
    return "\n".join(lines)


def plot(results: list[dict[str, dict[str, float]]], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    labels = [f"{m.upper()}-{x.upper()}" for m, x in COMBOS]
    for ax, field, title in zip(axes, ("fp", "fn"), ("false positives", "false negatives"), strict=True):
        stats = [mean_ci(np.array([r[f"{m}-{x}"][field] for r in results])) for m, x in COMBOS]
        ax.bar(labels, [s[0] for s in stats], yerr=[s[1] for s in stats], capsize=4,
               color=["#999", "#37c", "#777", "#15a"])
        ax.set_title(f"{title} per step (95 % CI, {len(results)} runs)")
        ax.set_ylabel("per step")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="dvs bench association",
        description=__doc__.split("\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--runs", type=int, default=20, help="Monte-Carlo runs")
    parser.add_argument("--steps", type=int, default=SlamConfig.steps, help="steps per loop")
    parser.add_argument("--seed", type=int, default=0, help="first seed")
    parser.add_argument("--spurious", type=float, default=2.0, help="mean spurious readings per step")
    parser.add_argument("--workers", type=int, default=2, help="processes")
    parser.add_argument("--repeats", type=int, default=50, help="repeats of the JCBB timing")
    parser.add_argument("--plot", metavar="PATH", help="save a bar chart of FP/FN per step (PNG)")
    args = parser.parse_args(argv)
    if args.runs < 1 or args.steps < 1 or args.spurious < 0:
        parser.error("--runs and --steps must be positive, --spurious >= 0")
    print(machine_line())
    cfg = replace(SlamConfig(), steps=args.steps, spurious=args.spurious)
    print(
        f"2-D range-bearing EKF-SLAM: {cfg.n_landmarks} landmarks in [-{cfg.map_half_size:g}, "
        f"{cfg.map_half_size:g}] m^2, loop radius {cfg.loop_radius:g} m, {cfg.steps} steps, range "
        f"{cfg.range_min:g}-{cfg.range_max:g} m, FOV {cfg.fov_deg:g} deg, sigma {cfg.sigma_range:g} m / "
        f"{cfg.sigma_bearing_deg:g} deg, odometry {cfg.sigma_odo_d:g} m / {cfg.sigma_odo_theta_deg:g} deg, "
        f"filter noise x{cfg.overestimate:g}, spurious {cfg.spurious:g}/step, {args.runs} runs, gate 0.99"
    )
    t0 = time.perf_counter()
    results = run_monte_carlo(cfg, args.runs, args.seed, args.workers)
    print(f"Monte-Carlo: {time.perf_counter() - t0:.1f} s wall on {args.workers} worker(s)\n")
    print(table(results))
    print()
    print(fp_reduction(results))
    print()
    print(time_jcbb(args.repeats, args.seed))
    if args.plot:
        plot(results, args.plot)
        print(f"plot: {args.plot}")
    return 0
