"""Loop rate: the headless Simulation against the live demonstrator with no client and with one
headless Chromium, side by side.

    python -m app.loop_rate [--scenario plane] [--seconds 10] [--rounds 2] [--view-hz 10] [--scene-hz 1]
                            [--set K=V ...]

Every condition runs the same scenario flat out (the engine at rate 0).  Each round goes through
"headless" (a bare :class:`~dvs_core.sim.Simulation` stepped in a loop in this process, the live
engine paused: what a scripted run gets), "none" (the live engine, no client: the view sends
nothing) and "browser" (a headless Chromium on the viser page, a 1280×800 window at device pixel
ratio 1: the view sends everything, and the page's software-WebGL rendering shares the cores); each
one resets the run, warms up for 2 s and counts steps for ``--seconds``.
Reported per condition (medians over rounds): steps/s and its ratio to headless, the per-step compute
time (telemetry loop_ms: render + registration + control), the budget of the cores — this process's
(all its threads: the loop, the view, the servers) and the client's processes' — and, for the
browser, the updates the view sent per second (3-D scene, image panels), the page's frame rate
(requestAnimationFrame callbacks per second: how smooth the page is) and the WebGL frames it drew
per second (viser's client draws the 3-D scene only for a moment after it changed).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from dvs_core.bench import table
from dvs_core.scenarios import Scenario, add_overrides_argument, parse_assignments
from dvs_core.sim import Simulation

from .browser import Browser
from .serve import Demo, free_port
from .viewer import SCENE_HZ

WARMUP_S = 2.0
WINDOW = (1280, 800)  # the browser's viewport, CSS px at device pixel ratio 1 (a laptop's window)


def _tree_cpu_s(root: int) -> float:
    """CPU seconds (user + system) used so far by process ``root`` and its descendants (Linux /proc)."""
    parent, cpu = {}, {}
    tick = os.sysconf("SC_CLK_TCK")
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            parent[int(d.name)], cpu[int(d.name)] = int(fields[1]), (int(fields[11]) + int(fields[12])) / tick
    total = 0.0
    for pid, seconds in cpu.items():
        p = pid
        while p not in (0, 1, root) and p in parent:
            p = parent[p]
        total += seconds if p == root else 0.0
    return total


PAGE_FRAMES = """(() => {
  if (window.__dvsFrames === undefined) {
    window.__dvsFrames = 0;
    const tick = () => { window.__dvsFrames += 1; requestAnimationFrame(tick); };
    requestAnimationFrame(tick);
  }
  const gl = (window.__viserTestpoints || {}).rendererInfo;
  return [window.__dvsFrames, gl ? gl.render.frame : 0];
})()"""


def _headless(scenario: Scenario, seconds: float, client_pid: int) -> dict[str, float]:
    """The bare Simulation stepped flat out in this thread: the rate a scripted run gets."""
    sim = Simulation(scenario)
    t_end = time.perf_counter() + WARMUP_S
    while time.perf_counter() < t_end:
        sim.step()
    k0, t0, c0, b0 = sim.k, time.perf_counter(), time.process_time(), _tree_cpu_s(client_pid)
    while time.perf_counter() < t0 + seconds and sim.active:
        sim.step()
    k1, t1, c1, b1 = sim.k, time.perf_counter(), time.process_time(), _tree_cpu_s(client_pid)
    if not sim.active or k1 - k0 < 2:
        raise RuntimeError(f"the run stopped during the round ({sim.phase}: {sim.reason})")
    return {
        "steps_per_s": (k1 - k0) / (t1 - t0),
        "loop_ms": float(np.median(sim.telemetry.arrays(k0)["loop_ms"])),
        "cpu_s_per_step": (c1 - c0) / (k1 - k0),
        "own_cores": (c1 - c0) / (t1 - t0),
        "client_cores": (b1 - b0) / (t1 - t0),
    }


def _round(demo: Demo, seconds: float, client_pid: int, page: Browser | None = None) -> dict[str, float]:
    """One reset-and-run round: steps/s, median loop_ms, own CPU s per step, client cores busy (and
    with ``page``, its frame rate and WebGL frames per second)."""
    eng, sent = demo.engine, demo.viewer.sent
    eng.call("reset")
    eng.call("start")
    time.sleep(WARMUP_S)
    f0 = page.evaluate(PAGE_FRAMES) if page else (0, 0)
    s0, t0, c0, b0 = eng.snapshot, time.perf_counter(), time.process_time(), _tree_cpu_s(client_pid)
    n0 = dict(sent)
    time.sleep(seconds)
    s1, t1, c1, b1 = eng.snapshot, time.perf_counter(), time.process_time(), _tree_cpu_s(client_pid)
    n1 = dict(sent)
    f1 = page.evaluate(PAGE_FRAMES) if page else (0, 0)
    eng.call("pause")
    steps = s1.k - s0.k
    if not s1.playing or steps < 2:
        raise RuntimeError(
            f"the run stopped during the round ({s1.phase}: {s1.reason}); use a longer scenario"
        )
    out = {
        "steps_per_s": steps / (t1 - t0),
        "loop_ms": float(np.median(s1.telemetry(s0.k)["loop_ms"])),
        "cpu_s_per_step": (c1 - c0) / steps,
        "own_cores": (c1 - c0) / (t1 - t0),
        "client_cores": (b1 - b0) / (t1 - t0),
    }
    if page:
        out["scene_hz"] = (n1["scene"] - n0["scene"]) / (t1 - t0)
        out["panels_hz"] = (n1["images"] - n0["images"]) / (t1 - t0)
        out["page_fps"] = (f1[0] - f0[0]) / (t1 - t0)
        out["webgl_fps"] = (f1[1] - f0[1]) / (t1 - t0)
    return out


def measure(demo: Demo, *, seconds: float, rounds: int) -> dict[str, dict[str, float]]:
    rows: dict[str, list[dict[str, float]]] = {"headless": [], "none": [], "browser": []}
    with Browser(width=WINDOW[0], height=WINDOW[1], timeout=60) as b:
        for _ in range(rounds):
            b.open("about:blank")
            rows["headless"].append(_headless(demo.engine.snapshot.scenario, seconds, b.pid))
            rows["none"].append(_round(demo, seconds, b.pid))
            b.open(demo.viewer_url)
            b.wait_for("document.body.innerText.includes('Connected')")
            rows["browser"].append(_round(demo, seconds, b.pid, page=b))
    out = {
        cond: {key: round(float(np.median([r[key] for r in v])), 3) for key in v[0]} | {"rounds": len(v)}
        for cond, v in rows.items()
    }
    base = out["headless"]["steps_per_s"]
    for cond in out:
        out[cond]["vs_headless"] = round(out[cond]["steps_per_s"] / base, 3)
    return out


COLUMNS = (  # the table's columns: header, figure, format (the JSON below it has every figure)
    ("steps/s", "steps_per_s", ".2f"),
    ("× headless", "vs_headless", ".2f"),
    ("loop ms", "loop_ms", ".1f"),
    ("own cores", "own_cores", ".2f"),
    ("client cores", "client_cores", ".2f"),
    ("3-D Hz", "scene_hz", ".1f"),
    ("panels Hz", "panels_hz", ".1f"),
    ("page fps", "page_fps", ".1f"),
    ("WebGL fps", "webgl_fps", ".1f"),
)


GOES_ON = {"stop.max_steps": 100_000, "stop.tol_v": 1e-12, "stop.tol_w": 1e-12}  # no budget, no convergence


def measured_demo(
    scenario: str, overrides: dict[str, Any], view_hz: float, scene_hz: float, **options: Any
) -> Demo:
    """A demonstrator on free loopback ports whose live run goes on (GOES_ON, then ``overrides``)
    flat out: what a rate is measured on (here, in app.viewers_bench and app.own_runs_bench;
    ``options``: more of Demo's).  ValueError for a bad scenario or override."""
    return Demo(
        scenario,
        viser_port=free_port(),
        api_port=free_port(),
        rate=0,
        overrides=GOES_ON | overrides,
        view_hz=view_hz,
        scene_hz=scene_hz,
        **options,
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m app.loop_rate", description=__doc__)
    p.add_argument("--scenario", default="plane")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--view-hz", type=float, default=10.0, help="rate of the status and image panels, Hz")
    p.add_argument("--scene-hz", type=float, default=SCENE_HZ, help="rate of the 3-D scene while playing, Hz")
    add_overrides_argument(p)
    args = p.parse_args(argv)
    demo = measured_demo(args.scenario, parse_assignments(args.overrides), args.view_hz, args.scene_hz)
    try:
        demo.start(play=False)
        result = measure(demo, seconds=args.seconds, rounds=args.rounds)
        print(
            f"{args.scenario}, engine flat out, panels {args.view_hz:g} Hz, "
            f"3-D scene {args.scene_hz:g} Hz, browser window {WINDOW[0]}×{WINDOW[1]}, "
            f"medians of {args.rounds} rounds, "
            f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}"
        )
        print(table(result, "condition", COLUMNS))
        print(json.dumps(result, indent=2))
    finally:
        demo.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
