"""``dvs sweep SCENARIO --n N``: Monte-Carlo initial poses and calibration errors.

Each sample draws an initial displacement of the scenario's magnitude (same translation norm and
rotation angle, random directions) and random focal / principal-point errors of K̂, then runs every
variant — control error (12) vs (9), path planning on/off — on it.  Runs go to a process pool, or to a
Dask cluster with ``--dask ADDRESS``.  Reported: success rate and final-error percentiles per variant.

``--random-starts``: Fig. 2-sized random starts instead — translation 0.3–0.7 m and rotation 15–40°
in random directions (object in view), focal errors ×0.5–×1.8 on each axis, principal point ±40 px (of
a 640-px-wide image, scaled to the run's width), texture and noise seed ``world.seed`` among
``--seeds`` values; by default the scenario's own law only.  Also reported: the failure reasons and
the worst cases with their starts.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..scenarios import Scenario, add_overrides_argument, list_scenarios, load_scenario

# Without planning the proportional law (20) runs with its default λ_v = λ_ω = 10, the λ of (28).
_PROPORTIONAL = {"control.law": "proportional"}
VARIANTS: dict[str, dict[str, Any]] = {
    "nonmetric+planning": {"control.error": "nonmetric", "control.law": "planned"},
    "nonmetric": {"control.error": "nonmetric", **_PROPORTIONAL},
    "plane+planning": {"control.error": "plane", "control.law": "planned"},
    "plane": {"control.error": "plane", **_PROPORTIONAL},
}
SUCCESS_MM, SUCCESS_DEG = 1.0, 0.1  # the paper's Fig. 2 accuracy


@dataclass
class Outcome:
    sample: int
    variant: str
    status: str
    reason: str
    steps: int
    translation_mm: float
    rotation_deg: float
    start: dict[str, Any] | None = None  # the sample's overrides (initial pose, K̂, seed)
    notes: list[str] = field(default_factory=list)  # what the loop did on its own (RunResult meta)

    @property
    def success(self) -> bool:
        return (
            self.status == "converged"
            and self.translation_mm < SUCCESS_MM
            and self.rotation_deg < SUCCESS_DEG
        )


def _random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def object_in_view(
    base: Scenario, translation_cm: np.ndarray, rotation_deg: np.ndarray, margin: float = 0.05
) -> bool:
    """Whether the object's four corners project inside the initial image (with a margin).

    A servoing task starts with the object in view; samples that lose it are drawn again.
    """
    from ..geometry import inv_pose
    from ..scenarios import InitialPose
    from ..world.scene import reference_pose

    h = base.world.size / 2.0
    corners = np.array([[-h, -h, 0.0, 1.0], [h, -h, 0.0, 1.0], [h, h, 0.0, 1.0], [-h, h, 0.0, 1.0]])
    initial = InitialPose(translation_cm=tuple(translation_cm), rotation_deg=tuple(rotation_deg))
    T_cw = inv_pose(reference_pose(base.world.distance) @ initial.pose())
    m = (corners @ T_cw.T)[:, :3]
    if np.any(m[:, 2] <= 0.05):
        return False
    cam = base.camera.camera()
    px = cam.project(m)
    mu, mv = margin * cam.width, margin * cam.height
    return bool(
        np.all((px[:, 0] > mu) & (px[:, 0] < cam.width - mu) & (px[:, 1] > mv) & (px[:, 1] < cam.height - mv))
    )


def sample_overrides(
    base: Scenario, rng: np.random.Generator, *, focal_error: float, pp_error: float, tries: int = 1000
) -> dict[str, Any]:
    """Initial pose of the base's magnitude in a random direction (object in view), random K̂ errors."""
    for _ in range(tries):
        t = np.linalg.norm(base.initial.translation_cm) * _random_unit(rng)
        t[2] = -abs(t[2])  # start further from the object than the reference, as in the paper
        r = np.linalg.norm(base.initial.rotation_deg) * _random_unit(rng)
        if object_in_view(base, t, r):
            break
    else:
        raise ValueError(f"no initial pose of this magnitude keeps the object in view ({tries} draws)")
    cam = base.camera
    return {
        "initial.translation_cm": [float(x) for x in t],
        "initial.rotation_deg": [float(x) for x in r],
        "assumed.au": float(cam.au * (1 + rng.uniform(-focal_error, focal_error))),
        "assumed.av": float(cam.av * (1 + rng.uniform(-focal_error, focal_error))),
        "assumed.u0": float((cam.width - 1) / 2 + rng.uniform(-pp_error, pp_error) * cam.width),
        "assumed.v0": float((cam.height - 1) / 2 + rng.uniform(-pp_error, pp_error) * cam.height),
    }


RANDOM_TRANSLATION_M = (0.3, 0.7)
RANDOM_ROTATION_DEG = (15.0, 40.0)
RANDOM_FOCAL = (0.5, 1.8)
RANDOM_PP_PX = 40.0  # of a 640-px-wide image


def sample_random_start(
    base: Scenario, rng: np.random.Generator, *, seeds: int, tries: int = 1000
) -> dict[str, Any]:
    """A Fig. 2-sized random start (module docstring), the object in view."""
    for _ in range(tries):
        t = 100.0 * rng.uniform(*RANDOM_TRANSLATION_M) * _random_unit(rng)
        t[2] = -abs(t[2])  # start further from the object than the reference, as in the paper
        r = rng.uniform(*RANDOM_ROTATION_DEG) * _random_unit(rng)
        if object_in_view(base, t, r):
            break
    else:
        raise ValueError(f"no random start keeps the object in view ({tries} draws)")
    cam = base.camera
    pp = RANDOM_PP_PX * cam.width / 640.0
    return {
        "initial.translation_cm": [float(x) for x in t],
        "initial.rotation_deg": [float(x) for x in r],
        "assumed.au": float(cam.au * rng.uniform(*RANDOM_FOCAL)),
        "assumed.av": float(cam.av * rng.uniform(*RANDOM_FOCAL)),
        "assumed.u0": float((cam.width - 1) / 2 + rng.uniform(-pp, pp)),
        "assumed.v0": float((cam.height - 1) / 2 + rng.uniform(-pp, pp)),
        "world.seed": int(rng.integers(seeds)),
    }


def run_one(scenario: dict, overrides: dict, sample: int, variant: str) -> Outcome:
    """One run (executed in a worker process)."""
    from .loop import Simulation

    sc = Scenario.model_validate(scenario).with_overrides({**overrides, **VARIANTS[variant]})
    try:
        res = Simulation(sc).run()
        return Outcome(
            sample,
            variant,
            res.status,
            res.reason,
            res.steps,
            res.final_translation_mm,
            res.final_rotation_deg,
            overrides,
            list(res.meta.get("notes", [])),
        )
    except Exception as exc:  # a crashed run is a failed run, with its reason
        why = f"{type(exc).__name__}: {exc}"
        return Outcome(sample, variant, "failed", why, 0, np.nan, np.nan, overrides)


def jobs(
    base: Scenario,
    n: int,
    seed: int,
    focal_error: float,
    pp_error: float,
    variants: list[str],
    random_seeds: int | None = None,
):
    """(scenario, overrides, sample, variant) of every run; ``random_seeds``: random starts."""
    rng = np.random.default_rng(seed)
    data = base.model_dump(mode="json")
    for i in range(n):
        if random_seeds is None:
            ov = sample_overrides(base, rng, focal_error=focal_error, pp_error=pp_error)
        else:
            ov = sample_random_start(base, rng, seeds=random_seeds)
        for v in variants:
            yield data, ov, i, v


def failure_reasons(outcomes: list[Outcome]) -> dict[str, int]:
    """Counts of the reasons of the runs that did not succeed (numbers replaced by #)."""
    counts: dict[str, int] = {}
    for o in outcomes:
        if o.success:
            continue
        why = o.reason if o.status != "converged" else "converged but not within 1 mm / 0.1°"
        key = f"{o.status}: " + re.sub(r"\d+(\.\d+)?(e-?\d+)?", "#", why)[:110]
        counts[key] = counts.get(key, 0) + 1
    return dict(sorted(counts.items(), key=lambda kv: -kv[1]))


def loop_actions(outcomes: list[Outcome]) -> dict[str, int]:
    """How many runs the loop's own actions touched: the gain boost of a slow loop (control/rate.py) and
    the widened photometric model (counted once per run)."""
    kinds = {"gain boost": "gains ×", "widened (30)": "widened"}
    return {k: sum(any(mark in n for n in o.notes) for o in outcomes) for k, mark in kinds.items()}


def worst_cases(outcomes: list[Outcome], n: int = 5) -> list[Outcome]:
    """The n runs furthest from the goal (failed runs without a pose first)."""
    return sorted(outcomes, key=lambda o: -np.nan_to_num(o.translation_mm, nan=np.inf))[:n]


def format_worst(outcomes: list[Outcome]) -> str:
    lines = ["| sample | status | steps | t (mm) | r (°) | start: t (cm), θu (°), K̂ (αu, αv, u0, v0), seed |"]
    lines.append("|---|---|---|---|---|---|")
    for o in outcomes:
        st = o.start or {}
        t = np.round(st.get("initial.translation_cm", [np.nan] * 3), 1).tolist()
        r = np.round(st.get("initial.rotation_deg", [np.nan] * 3), 1).tolist()
        k = [round(float(st.get(f"assumed.{x}", np.nan)), 1) for x in ("au", "av", "u0", "v0")]
        lines.append(
            f"| {o.sample} | {o.status} | {o.steps} | {o.translation_mm:.3f} | {o.rotation_deg:.4f} | "
            f"{t}, {r}, {k}, {st.get('world.seed', '-')} |"
        )
    return "\n".join(lines)


def report(outcomes: list[Outcome]) -> dict[str, dict[str, float]]:
    """Success rate and final-error percentiles (of successful runs) per variant."""
    table = {}
    for v in dict.fromkeys(o.variant for o in outcomes):
        rows = [o for o in outcomes if o.variant == v]
        ok = [o for o in rows if o.success]
        tm = np.array([o.translation_mm for o in ok]) if ok else np.array([np.nan])
        rd = np.array([o.rotation_deg for o in ok]) if ok else np.array([np.nan])
        table[v] = {
            "runs": len(rows),
            "success_rate": len(ok) / len(rows),
            "t_mm_p50": float(np.percentile(tm, 50)),
            "t_mm_p90": float(np.percentile(tm, 90)),
            "r_deg_p50": float(np.percentile(rd, 50)),
            "r_deg_p90": float(np.percentile(rd, 90)),
        }
    return table


def format_table(table: dict[str, dict[str, float]]) -> str:
    lines = [
        "| variant | runs | success | t p50 (mm) | t p90 (mm) | r p50 (°) | r p90 (°) |",
        "|---|---|---|---|---|---|---|",
    ]
    for v, r in table.items():
        lines.append(
            f"| {v} | {r['runs']} | {r['success_rate']:.0%} | {r['t_mm_p50']:.4f} | "
            f"{r['t_mm_p90']:.4f} | {r['r_deg_p50']:.5f} | {r['r_deg_p90']:.5f} |"
        )
    return "\n".join(lines)


def run_sweep(
    base: Scenario,
    n: int,
    *,
    seed: int = 0,
    workers: int | None = None,
    dask_address: str | None = None,
    focal_error: float = 0.5,
    pp_error: float = 0.05,
    variants: list[str] | None = None,
    random_seeds: int | None = None,
    progress: Callable[[Outcome], None] | None = None,
) -> list[Outcome]:
    """Every run of :func:`jobs`, in sample order; ``progress(outcome)`` as each one finishes."""
    variants = variants or list(VARIANTS)
    todo = list(jobs(base, n, seed, focal_error, pp_error, variants, random_seeds))
    if dask_address:
        from distributed import Client

        with Client(dask_address) as client:
            futures = [client.submit(run_one, *job, pure=False) for job in todo]
            return client.gather(futures)
    with ProcessPoolExecutor(max_workers=workers or os.cpu_count()) as pool:
        futures = [pool.submit(run_one, *job) for job in todo]
        if progress is not None:
            for done in as_completed(futures):
                progress(done.result())
        return [f.result() for f in futures]


def progress_line(o: Outcome) -> str:
    """One finished run, as ``--progress`` prints it."""
    mark = "ok  " if o.success else "FAIL"
    return (
        f"{mark} sample {o.sample} {o.variant}: {o.status} after {o.steps} steps, "
        f"{o.translation_mm:.3f} mm, {o.rotation_deg:.4f}°" + ("" if o.success else f" ({o.reason[:160]})")
    )


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(
        prog="dvs sweep", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("scenario", help=f"one of {', '.join(list_scenarios())} or a YAML path")
    p.add_argument("--n", type=int, default=10, help="number of sampled initial conditions")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument(
        "--dask",
        dest="dask_address",
        default=None,
        metavar="ADDRESS",
        help="run on a Dask cluster, e.g. tcp://127.0.0.1:8786",
    )
    p.add_argument("--focal-error", type=float, default=0.5, help="K̂ focal error, ± fraction")
    p.add_argument("--pp-error", type=float, default=0.05, help="K̂ principal point error, ± image fraction")
    p.add_argument(
        "--variants",
        default=None,
        help="comma-separated subset of variants (default: all; with --random-starts: nonmetric+planning)",
    )
    p.add_argument(
        "--random-starts", action="store_true", help="Fig. 2-sized random starts (see above) instead"
    )
    p.add_argument("--seeds", type=int, default=5, help="--random-starts: number of world.seed values")
    add_overrides_argument(p)
    p.add_argument("--out", type=Path, default=None, help="write outcomes.json and table.md here")
    p.add_argument("--progress", action="store_true", help="print each run as it finishes (stderr)")
    args = p.parse_args(argv)
    default = "nonmetric+planning" if args.random_starts else ",".join(VARIANTS)
    variants = (args.variants or default).split(",")
    bad = [v for v in variants if v not in VARIANTS]
    if bad or args.n < 1:
        print(f"dvs sweep: unknown variants {bad}" if bad else "dvs sweep: --n must be ≥ 1", file=sys.stderr)
        return 2
    try:
        base = load_scenario(args.scenario).with_overrides(args.overrides)
    except ValueError as exc:
        print(f"dvs sweep: {exc}", file=sys.stderr)
        return 2
    outcomes = run_sweep(
        base,
        args.n,
        seed=args.seed,
        workers=args.workers,
        dask_address=args.dask_address,
        focal_error=args.focal_error,
        pp_error=args.pp_error,
        variants=variants,
        random_seeds=args.seeds if args.random_starts else None,
        progress=(lambda o: print(progress_line(o), file=sys.stderr, flush=True)) if args.progress else None,
    )
    table = report(outcomes)
    md = format_table(table)
    kind = "random Fig. 2-sized starts" if args.random_starts else "samples"
    print(
        f"{base.name}: {len(outcomes)} runs ({args.n} {kind} × {len(variants)} variants, budget "
        f"{base.stop.max_steps} steps), success = converged with < {SUCCESS_MM} mm and < {SUCCESS_DEG}°"
    )
    print(md)
    reasons = failure_reasons(outcomes)
    if reasons:
        md += "\n\nfailure reasons:\n" + "\n".join(f"- {n} × {why}" for why, n in reasons.items())
        print("failure reasons:", *(f"  {n} × {why}" for why, n in reasons.items()), sep="\n")
    actions = ", ".join(f"{k} in {n}" for k, n in loop_actions(outcomes).items())
    md += f"\n\nthe loop's own actions (runs): {actions}"
    print(f"the loop's own actions (runs): {actions}")
    worst = format_worst(worst_cases(outcomes))
    md += "\n\nworst cases:\n" + worst
    print("worst cases:", worst, sep="\n")
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "outcomes.json").write_text(
            json.dumps([asdict(o) for o in outcomes], indent=1, default=float, ensure_ascii=False)
        )
        (args.out / "table.md").write_text(md + "\n")
    return 0
