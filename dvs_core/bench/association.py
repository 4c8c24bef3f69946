"""``dvs bench association``: matching likelihood vs Mahalanobis distance in 2-D EKF-SLAM.

Reproduces the experiment of Blanco et al. (T-RO 2012; MRPT's bench): Monte-Carlo runs of
:mod:`dvs_core.association.slam` for {NN, JCBB} × {SMD, ML} on the same worlds (common random
numbers), in batches of ``--runs`` runs from each of the ``--seeds``: true/false positives/negatives per
step with 95 % confidence intervals over all the runs, the false-positive reduction of ML over SMD per
batch with its mean ± standard deviation over the batches and pooled over all runs.  Then the time of
JCBB (median over repeats) on two scenes — tracking (30 observations of 100 landmarks, pose and map
consistent) and a loop closure (the true pose drawn from a drifted prior: large, overlapping,
correlated gates) — and its scaling curve with the problem size, under the node budget.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np
from scipy.stats import t as student_t

from dvs_core.association import Metric, Predictions, associate
from dvs_core.association.api import DEFAULT_MAX_NODES, Method
from dvs_core.association.slam import EKFSlam, SlamConfig, make_world, observe, simulate
from dvs_core.bench import machine_line
from dvs_core.cli import Parser

COMBOS: tuple[tuple[Method, Metric], ...] = (("nn", "smd"), ("nn", "ml"), ("jcbb", "smd"), ("jcbb", "ml"))
METRICS: tuple[Metric, ...] = ("smd", "ml")
FIELDS = ("tp", "fp", "fp_clutter", "fn", "tn")
LOOP_SIGMA_XY, LOOP_SIGMA_THETA_DEG = 0.2, 3.0  # robot drift at the loop closure (m, deg)
Scene = tuple[np.ndarray, Predictions, np.ndarray]  # (z, predictions, true prediction per observation)


def one_run(args: tuple[SlamConfig, int]) -> dict[str, dict[str, float]]:
    """All four combinations on one world; per-step means of the counts and nodes, the number of steps
    whose JCBB search hit its node budget, and the final error."""
    cfg, seed = args
    world = make_world(cfg, np.random.default_rng(seed))
    out = {}
    for method, metric in COMBOS:
        r = simulate(world, cfg, method=method, metric=metric)
        out[f"{method}-{metric}"] = {
            **{f: float(getattr(r, f).mean()) for f in FIELDS},
            "nodes": float(r.nodes.mean()),
            "budget_hits": float(r.budget_hit.sum()),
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
        "| budget hits | final error (m) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for method, metric in COMBOS:
        key = f"{method}-{metric}"
        cells = []
        for f in (*FIELDS, "nodes", "budget_hits", "final_error"):
            values = np.array([r[key][f] for r in results])
            m, h = mean_ci(values)
            if f in FIELDS:
                cells.append(f"{m:.3f} ± {h:.3f}")
            elif method == "nn" and f in ("nodes", "budget_hits"):
                cells.append("–")
            else:
                cells.append(f"{int(values.sum())}" if f == "budget_hits" else f"{m:.3g}")
        lines.append(f"| {method.upper()} | {metric.upper()} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def reduction(results: list[dict[str, dict[str, float]]], method: str) -> float:
    """FP reduction (%) of ML over SMD: 1 − mean FP(ML) / mean FP(SMD) over the runs."""
    smd = np.mean([r[f"{method}-smd"]["fp"] for r in results])
    ml = np.mean([r[f"{method}-ml"]["fp"] for r in results])
    return float(100.0 * (1.0 - ml / smd)) if smd > 0 else float("nan")


def fp_reduction(batches: dict[int, list[dict[str, dict[str, float]]]]) -> str:
    """FP reduction of ML over SMD per method: per seed batch, mean ± sd over the batches, pooled (ratio of
    the means over all runs), and the paired per-run difference over all runs."""
    pooled = [r for b in batches.values() for r in b]
    seeds = list(batches)
    head = " | ".join(f"seed {s}" for s in seeds)
    lines = [
        f"| method | {head} | mean ± sd over {len(seeds)} seeds | pooled ({len(pooled)} runs) |",
        "|---|" + "---|" * (len(seeds) + 2),
    ]
    notes = []
    for method in ("nn", "jcbb"):
        per = np.array([reduction(batches[s], method) for s in seeds])
        sd = f"{per.std(ddof=1):.1f}" if per.size > 1 else "–"
        cells = " | ".join(f"{x:.1f} %" for x in per)
        pool = reduction(pooled, method)
        lines.append(f"| {method.upper()} | {cells} | {per.mean():.1f} ± {sd} % | {pool:.1f} % |")
        smd = np.array([r[f"{method}-smd"]["fp"] for r in pooled])
        ml = np.array([r[f"{method}-ml"]["fp"] for r in pooled])
        d, h = mean_ci(smd - ml)
        notes.append(
            f"{method.upper()}: FP/step SMD {smd.mean():.4f} -> ML {ml.mean():.4f}; reduction per seed "
            f"{per.min():.1f}-{per.max():.1f} %, mean {per.mean():.1f} ± {sd} % (sd over seeds), pooled "
            f"{pool:.1f} %; paired difference {d:.4f} ± {h:.4f} per step; ML better in "
            f"{np.sum(ml < smd)}/{smd.size} runs, worse in {np.sum(ml > smd)}"
        )
    return "\n".join([*lines, "", *notes])


def _layout(rng: np.random.Generator, n_obs: int, n_landmarks: int, half_fov: float) -> np.ndarray:
    """(range, bearing) from the origin of ``n_landmarks`` landmarks: the first ``n_obs`` in the sensor
    field (0.8-4.8 m, 95 % of the FOV), the others behind it."""
    seen = np.column_stack([rng.uniform(0.8, 4.8, n_obs), rng.uniform(-half_fov, half_fov, n_obs) * 0.95])
    n_out = n_landmarks - n_obs
    unseen = np.column_stack(
        [rng.uniform(0.5, 8.0, n_out), rng.uniform(half_fov * 1.1, 2 * np.pi - half_fov * 1.1, n_out)]
    )
    return np.vstack([seen, unseen])


def timing_case(rng: np.random.Generator, n_obs: int = 30, n_landmarks: int = 100) -> Scene:
    """A mapped scene while tracking: ``n_landmarks`` landmarks initialised by the EKF (correlated through
    the pose), ``n_obs`` of them in the sensor field and observed again from the estimated pose; returns
    (z, predictions, true prediction index per observation)."""
    cfg = SlamConfig()
    ekf = EKFSlam(np.zeros(3), Q=cfg.Q_true, R=4.0 * cfg.R_true)
    ekf.P[:3, :3] = np.diag([0.05, 0.05, np.deg2rad(1.0)]) ** 2
    ekf.add_landmarks(_layout(rng, n_obs, n_landmarks, np.deg2rad(cfg.fov_deg) / 2), np.arange(n_landmarks))
    preds = ekf.predictions(np.arange(n_landmarks))
    truth = ekf.x[3:].reshape(-1, 2)[:n_obs]
    z = observe(np.zeros(3), truth) + rng.normal(size=(n_obs, 2)) * np.sqrt(np.diag(cfg.R_true))
    order = rng.permutation(n_obs)
    return z[order], preds, order


def loop_closure_case(
    rng: np.random.Generator, n_obs: int, n_landmarks: int, *, sigma_xy: float = LOOP_SIGMA_XY,
    sigma_theta_deg: float = LOOP_SIGMA_THETA_DEG, sigma_map: float = 0.05,
) -> Scene:  # fmt: skip
    """An ambiguous scene, as at a loop closure: a map built long ago (independent landmark errors
    ``sigma_map``, uncorrelated with the robot) and a robot that has drifted: pose prior
    N(0, diag(σ_xy², σ_xy², σ_θ²)), the TRUE pose and the true landmarks drawn from the filter's own
    prior.  The common pose error makes the gates large, overlapping and strongly correlated.
    Returns (z, predictions, true prediction index per observation)."""
    cfg = SlamConfig()
    ekf = EKFSlam(np.zeros(3), Q=cfg.Q_true, R=cfg.R_true)
    ekf.add_landmarks(_layout(rng, n_obs, n_landmarks, np.deg2rad(cfg.fov_deg) / 2), np.arange(n_landmarks))
    pose_sd = np.array([sigma_xy, sigma_xy, np.deg2rad(sigma_theta_deg)])
    ekf.P[:] = np.diag(np.r_[pose_sd, np.full(2 * n_landmarks, sigma_map)] ** 2)
    preds = ekf.predictions(np.arange(n_landmarks))
    pose = pose_sd * rng.normal(size=3)
    truth = ekf.x[3:].reshape(-1, 2)[:n_obs] + sigma_map * rng.normal(size=(n_obs, 2))
    z = observe(pose, truth) + rng.normal(size=(n_obs, 2)) * np.sqrt(np.diag(cfg.R_true))
    order = rng.permutation(n_obs)
    return z[order], preds, order


SCENES: dict[str, Callable[[np.random.Generator, int, int], Scene]] = {
    "tracking": timing_case, "loop closure": loop_closure_case,
}  # fmt: skip
SCALING_SIZES = ((10, 20), (20, 40), (40, 70), (60, 100), (80, 120), (100, 150), (120, 170))


def time_jcbb(repeats: int, seed: int, max_nodes: int) -> str:
    """Median time of the four combinations on the 30 × 100 tracking scene and a 30 × 60 loop closure."""
    lines = []
    for name, n_obs, n_landmarks in (("tracking", 30, 100), ("loop closure", 30, 60)):
        z, preds, truth = SCENES[name](np.random.default_rng(seed), n_obs, n_landmarks)
        for method, metric in COMBOS:
            times, res = [], None
            for _ in range(repeats):
                t0 = time.perf_counter()
                res = associate(z, preds, method=method, metric=metric, max_nodes=max_nodes)
                times.append(time.perf_counter() - t0)
            assert res is not None
            lines.append(
                f"{name}, {method.upper()}-{metric.upper()}: {n_obs} observations x {n_landmarks} landmarks: "
                f"median {1e3 * np.median(times):.2f} ms over {repeats} (paired {res.n_paired}/{n_obs}, "
                f"correct {np.count_nonzero(res.pairing == truth)}, nodes {res.nodes}"
                f"{', budget hit' if res.budget_hit else ''})"
            )
    return "\n".join(lines)


def scaling(
    scenes: int, seed: int, max_nodes: int, sizes: tuple[tuple[int, int], ...] = SCALING_SIZES
) -> str:
    """JCBB's time and nodes against the problem size on both scenes, ``scenes`` random scenes per size:
    medians of ms and nodes, budget hits, and the mean fractions of observations paired and paired right."""
    lines = [
        "| scene | observations x landmarks | metric | ms | nodes | budget hits | paired | correct |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, make in SCENES.items():
        for n_obs, n_landmarks in sizes:
            cases = [make(np.random.default_rng(seed + i), n_obs, n_landmarks) for i in range(scenes)]
            for metric in METRICS:
                ms, nodes, hits, paired, correct = [], [], 0, [], []
                for z, preds, truth in cases:
                    t0 = time.perf_counter()
                    res = associate(z, preds, method="jcbb", metric=metric, max_nodes=max_nodes)
                    ms.append(1e3 * (time.perf_counter() - t0))
                    nodes.append(res.nodes)
                    hits += res.budget_hit
                    paired.append(res.n_paired / n_obs)
                    correct.append(np.count_nonzero(res.pairing == truth) / n_obs)
                lines.append(
                    f"| {name} | {n_obs} x {n_landmarks} | {metric.upper()} | {np.median(ms):.1f} | "
                    f"{int(np.median(nodes))} | {hits}/{scenes} | {100 * np.mean(paired):.0f} % | "
                    f"{100 * np.mean(correct):.0f} % |"
                )
    return "\n".join(lines)


def plot(results: list[dict[str, dict[str, float]]], path: str) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4))
    axes = fig.subplots(1, 2)
    labels = [f"{m.upper()}-{x.upper()}" for m, x in COMBOS]
    for ax, field, title in zip(axes, ("fp", "fn"), ("false positives", "false negatives"), strict=True):
        stats = [mean_ci(np.array([r[f"{m}-{x}"][field] for r in results])) for m, x in COMBOS]
        ax.bar(labels, [s[0] for s in stats], yerr=[s[1] for s in stats], capsize=4,
               color=["#999", "#37c", "#777", "#15a"])
        ax.set_title(f"{title} per step (95 % CI, {len(results)} runs)")
        ax.set_ylabel("per step")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv: list[str]) -> int:
    parser = Parser(
        prog="dvs bench association",
        description=__doc__.split("\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--runs", type=int, default=20, help="Monte-Carlo runs per seed")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 100, 200],
                        help="first seed of each batch of runs (seeds s .. s + runs - 1)")  # fmt: skip
    parser.add_argument("--steps", type=int, default=SlamConfig.steps, help="steps per loop")
    parser.add_argument("--spurious", type=float, default=2.0, help="mean spurious readings per step")
    parser.add_argument("--workers", type=int, default=2, help="processes")
    parser.add_argument("--repeats", type=int, default=50, help="repeats of the JCBB timing")
    parser.add_argument("--max-nodes", type=int, default=DEFAULT_MAX_NODES, help="JCBB node budget (timing)")
    parser.add_argument("--scenes", type=int, default=3, help="random scenes per size of the scaling curve")
    parser.add_argument("--plot", metavar="PATH", help="save a bar chart of FP/FN per step (PNG)")
    args = parser.parse_args(argv)
    if args.runs < 1 or args.steps < 1 or args.spurious < 0 or args.repeats < 1 or args.scenes < 1:
        parser.error("--runs, --steps, --repeats and --scenes must be positive, --spurious >= 0")
    if args.max_nodes < 1 or len(set(args.seeds)) < len(args.seeds):
        parser.error("--max-nodes must be positive and --seeds distinct")
    print(machine_line())
    cfg = replace(SlamConfig(), steps=args.steps, spurious=args.spurious)
    print(
        f"2-D range-bearing EKF-SLAM: {cfg.n_landmarks} landmarks in [-{cfg.map_half_size:g}, "
        f"{cfg.map_half_size:g}] m^2, loop radius {cfg.loop_radius:g} m, {cfg.steps} steps, range "
        f"{cfg.range_min:g}-{cfg.range_max:g} m, FOV {cfg.fov_deg:g} deg, sigma {cfg.sigma_range:g} m / "
        f"{cfg.sigma_bearing_deg:g} deg, odometry {cfg.sigma_odo_d:g} m / {cfg.sigma_odo_theta_deg:g} deg, "
        f"filter noise x{cfg.overestimate:g}, spurious {cfg.spurious:g}/step, {args.runs} runs from each of "
        f"the seeds {', '.join(map(str, args.seeds))}, gate 0.99, JCBB budget {DEFAULT_MAX_NODES} nodes"
    )
    t0 = time.perf_counter()
    batches = {s: run_monte_carlo(cfg, args.runs, s, args.workers) for s in args.seeds}
    pooled = [r for b in batches.values() for r in b]
    print(f"Monte-Carlo: {time.perf_counter() - t0:.1f} s wall on {args.workers} worker(s)\n")
    print(f"All {len(pooled)} runs (mean ± 95 % CI over the runs; budget hits: steps in all runs):")
    print(table(pooled))
    print("\nFP reduction of ML over SMD:")
    print(fp_reduction(batches))
    budget = f"budget {args.max_nodes} nodes"
    drift = f"pose drift sigma {LOOP_SIGMA_XY:g} m, {LOOP_SIGMA_THETA_DEG:g} deg"
    print(f"\nJCBB timing ({budget}; loop closure: {drift}):")
    print(time_jcbb(args.repeats, args.seeds[0], args.max_nodes))
    print(f"\nJCBB scaling ({args.scenes} scenes per size, {budget}; median ms and nodes):")
    print(scaling(args.scenes, args.seeds[0], args.max_nodes))
    if args.plot:
        plot(pooled, args.plot)
        print(f"plot: {args.plot}")
    return 0
