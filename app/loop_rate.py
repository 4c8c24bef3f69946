"""Loop rate of the live demonstrator with no browser vs one browser connected, and the README screenshot.

    python -m app.loop_rate [--scenario plane] [--seconds 10] [--rounds 2] [--set KEY=VALUE ...]
    python -m app.loop_rate --screenshot artifacts/screenshot.png --scenario paper-fig2-arm --steps 60

The engine runs flat out (rate 0).  Rounds alternate "none" / "browser" (a headless Chromium on the
viser page); each round resets the run, warms up for 2 s and counts steps for ``--seconds``.
Reported per condition: median steps/s over rounds and the median per-step compute time (telemetry
loop_ms: render + registration + control).
"""

from __future__ import annotations

import argparse
import json
import socket
import time
from pathlib import Path

import numpy as np

from dvs_core.scenarios import parse_assignments

from .browser import Browser
from .serve import Demo

WARMUP_S = 2.0
HIDE_NOTICE = """[...document.querySelectorAll('div')]
  .filter(d => d.innerText && d.innerText.startsWith('Software WebGL') && d.offsetHeight < 200)
  .forEach(d => d.style.display = 'none'); true"""


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _round(demo: Demo, seconds: float) -> tuple[float, float]:
    """(steps per second, median loop_ms) of one reset-and-run round."""
    eng = demo.engine
    eng.call("reset")
    eng.call("start")
    time.sleep(WARMUP_S)
    s0, t0 = eng.snapshot, time.perf_counter()
    time.sleep(seconds)
    s1, t1 = eng.snapshot, time.perf_counter()
    eng.call("pause")
    if not s1.playing or s1.k - s0.k < 2:
        raise RuntimeError(
            f"the run stopped during the round ({s1.phase}: {s1.reason}); use a longer scenario"
        )
    loop_ms = s1.telemetry(s0.k)["loop_ms"]
    return (s1.k - s0.k) / (t1 - t0), float(np.median(loop_ms))


def measure(demo: Demo, *, seconds: float, rounds: int) -> dict[str, dict[str, float]]:
    rates: dict[str, list[tuple[float, float]]] = {"none": [], "browser": []}
    with Browser(timeout=60) as b:
        for _ in range(rounds):
            b.open("about:blank")
            rates["none"].append(_round(demo, seconds))
            b.open(demo.viewer_url)
            b.wait_for("document.body.innerText.includes('Connected')")
            rates["browser"].append(_round(demo, seconds))
    return {
        cond: {
            "steps_per_s": float(np.median([r for r, _ in v])),
            "loop_ms": float(np.median([m for _, m in v])),
            "rounds": len(v),
        }
        for cond, v in rates.items()
    }


def screenshot(demo: Demo, path: Path, steps: int) -> None:
    eng = demo.engine
    eng.call("start")
    with Browser(width=1600, height=1000, timeout=120) as b:
        b.open(demo.viewer_url)
        b.wait_for("document.body.innerText.includes('Connected')")
        eng.wait(lambda s: s.k >= steps or not s.playing, timeout=600)
        time.sleep(4.0)  # the last images and the scene's fade-in (the loop keeps running)
        b.evaluate(HIDE_NOTICE)
        time.sleep(0.5)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b.screenshot())


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m app.loop_rate", description=__doc__)
    p.add_argument("--scenario", default="plane")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--screenshot", type=Path, default=None, help="only take the README screenshot")
    p.add_argument("--steps", type=int, default=60, help="screenshot after this many steps")
    args = p.parse_args(argv)
    overrides = {"stop.max_steps": 100000, **parse_assignments(args.overrides)}
    demo = Demo(args.scenario, viser_port=_port(), api_port=_port(), rate=0, overrides=overrides)
    try:
        demo.start(play=False)
        if args.screenshot is not None:
            screenshot(demo, args.screenshot, args.steps)
            print(f"screenshot: {args.screenshot}")
        else:
            print(json.dumps(measure(demo, seconds=args.seconds, rounds=args.rounds), indent=2))
    finally:
        demo.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
