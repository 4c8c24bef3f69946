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

import os
import re
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from itertools import pairwise
from typing import Any

import numpy as np

from ..scenarios import Scenario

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


def run_one(
    scenario: dict,
    overrides: dict,
    sample: int,
    variant: str,
    variants: dict[str, dict[str, Any]] | None = None,
) -> Outcome:
    """One run (executed in a worker process) of ``variant``, a name of ``variants`` (default
    :data:`VARIANTS`)."""
    from . import make_simulation

    table = VARIANTS if variants is None else variants
    sc = Scenario.model_validate(scenario).with_overrides({**overrides, **table[variant]})
    try:
        res = make_simulation(sc).run()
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
) -> Iterator[tuple[dict[str, Any], dict[str, Any], int, str]]:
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


START_BINS: dict[str, tuple[float, ...]] = {
    "focal α̂/α (axis furthest from ×1)": (0.8, 1.25),
    "distance (m)": (0.45, 0.6),
    "angle (°)": (23.0, 32.0),
}
"""Edges of the bins of :func:`success_by_start`, inside the ranges of :func:`sample_random_start`."""


def _start_measures(start: dict[str, Any], true_focal: tuple[float, float]) -> dict[str, float]:
    """A start's focal error (α̂/α of the axis whose log-ratio is largest), distance and angle."""
    ratios = [start["assumed.au"] / true_focal[0], start["assumed.av"] / true_focal[1]]
    keys = list(START_BINS)
    return {
        keys[0]: max(ratios, key=lambda x: abs(np.log(x))),
        keys[1]: float(np.linalg.norm(start["initial.translation_cm"])) / 100.0,
        keys[2]: float(np.linalg.norm(start["initial.rotation_deg"])),
    }


def success_by_start(
    outcomes: list[Outcome], true_focal: tuple[float, float]
) -> list[tuple[str, str, int, int]]:
    """(measure, bin, runs, successes) of the runs with a start, binned by :data:`START_BINS`."""
    rows = []
    measured = [(o, _start_measures(o.start, true_focal)) for o in outcomes if o.start]
    for key, edges in START_BINS.items():
        labels = [f"< {edges[0]:g}", *(f"{a:g}–{b:g}" for a, b in pairwise(edges))]
        labels.append(f"≥ {edges[-1]:g}")
        for i, label in enumerate(labels):
            inside = [o for o, m in measured if int(np.searchsorted(edges, m[key], side="right")) == i]
            rows.append((key, label, len(inside), sum(o.success for o in inside)))
    return rows


def format_by_start(rows: list[tuple[str, str, int, int]]) -> str:
    lines = ["| start | bin | runs | success |", "|---|---|---|---|"]
    for key, label, n, ok in rows:
        lines.append(
            f"| {key} | {label} | {n} | {ok / n:.0%} ({ok}) |" if n else f"| {key} | {label} | 0 | - |"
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
    return run_jobs(todo, workers=workers, dask_address=dask_address, progress=progress)


def run_jobs(
    todo: list[tuple[Any, ...]],
    *,
    workers: int | None = None,
    dask_address: str | None = None,
    progress: Callable[[Outcome], None] | None = None,
) -> list[Outcome]:
    """:func:`run_one` of every job (its arguments), in job order, on a process pool of ``workers``
    or on the Dask cluster at ``dask_address``; ``progress(outcome)`` as each one finishes."""
    if dask_address:
        from distributed import Client
        from distributed import as_completed as dask_completed

        with Client(dask_address) as client:
            futures = [client.submit(run_one, *job, pure=False) for job in todo]
            if progress is not None:
                for done in dask_completed(futures):
                    progress(done.result())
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
