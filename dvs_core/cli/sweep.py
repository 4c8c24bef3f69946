"""``dvs sweep SCENARIO --n N [--random-starts] [--dask ADDRESS] [--out DIR]``: the Monte-Carlo sweep
of :mod:`dvs_core.sim.sweep` (its docstring is the help), a table per variant printed and written."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path

from ..scenarios import add_overrides_argument, list_scenarios, load_scenario
from ..sim import sweep
from ..sim.sweep import (
    SUCCESS_DEG,
    SUCCESS_MM,
    VARIANTS,
    failure_reasons,
    format_by_start,
    format_table,
    format_worst,
    loop_actions,
    progress_line,
    report,
    run_sweep,
    success_by_start,
    worst_cases,
)
from . import Parser, output_folder


def main(argv: list[str]) -> int:
    p = Parser(
        prog="dvs sweep", description=sweep.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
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
        if args.out:
            output_folder(args.out)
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
    if args.random_starts:
        by_start = format_by_start(success_by_start(outcomes, (base.camera.au, base.camera.av)))
        md += "\n\nsuccess by start:\n" + by_start
        print("success by start:", by_start, sep="\n")
    worst = format_worst(worst_cases(outcomes))
    md += "\n\nworst cases:\n" + worst
    print("worst cases:", worst, sep="\n")
    if args.out:
        (args.out / "outcomes.json").write_text(
            json.dumps([asdict(o) for o in outcomes], indent=1, default=float, ensure_ascii=False)
        )
        (args.out / "table.md").write_text(md + "\n")
    return 0
