"""Paper-style figures of a run (the layout of Fig. 2 of Silveira & Malis 2012).

Units are the browser view's (app/viewer.py): translation errors in mm, rotations and θu in degrees,
v in m/s and ω in deg/s.  The title names the run's scenario, the overrides of its shipped file
(:func:`dvs_core.sim.overrides.overrides_of`) and the control error with its equations; the layout
is matplotlib's constrained one, so axis labels never overlap a neighbour's ticks.

Figures are made with matplotlib's ``Figure`` API, without pyplot: no backend is chosen at import,
no global figure list holds them, and a server's threads may each draw their own (what matplotlib
advises for web servers).  A figure is freed as any object is.
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from ..control.errors import CONTROL_ERRORS
from .overrides import overrides_of

if TYPE_CHECKING:
    from .telemetry import RunResult

PLANNED = "#2ca02c"  # green: planned control-point path
ACTUAL = "#1f77b4"  # blue: actual control-point path
AXES = ("x", "y", "z")
UNITS = {"t": "mm", "theta_u": "deg", "v": "m/s", "w": "deg/s"}  # the GUI's (app/viewer.py)
TITLE_WIDTH = 150  # characters per title line


def error_label(scenario: dict[str, Any]) -> str:
    """The control error of a scenario with its equations, e.g. 'nonmetric (12)-(15)'."""
    key = scenario.get("control", {}).get("error", "nonmetric")
    return f"{key} {CONTROL_ERRORS[key].equations}"


def figure_title(result: RunResult) -> str:
    """'<scenario>: <outcome> — final error …' then the control error and the overrides, wrapped."""
    s = result.summary()
    head = (
        f"{s['scenario']}: {s['status']} after {s['steps']} steps — final error "
        f"{s['final_translation_mm']:.3f} mm, {s['final_rotation_deg']:.4f}°"
    )
    sets = ", ".join(f"{k}={v}" for k, v in overrides_of(result.scenario).items()) or "none"
    body = f"control error {error_label(result.scenario)} · overrides: {sets}"
    return "\n".join([head, *textwrap.wrap(body, TITLE_WIDTH)])


def _image(ax: Axes, img: np.ndarray, title: str) -> None:
    if img.ndim == 2:
        ax.imshow(img, cmap="gray", vmin=0, vmax=255)
    else:
        ax.imshow(np.clip(img, 0, 255).astype(np.uint8))
    ax.set_title(title, fontsize=9)
    ax.set_axis_off()


def _paths(ax: Axes, result: RunResult) -> None:
    a = result.arrays
    ax.plot(a["cp_planned"][:, 0], a["cp_planned"][:, 1], ".", color=PLANNED, ms=2, label="planned")
    ax.plot(a["cp_actual"][:, 0], a["cp_actual"][:, 1], ".", color=ACTUAL, ms=2, label="actual")


def draw_images(axes: Sequence[Axes] | np.ndarray, result: RunResult) -> None:
    """(a) reference with the template and p*, (b) initial, (c) final, with the control-point paths."""
    x0, y0, w, h = result.template_box
    _image(axes[0], result.reference, "(a) reference I*, template, p*")
    axes[0].add_patch(Rectangle((x0, y0), w, h, fill=False, ec=ACTUAL, lw=1))
    axes[0].plot(*result.control_point, "+", color="red", ms=8)
    _image(axes[1], result.initial, "(b) initial")
    _image(axes[2], result.final, "(c) final")
    for ax in axes[1:]:
        _paths(ax, result)
    axes[1].legend(loc="lower right", fontsize=7, markerscale=4)


def _curves(
    ax: Axes, t: np.ndarray, Y: np.ndarray, title: str, ylabel: str, labels: Sequence[str] = AXES
) -> None:
    for i in range(Y.shape[1]):
        ax.plot(t, Y[:, i], lw=1.2, label=labels[i])
    _style(ax, title, ylabel)
    ax.legend(fontsize=7)


def _style(ax: Axes, title: str, ylabel: str) -> None:
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("time (s)", fontsize=8)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.grid(alpha=0.3, which="both")
    ax.tick_params(labelsize=7, which="both")


def draw_curves(axes: Sequence[Axes] | np.ndarray, result: RunResult) -> None:
    """(d) translation velocity, (e) rotation velocity, (f) translation error, (g) rotation error."""
    a = result.arrays
    t = a["t"]
    _curves(axes[0], t, a["twist"][:, :3], "(d) translation velocity v", UNITS["v"])
    _curves(axes[1], t, np.degrees(a["twist"][:, 3:]), "(e) rotation velocity ω", UNITS["w"])
    _curves(axes[2], t, a["t_err"] * 1000.0, "(f) translation error t", UNITS["t"])
    _curves(axes[3], t, np.degrees(a["r_err"]), "(g) rotation error θu", UNITS["theta_u"])


def paper_figure(result: RunResult, path: str | Path | None = None) -> Figure:
    """Three images on top, four curves below; returns the Figure."""
    fig = Figure(figsize=(12, 7.4), dpi=100, layout="constrained")
    top, bottom = fig.subfigures(2, 1, squeeze=False, height_ratios=[1.0, 0.9])[:, 0]
    draw_images(top.subplots(1, 3), result)
    draw_curves(bottom.subplots(1, 4), result)
    fig.suptitle(figure_title(result), fontsize=9)
    if path is not None:
        fig.savefig(path, bbox_inches="tight")
    return fig


def error_figure(result: RunResult, path: str | Path | None = None) -> Figure:
    """The control error ε of the run's law ((12), (16), (9) or (4)), its norms (log scale) and the RMS
    grey-level error of the registration (32) (Fig. 3 (f)–(g) style)."""
    a = result.arrays
    t = a["t"]
    fig = Figure(figsize=(12, 3.6), dpi=100, layout="constrained")
    axes = fig.subplots(1, 3)
    labels = ("εv_x", "εv_y", "εv_z", "εω_x", "εω_y", "εω_z")
    error = error_label(result.scenario)
    _curves(axes[0], t, a["eps"], f"control error ε, {error}", "", labels=labels)
    axes[1].semilogy(t, np.linalg.norm(a["eps"][:, :3], axis=1), label="‖ε_v‖")
    axes[1].semilogy(t, np.linalg.norm(a["eps"][:, 3:], axis=1), label="‖ε_ω‖")
    _style(axes[1], "norms of the control error (log)", "")
    axes[1].legend(fontsize=7)
    axes[2].plot(t, a["rms"])
    _style(axes[2], "RMS grey-level error (32)", "grey levels")
    fig.suptitle(figure_title(result), fontsize=9)
    if path is not None:
        fig.savefig(path, bbox_inches="tight")
    return fig


def save_figures(result: RunResult, out: Path) -> list[Path]:
    paths = [out / "figure.png", out / "errors.png"]
    for make, p in zip((paper_figure, error_figure), paths, strict=True):
        make(result, p)
    return paths
