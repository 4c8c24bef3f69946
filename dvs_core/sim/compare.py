"""Side-by-side runs: two to four variants of one task, the same start, one setting different.

A :class:`ComparisonSpec` names the variants and their dotted-key overrides of a base scenario (the
same keys as ``Scenario.with_overrides``); the initial displacement T_c*c (``initial.*``) may not
differ, so every variant starts from the same pose.  :func:`run_comparison` runs them headless and
returns a :class:`Comparison`, which draws ONE figure with all variants (camera trajectories,
control-point paths on the initial image, pose-error and control-error curves, a legend naming each
variant) and writes ONE CSV (one row per variant and step).

>>> plane = Variant(name="(9)", overrides={"control.error": "plane"})
>>> spec = ComparisonSpec(variants=[Variant(name="(12)"), plane])
>>> cmp = run_comparison(load_scenario("paper-fig2-saddle"), spec)
>>> cmp.figure("compare.png"); cmp.write_csv("compare.csv")
"""

from __future__ import annotations

import csv
import io
import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d import Axes3D
from pydantic import BaseModel, ConfigDict, Field, field_validator

from ..scenarios import Scenario
from . import make_simulation
from .figures import UNITS, _image
from .telemetry import RunResult, columns

MAX_VARIANTS = 4
VARIANT_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd")  # one per variant, GUI and figures
COLOUR_NAMES = ("blue", "red", "green", "purple")
FIXED_PREFIXES = ("initial.",)  # the start pose T_c*c is common to all variants


class VariantError(ValueError):
    """A variant's overrides do not make a valid scenario (``cause`` is the validation error)."""

    def __init__(self, variant: str, cause: ValueError) -> None:
        super().__init__(f"variant {variant!r}: {cause}")
        self.variant, self.cause = variant, cause


class Variant(BaseModel):
    """One variant: a name for the legend and the overrides that make it differ from the base."""

    model_config = ConfigDict(extra="forbid")

    name: str = Field(min_length=1, max_length=40, description="shown in legends, e.g. 'K̂ +80 %'")
    overrides: dict[str, Any] = Field(
        default={}, description="dotted scenario keys, e.g. {'control.error': 'plane'}"
    )

    @field_validator("overrides")
    @classmethod
    def _same_start(cls, overrides: dict[str, Any]) -> dict[str, Any]:
        for key in overrides:
            if key.startswith(FIXED_PREFIXES):
                raise ValueError(f"{key}: every variant starts from the same pose; set it for all instead")
        return overrides


def distinct_names(variants: list[Variant]) -> list[Variant]:
    """The variants, if their names differ (ValueError otherwise)."""
    names = [v.name for v in variants]
    if len(set(names)) != len(names):
        raise ValueError(f"variant names must differ, got {names}")
    return variants


class ComparisonSpec(BaseModel):
    """Two to four variants with distinct names."""

    model_config = ConfigDict(extra="forbid")

    variants: list[Variant] = Field(min_length=2, max_length=MAX_VARIANTS)

    _distinct = field_validator("variants")(lambda variants: distinct_names(variants))

    @property
    def names(self) -> list[str]:
        return [v.name for v in self.variants]

    @property
    def differs(self) -> list[str]:
        """The keys some variant overrides (what the comparison is about), in order of appearance."""
        return list(dict.fromkeys(k for v in self.variants for k in v.overrides))

    def scenarios(self, base: Scenario, *, context: dict[str, Any] | None = None) -> list[Scenario]:
        """The validated scenario of each variant; a bad override raises :class:`VariantError`.

        ``context``: the validation context of :meth:`Scenario.with_overrides` (e.g. ``served()`` for
        variants asked for over the network)."""
        out = []
        for v in self.variants:
            try:
                sc = base.with_overrides(v.overrides, context=context)
            except ValueError as exc:
                raise VariantError(v.name, exc) from exc
            out.append(sc.model_copy(update={"name": base.name}))
        return out


@dataclass
class Comparison:
    """The results of the variants of one task, in the order of the spec."""

    names: list[str]
    results: list[RunResult]
    differs: list[str]  # the keys some variant overrides: what the comparison is about

    def summary(self) -> list[dict[str, Any]]:
        return [{"variant": n, **r.summary()} for n, r in zip(self.names, self.results, strict=True)]

    def csv_text(self) -> str:
        """One row per variant and step: variant, k, then the telemetry columns."""
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(["variant", "k", *columns()])
        for name, r in zip(self.names, self.results, strict=True):
            if not r.steps:
                continue
            M = np.column_stack([a.reshape(r.steps, -1) for a in r.arrays.values()])
            w.writerows([name, k, *row] for k, row in enumerate(np.round(M, 9).tolist()))
        return buf.getvalue()

    def write_csv(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_text(self.csv_text())
        return path

    def figure(self, path: str | Path | None = None) -> Figure:
        """All variants in one figure; returns the matplotlib Figure (saved to ``path`` if given)."""
        return comparison_figure(self, path)


def run_comparison(
    base: Scenario,
    spec: ComparisonSpec,
    *,
    progress: Callable[[str, int], None] | None = None,
) -> Comparison:
    """Run every variant of ``base`` to its end, one after the other; ``progress(name, k)`` per step."""
    results = []
    for name, sc in zip(spec.names, spec.scenarios(base), strict=True):
        sim = make_simulation(sc)
        while sim.active:
            sim.step()
            if progress is not None:
                progress(name, sim.k)
        results.append(sim.result())
    return Comparison(spec.names, results, spec.differs)


def _run_to_end(scenario_json: str) -> RunResult:
    """One run to its end (in a worker process: the scenario travels as its JSON)."""
    return make_simulation(Scenario.model_validate_json(scenario_json)).run()


def run_scenarios(scenarios: list[Scenario], *, workers: int | None = None) -> list[RunResult]:
    """Each scenario run to its end, in order; a scenario listed twice is run once.  The runs go to
    ``workers`` processes (default: one per core), started fresh rather than forked, so that a
    caller's threads (a server's, a test session's) cannot leave a lock held in a worker."""
    keys = [sc.model_dump_json() for sc in scenarios]
    distinct = list(dict.fromkeys(keys))
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        max_workers=min(workers or os.cpu_count() or 1, len(distinct)), mp_context=context
    ) as pool:
        done = dict(zip(distinct, pool.map(_run_to_end, distinct), strict=True))
    return [done[k] for k in keys]


# ---------------------------------------------------------------------- the figure
def log_drawable(y: np.ndarray) -> np.ndarray:
    """Values for a log axis: zeros and NaN are not drawn (the figure's and the view's curves)."""
    return np.where(np.isfinite(y) & (y > 0), y, np.nan)


def _trajectories(ax: Axes3D, cmp: Comparison) -> None:
    """Camera centres in the reference camera frame c* (mm, the GUI's unit): the translation of T_c*c."""
    for i, (name, r) in enumerate(zip(cmp.names, cmp.results, strict=True)):
        t = r.arrays["t_err"] * 1000.0
        ax.plot(t[:, 0], t[:, 2], t[:, 1], color=VARIANT_COLOURS[i], lw=1.5, label=name)
        ax.scatter(*t[-1, [0, 2, 1]], color=VARIANT_COLOURS[i], s=12)
    start = cmp.results[0].arrays["t_err"][0] * 1000.0
    ax.scatter(*start[[0, 2, 1]], color="k", marker="o", s=20, label="start")
    ax.scatter(0, 0, 0, color="k", marker="*", s=60, label="reference c*")
    ax.set_xlabel(f"x ({UNITS['t']})", fontsize=8)
    ax.set_ylabel(f"z ({UNITS['t']})", fontsize=8)
    ax.set_zlabel(f"y ({UNITS['t']})", fontsize=8)
    ax.invert_zaxis()  # y points down in camera frames
    ax.tick_params(labelsize=7)
    ax.set_title("(a) camera trajectories in c*", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")


def _image_paths(ax: Axes, cmp: Comparison) -> None:
    """Actual (solid) and planned (dotted) control-point paths of every variant on the initial image."""
    _image(ax, cmp.results[0].initial, "(b) control-point paths: solid actual, dotted planned; + p*")
    for i, r in enumerate(cmp.results):
        a = r.arrays
        ax.plot(a["cp_actual"][:, 0], a["cp_actual"][:, 1], "-", color=VARIANT_COLOURS[i], lw=1.2)
        ax.plot(a["cp_planned"][:, 0], a["cp_planned"][:, 1], ":", color=VARIANT_COLOURS[i], lw=1.0)
    ax.plot(*cmp.results[0].control_point, "+", color="yellow", ms=9)


def _curve(
    ax: Axes,
    cmp: Comparison,
    values: Callable[[RunResult], np.ndarray],
    title: str,
    ylabel: str,
    *,
    log: bool = True,
) -> None:
    for i, (name, r) in enumerate(zip(cmp.names, cmp.results, strict=True)):
        y = log_drawable(values(r)) if log else values(r)
        ax.plot(r.arrays["t"], y, color=VARIANT_COLOURS[i], lw=1.2, label=name)
    if log:
        ax.set_yscale("log")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("time (s)", fontsize=8)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.grid(alpha=0.3, which="both")
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=7)


def comparison_figure(cmp: Comparison, path: str | Path | None = None) -> Figure:
    """(a) trajectories, (b) control-point paths; (c) |t| mm, (d) |θu| deg, (e) ‖ε‖ of the chosen
    error, (f) RMS grey-level error — every panel with all variants, each in its own colour."""
    fig = Figure(figsize=(12, 7.6), dpi=100)  # the Figure API: no pyplot state (dvs_core.sim.figures)
    gs = fig.add_gridspec(2, 4, height_ratios=[1.15, 0.85], hspace=0.38, wspace=0.42)
    ax3d = fig.add_subplot(gs[0, 0:2], projection="3d")
    assert isinstance(ax3d, Axes3D)
    _trajectories(ax3d, cmp)
    _image_paths(fig.add_subplot(gs[0, 2:4]), cmp)
    curves = [fig.add_subplot(gs[1, i]) for i in range(4)]
    _curve(curves[0], cmp, lambda r: r.arrays["t_err_norm"] * 1000.0, "(c) translation error", "mm")
    _curve(curves[1], cmp, lambda r: r.arrays["r_err_deg"], "(d) rotation error |θu|", "deg")
    _curve(curves[2], cmp, lambda r: np.linalg.norm(r.arrays["eps"], axis=1), "(e) ‖ε‖ (control error)", "")
    _curve(curves[3], cmp, lambda r: r.arrays["rms"], "(f) RMS grey-level error", "grey levels", log=False)
    lines = [
        f"{n}: {r.status}, {r.steps} steps, {r.final_translation_mm:.2f} mm / {r.final_rotation_deg:.3f}°"
        for n, r in zip(cmp.names, cmp.results, strict=True)
    ]
    head = f"{cmp.results[0].scenario.get('name')}: variants differ in {', '.join(cmp.differs) or 'nothing'}"
    fig.suptitle(head + "\n" + " · ".join(lines), fontsize=9)
    if path is not None:
        fig.savefig(path, bbox_inches="tight")
    return fig
