"""``dvs compare LESSON [--set key=value ...] [--out DIR]``: a lesson's side-by-side comparison, headless.

Runs the variants of the lesson's (first) comparison step from the settings the lesson has reached
there, then writes ``comparison.png`` (one figure, all variants) and ``comparison.csv`` (one row per
variant and step) and prints one line per variant.  ``--set`` overrides apply on top of the lesson's
own settings (each lesson fixes its image size, 320×240), e.g. ``--set world.seed=3``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ..lessons import list_lessons, load_lesson
from ..scenarios import add_overrides_argument
from ..sim.compare import run_comparison
from . import Parser, output_folder


def main(argv: list[str]) -> int:
    p = Parser(prog="dvs compare", description=__doc__)
    p.add_argument("lesson", help=f"one of {', '.join(list_lessons())} or a lesson YAML path")
    add_overrides_argument(p)
    p.add_argument("--out", type=Path, default=None, help="folder (default runs/compare-LESSON-TIME)")
    args = p.parse_args(argv)
    try:
        lesson = load_lesson(args.lesson)
        steps = [i for i, s in enumerate(lesson.steps) if s.action and s.action.kind == "compare"]
        if not steps:
            raise ValueError(f"lesson {lesson.name!r} has no comparison step")
        base = lesson.base()
        base = base.with_overrides(lesson.settings_at(steps[0], base)).with_overrides(args.overrides)
        action = lesson.steps[steps[0]].action
        assert action is not None  # ``steps`` are those with a 'compare' action
        spec = action.comparison
        spec.scenarios(base)  # validate before running anything
        stamp = time.strftime("%Y%m%d-%H%M%S")
        out = output_folder(args.out or Path("runs") / f"compare-{lesson.name}-{stamp}")
    except ValueError as exc:
        print(f"dvs compare: {exc}", file=sys.stderr)
        return 2
    cmp = run_comparison(base, spec)
    cmp.figure(out / "comparison.png")
    cmp.write_csv(out / "comparison.csv")
    for s in cmp.summary():
        pose = f"{s['final_translation_mm']:9.3f} mm  {s['final_rotation_deg']:7.3f}°"
        print(
            f"{s['variant']:32s} {s['status']:9s} {s['steps']:5d} steps  {pose}  "
            f"RMS {s['final_rms_grey']:.2f}  {s['median_loop_ms']:.0f} ms/step"
        )
    print(f"folder: {out}")
    return 0
