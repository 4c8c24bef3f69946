"""``dvs bench loop``: closed-loop rate (render + register + control + robot), previous renderer vs now.

Runs real closed loops of the Fig. 2 task scaled to ``--size`` (α = 500 px at 640×480, K̂ = 900/800 at
640×480, both scaled with the width) twice: with the single-threaded previous renderer
(:mod:`dvs_core.bench.previous`) and with the current one.  Both render the same images before the
camera noise (to ≤ 1 grey and ≤ 0.01 grey RMS, tests/world/test_render_parallel.py); the noise has the
same distribution but another stream (numpy's generator then, :mod:`dvs_core.world.noise` now), so the
two trajectories differ by the noise alone.  The table gives
the per-step medians of each stage side by side and the loop rate against the 30 Hz target (the paper's
rate).  The render and the ESM pass take turns on the two
cores: each splits its work over the calling thread and one helper that sleeps while the other runs.

``--scale`` prints instead how a step's time grows with the image size (320×240, 640×480, 1280×960) and
the template's pixel count (10k, 30k, 100k, set by the template's fraction of the object's box; a row
says so when the object is too small in that image), with the current renderer, from a small start
(:data:`SCALE_START`).

``--photometric`` prints a DVS tracking step beside a photometric visual servoing step of each of its
laws (:mod:`dvs_core.control.photometric`), the same task from the same small start: the render, the
registration (32) or the photometric law, the whole step.  The Levenberg–Marquardt law evaluates L and
H at I* once; Gauss–Newton and the ESM-like law rebuild L at every image, and solve a least-squares
problem over every pixel.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np

from ..cli import Parser
from ..scenarios import Scenario
from ..world.renderer import Frame, Renderer
from . import machine_line
from .render import cpu_times, parse_size

TARGET_HZ = 30.0
SCALE_SIZES = ((320, 240), (640, 480), (1280, 960))
SCALE_PIXELS = (10_000, 30_000, 100_000)
SCALE_START = {"initial.translation_cm": [2.0, 1.0, -3.0], "initial.rotation_deg": [1.0, 0.5, 2.0]}
"""The scale table's start, 3.7 cm / 2.3° from the reference: from the Fig. 2 start (66.2 cm / 33.7°) the
estimator's global initialisation diverges at 1280×960 (median residual 22 grey levels)."""


@dataclass
class Stages:
    """Per-step medians (ms) of one run's tracking steps (step 0, the global initialisation, apart)."""

    render: float
    reg: float
    other: float
    loop: float
    loop_p90: float
    render_cpu: float
    """Process CPU time (both threads) of a render; ``loop_cpu`` that of a whole step."""
    loop_cpu: float
    render_two_core: float
    """The render's wall ms estimated for two idle cores (:func:`dvs_core.bench.render.cpu_times`)."""
    rest_cpu: float
    """CPU ms of a step besides the render (registration, control, robot, telemetry), both threads."""
    iterations: float
    init_ms: float
    steps: int
    status: str
    final_mm: float
    final_deg: float
    template_px: int

    @property
    def hz(self) -> float:
        return 1000.0 / self.loop

    @property
    def two_core_range(self) -> tuple[float, float]:
        """A step's wall ms on two idle cores, estimated from CPU times: the render's estimate plus the
        rest's CPU time shared perfectly over both cores, or not at all."""
        return self.render_two_core + self.rest_cpu / 2, self.render_two_core + self.rest_cpu


def scenario(name: str, width: int, height: int, steps: int, extra: dict | None = None) -> Scenario:
    """The scenario ``name`` with its camera and K̂ scaled from 640×480 to ``width`` × ``height``, and
    the ``extra`` dotted-key overrides."""
    from ..scenarios import load_scenario

    base = load_scenario(name)
    scale = width / base.camera.width
    overrides = {
        "camera.width": width,
        "camera.height": height,
        "camera.au": base.camera.au * scale,
        "camera.av": base.camera.av * scale,
        "assumed.au": base.assumed.au * scale,
        "assumed.av": base.assumed.av * scale,
        "stop.max_steps": steps,
    }
    return base.with_overrides({**overrides, **(extra or {})})


class _CpuTimed:
    """A renderer whose ``render`` calls record their process CPU ms and two-idle-cores estimate."""

    def __init__(self, renderer: Renderer) -> None:
        self.renderer = renderer
        self.cpu_ms: list[float] = []
        self.two_core_ms: list[float] = []

    def render(self, *args: Any, **kwargs: Any) -> Frame:  # Renderer.render's
        frame, cpu, two_core = cpu_times(partial(self.renderer.render, *args, **kwargs))
        self.cpu_ms.append(cpu)
        self.two_core_ms.append(two_core)
        return frame


def run(sc: Scenario, *, previous: bool = False) -> Stages:
    """One closed loop of ``sc``; ``previous`` renders its steps with the previous (single-threaded) one."""
    from ..sim import make_simulation
    from .previous import PreviousRenderer

    sim = make_simulation(sc)  # construction compiles/warms the kernels
    timed = _CpuTimed(PreviousRenderer(sim.scene, sim.true_camera) if previous else sim.renderer)
    sim.renderer = timed  # type: ignore[assignment]  # a stand-in: Renderer.render, timed
    step_cpu = []
    while sim.active:
        c0 = time.process_time()
        sim.step()
        step_cpu.append(1e3 * (time.process_time() - c0))
    res = sim.result()
    a = res.arrays
    tracking = slice(1, None)
    if res.steps < 2:
        raise RuntimeError(
            f"{sc.name} at {sc.camera.width}×{sc.camera.height} stopped at step 0: {res.reason}"
        )
    render, reg, loop = (a[k][tracking] for k in ("render_ms", "reg_ms", "loop_ms"))
    return Stages(
        render=float(np.median(render)),
        reg=float(np.median(reg)),
        other=float(np.median(loop - render - reg)),
        loop=float(np.median(loop)),
        loop_p90=float(np.percentile(loop, 90)),
        render_cpu=float(np.median(timed.cpu_ms[tracking])),
        loop_cpu=float(np.median(step_cpu[tracking])),
        render_two_core=float(np.median(timed.two_core_ms[tracking])),
        rest_cpu=float(np.median(np.subtract(step_cpu, timed.cpu_ms)[tracking])),
        iterations=float(np.median(a["reg_iterations"][tracking])),
        init_ms=float(a["loop_ms"][0]),
        steps=res.steps,
        status=res.status,
        final_mm=res.final_translation_mm,
        final_deg=res.final_rotation_deg,
        template_px=int(np.count_nonzero(sim.feature_mask())),
    )


def _compare(args: argparse.Namespace) -> None:
    w, h = args.size
    sc = scenario(args.scenario, w, h, args.steps)
    before = run(sc, previous=True)
    now = run(sc)
    print(
        f"scenario {sc.name} at {w}×{h}, {now.steps} steps, template {now.template_px} px, "
        f"status {before.status} (previous) / {now.status} (now)"
    )
    print(
        f"initialisation step (features + RANSAC + direct refinement): {before.init_ms:.0f} (previous) / "
        f"{now.init_ms:.0f} ms (now)"
    )
    print("| stage (median per step) | previous ms | now ms |")
    print("|---|---|---|")
    rows = (
        ("render", "render"),
        ("registration", "reg"),
        ("control + robot + telemetry", "other"),
        ("loop", "loop"),
        ("loop, 90th percentile", "loop_p90"),
        ("render, CPU time of both threads", "render_cpu"),
        ("loop, CPU time of both threads", "loop_cpu"),
        ("render on two idle cores (estimate from CPU times)", "render_two_core"),
    )
    for label, key in rows:
        print(f"| {label} | {getattr(before, key):.2f} | {getattr(now, key):.2f} |")
    print(f"| registration iterations | {before.iterations:.0f} | {now.iterations:.0f} |")
    print(f"| loop rate (median) | {before.hz:.1f} Hz | {now.hz:.1f} Hz |")
    print(
        f"| final error | {before.final_mm:.3f} mm, {before.final_deg:.4f}° | "
        f"{now.final_mm:.3f} mm, {now.final_deg:.4f}° |"
    )
    for label, s in (("previous", before), ("now", now)):
        lo, hi = s.two_core_range
        print(
            f"{label}: a step on two idle cores, estimated from CPU times: {lo:.1f}–{hi:.1f} ms "
            f"({1000 / hi:.0f}–{1000 / lo:.0f} Hz)"
        )
    verdict = "met" if now.hz >= TARGET_HZ else "not met"
    print(
        f"loop rate now {now.hz:.1f} Hz, target ≥ {TARGET_HZ:.0f} Hz: ratio {now.hz / TARGET_HZ:.2f} "
        f"({verdict}); speed-up vs previous {before.loop / now.loop:.2f}x"
    )


PHOTOMETRIC_LAWS = ("levenberg_marquardt", "gauss_newton", "esm")


def _photometric(args: argparse.Namespace) -> None:
    """A DVS tracking step against a photometric VS step of each law, on the same task and start."""
    w, h = args.size
    sc = scenario(args.scenario, w, h, args.steps, SCALE_START)
    rows = [("DVS (12), registration (32)", run(sc))]
    for law in PHOTOMETRIC_LAWS:
        photometric = sc.with_overrides({"method": "photometric", "photometric.law": law})
        rows.append((f"photometric, {law}", run(photometric)))
    print(f"scenario {sc.name} at {w}×{h} from {SCALE_START}; medians per step after step 0")
    print("| method | pixels compared | render ms | registration / law ms | loop ms | Hz | steps, status |")
    print("|---|---|---|---|---|---|---|")
    for label, s in rows:
        print(
            f"| {label} | {s.template_px} | {s.render:.2f} | {s.reg:.2f} | {s.loop:.2f} | {s.hz:.0f} | "
            f"{s.steps}, {s.status} |"
        )
    dvs = rows[0][1]
    for label, s in rows[1:]:
        print(f"{label}: step / DVS tracking step = {s.loop / dvs.loop:.2f}")


def _scale(args: argparse.Namespace) -> None:
    print("medians per tracking step; wall ms and Hz as measured (real time: ≥ 30 Hz); CPU ms count both")
    print("threads; 'two idle cores' = the step's wall time estimated from CPU times (render estimate + the")
    print("rest's CPU time shared perfectly over both cores, or not at all) and its rate")
    print(
        "| image | template px | render ms | registration ms | loop ms | Hz | real time "
        "| render / loop CPU ms | two idle cores ms (Hz) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    default = _default_fraction(args.scenario)
    for w, h in SCALE_SIZES:
        base = run(scenario(args.scenario, w, h, args.steps, SCALE_START))
        rows = {base.template_px: base}
        for n in SCALE_PIXELS:  # the template's pixel count grows with the square of its fraction
            fraction = default * float(np.sqrt(n / base.template_px))
            if fraction > 1.0:
                print(f"| {w}×{h} | {n // 1000}k: larger than the object | | | | | | | |")
            elif abs(fraction - default) > 0.05:
                extra = {**SCALE_START, "estimator.template_fraction": fraction}
                try:
                    s = run(scenario(args.scenario, w, h, args.steps, extra))
                except RuntimeError as exc:  # the run stopped at its initialisation: say why
                    print(f"| {w}×{h} | {n // 1000}k: {exc} | | | | | | | |")
                    continue
                rows[s.template_px] = s
        for px in sorted(rows):
            _row(w, h, rows[px])
    print(
        f"start: {SCALE_START['initial.translation_cm']} cm, {SCALE_START['initial.rotation_deg']}° from the "
        f"reference pose; {args.steps} steps per run"
    )


def _default_fraction(name: str) -> float:
    from ..scenarios import load_scenario

    return load_scenario(name).estimator.template_fraction


def _row(w: int, h: int, s: Stages) -> None:
    print(
        f"| {w}×{h} | {s.template_px} | {s.render:.1f} | {s.reg:.1f} | {s.loop:.1f} | {s.hz:.1f} | "
        f"{'yes' if s.hz >= TARGET_HZ else 'no'} | {s.render_cpu:.1f} / {s.loop_cpu:.1f} | "
        f"{s.two_core_range[0]:.1f}–{s.two_core_range[1]:.1f} ({1000 / s.two_core_range[1]:.0f}–"
        f"{1000 / s.two_core_range[0]:.0f}) |"
    )


def main(argv: list[str]) -> int:
    p = Parser(prog="dvs bench loop", description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="paper-fig2-saddle")
    p.add_argument("--steps", type=int, default=300, help="steps per run")
    p.add_argument("--size", type=parse_size, default=(320, 240), help="WxH, e.g. 640x480 (default 320x240)")
    p.add_argument("--scale", action="store_true", help="the table of step time vs image size and template")
    p.add_argument(
        "--photometric", action="store_true", help="a DVS step beside a photometric VS step of each law"
    )
    args = p.parse_args(argv)
    if args.steps < 3:
        p.error("--steps must be at least 3")
    print(machine_line())
    print(f"load average (1 min) at the start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    _scale(args) if args.scale else _photometric(args) if args.photometric else _compare(args)
    print(f"load average (1 min) at the end: {os.getloadavg()[0]:.2f}")
    return 0
