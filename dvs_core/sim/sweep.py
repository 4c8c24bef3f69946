"""``dvs sweep SCENARIO --n N``: Monte-Carlo initial poses and calibration errors.

Each sample draws an initial displacement of the scenario's magnitude (same translation norm and
rotation angle, random directions) and random focal / principal-point errors of K̂, then runs every
variant — control error (12) vs (9), path planning on/off — on it.  Runs go to a process pool, or to a
Dask cluster with ``--dask ADDRESS``.  Reported: success rate and final-error percentiles per variant.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..scenarios import Scenario, add_overrides_argument, list_scenarios, load_scenario

# Without planning the proportional law (20) runs with the same λ = 10 as the planned law (28).
_PROPORTIONAL = {"control.law": "proportional", "control.lambda_v": 10.0, "control.lambda_w": 10.0}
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
        )
    except Exception as exc:  # a crashed run is a failed run, with its reason
        return Outcome(sample, variant, "failed", f"{type(exc).__name__}: {exc}", 0, np.nan, np.nan)


def jobs(base: Scenario, n: int, seed: int, focal_error: float, pp_error: float, variants: list[str]):
    rng = np.random.default_rng(seed)
    data = base.model_dump(mode="json")
    for i in range(n):
        ov = sample_overrides(base, rng, focal_error=focal_error, pp_error=pp_error)
        for v in variants:
            yield data, ov, i, v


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
) -> list[Outcome]:
    variants = variants or list(VARIANTS)
    todo = list(jobs(base, n, seed, focal_error, pp_error, variants))
    if dask_address:
        from distributed import Client

        with Client(dask_address) as client:
            futures = [client.submit(run_one, *job, pure=False) for job in todo]
            return client.gather(futures)
    with ProcessPoolExecutor(max_workers=workers or os.cpu_count()) as pool:
        return list(pool.map(run_one, *zip(*todo, strict=True)))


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
    p.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated subset of variants")
    add_overrides_argument(p)
    p.add_argument("--out", type=Path, default=None, help="write outcomes.json and table.md here")
    args = p.parse_args(argv)
    variants = args.variants.split(",")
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
    )
    table = report(outcomes)
    md = format_table(table)
    print(
        f"{base.name}: {len(outcomes)} runs ({args.n} samples × {len(variants)} variants), success = "
        f"converged with < {SUCCESS_MM} mm and < {SUCCESS_DEG}°"
    )
    print(md)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "outcomes.json").write_text(
            json.dumps([asdict(o) for o in outcomes], indent=1, default=float, ensure_ascii=False)
        )
        (args.out / "table.md").write_text(md + "\n")
    return 0
