"""``dvs run SCENARIO [--set key=value ...] [--out DIR] [--video FILE.mp4|.gif [--fps N]]``: a
headless run with figures, and a video of its panels and 3-D path (dvs_core.sim.video)."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from tqdm import tqdm

from ..scenarios import add_overrides_argument, list_scenarios, load_scenario
from ..sim import StepInfo, make_simulation
from ..sim.video import VideoRecorder, check_video_path
from . import Parser, output_folder


def main(argv: list[str]) -> int:
    p = Parser(prog="dvs run", description=__doc__)
    p.add_argument("scenario", help=f"name ({', '.join(list_scenarios())}) or path to a YAML file")
    add_overrides_argument(p)
    p.add_argument("--out", type=Path, default=None, help="run folder (default runs/SCENARIO-TIME)")
    p.add_argument("--no-figures", action="store_true", help="write telemetry only")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--video", type=Path, default=None, metavar="FILE", help="also write the run as a video: .mp4 or .gif"
    )
    p.add_argument("--fps", type=float, default=25.0, help="video frames per simulated second (default 25)")
    args = p.parse_args(argv)
    try:
        if args.video is not None:
            check_video_path(args.video, args.fps)
            output_folder(args.video.parent)
        sc = load_scenario(args.scenario).with_overrides(args.overrides)
        out = output_folder(args.out or Path("runs") / f"{sc.name}-{time.strftime('%Y%m%d-%H%M%S')}")
        sim = make_simulation(sc)
    except ValueError as exc:
        print(f"dvs run: {exc}", file=sys.stderr)
        return 2
    bar = tqdm(total=sc.stop.max_steps, disable=args.quiet, unit="step", desc=sc.name)
    video = VideoRecorder(sim, args.video, fps=args.fps) if args.video is not None else None

    def progress(k: int, info: StepInfo) -> None:
        eps = info.eps
        bar.update(1)
        bar.set_postfix_str(f"|ev|={float((eps[:3] ** 2).sum() ** 0.5):.2e} {info.phase}")
        if video is not None:
            video(k, info)

    try:
        result = sim.run(progress=progress)
    finally:
        if video is not None:
            video.close()
    bar.close()
    result.save(out, figures=not args.no_figures)
    s = result.summary()
    print(json.dumps(s, indent=2, default=float, ensure_ascii=False))
    print(f"run folder: {out}")
    if video is not None:
        print(f"video: {video.path} ({video.frames} frames, {video.path.stat().st_size / 1e3:.0f} kB)")
    return 0 if result.status == "converged" else 1
