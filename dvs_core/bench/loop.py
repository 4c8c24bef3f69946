"""``dvs bench loop``: closed-loop rate (render + register + control + robot) at 320×240.

Runs real closed loops (the Fig. 2 task scaled to 320×240: α = 250 px, K̂ = 450/400) and prints the
per-step medians of each stage and the loop rate, against the 30 Hz target (the paper's rate).
"""

from __future__ import annotations

import argparse

import numpy as np

from . import machine_line

TARGET_HZ = 30.0


def main(argv: list[str]) -> int:
    from ..scenarios import load_scenario
    from ..sim import Simulation

    p = argparse.ArgumentParser(prog="dvs bench loop", description=__doc__)
    p.add_argument("--scenario", default="paper-fig2-saddle")
    p.add_argument("--steps", type=int, default=300, help="steps per run")
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--height", type=int, default=240)
    args = p.parse_args(argv)
    scale = args.width / 640.0
    base = load_scenario(args.scenario)
    sc = base.with_overrides(
        {
            "camera.width": args.width,
            "camera.height": args.height,
            "camera.au": base.camera.au * scale,
            "camera.av": base.camera.av * scale,
            "assumed.au": base.assumed.au * scale,
            "assumed.av": base.assumed.av * scale,
            "stop.max_steps": args.steps,
        }
    )
    print(machine_line())
    sim = Simulation(sc)  # construction compiles/warms the kernels
    res = sim.run()
    a = res.arrays
    tracking = slice(1, None)  # step 0 is the global initialisation (SIFT + RANSAC), reported apart
    loop = a["loop_ms"][tracking]
    print(f"scenario {sc.name} at {args.width}×{args.height}, {res.steps} steps, status {res.status}")
    print(f"  initialisation step: {a['loop_ms'][0]:.1f} ms (features + RANSAC + direct refinement)")
    print("| stage | median ms | p90 ms |")
    print("|---|---|---|")
    for name in ("render_ms", "reg_ms", "loop_ms"):
        v = a[name][tracking]
        print(f"| {name[:-3]} | {np.median(v):.2f} | {np.percentile(v, 90):.2f} |")
    other = loop - a["render_ms"][tracking] - a["reg_ms"][tracking]
    print(f"| control + robot + telemetry | {np.median(other):.2f} | {np.percentile(other, 90):.2f} |")
    print(f"| registration iterations | {np.median(a['reg_iterations'][tracking]):.0f} | "
          f"{np.percentile(a['reg_iterations'][tracking], 90):.0f} |")
    hz = 1000.0 / np.median(loop)
    print(f"loop rate: {hz:.1f} Hz (median)  target ≥ {TARGET_HZ:.0f} Hz  ratio {hz / TARGET_HZ:.2f}")
    print(f"final error: {res.final_translation_mm:.3f} mm, {res.final_rotation_deg:.4f}°")
    return 0
