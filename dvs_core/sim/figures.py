"""Paper-style figures of a run (the layout of Fig. 2 of Silveira & Malis 2012)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Rectangle

if TYPE_CHECKING:
    from .telemetry import RunResult

PLANNED = "#2ca02c"  # green: planned control-point path
ACTUAL = "#1f77b4"  # blue: actual control-point path
AXES = ("x", "y", "z")


def _image(ax, img: np.ndarray, title: str) -> None:
    if img.ndim == 2:
        ax.imshow(img, cmap="gray", vmin=0, vmax=255)
    else:
        ax.imshow(np.clip(img, 0, 255).astype(np.uint8))
    ax.set_title(title, fontsize=9)
    ax.set_axis_off()


def _paths(ax, result: RunResult) -> None:
    a = result.arrays
    ax.plot(a["cp_planned"][:, 0], a["cp_planned"][:, 1], ".", color=PLANNED, ms=2, label="planned")
    ax.plot(a["cp_actual"][:, 0], a["cp_actual"][:, 1], ".", color=ACTUAL, ms=2, label="actual")


def draw_images(axes, result: RunResult) -> None:
    """(a) reference with the template, (b) initial, (c) final, with the control-point paths."""
    x0, y0, w, h = result.template_box
    _image(axes[0], result.reference, "(a) reference")
    axes[0].add_patch(Rectangle((x0, y0), w, h, fill=False, ec=ACTUAL, lw=1))
    axes[0].plot(*result.control_point, "+", color="red", ms=8)
    _image(axes[1], result.initial, "(b) initial")
    _image(axes[2], result.final, "(c) final")
    for ax in axes[1:]:
        _paths(ax, result)
    axes[1].legend(loc="lower right", fontsize=7, markerscale=4)


def _curves(ax, t: np.ndarray, Y: np.ndarray, title: str, ylabel: str, labels=AXES) -> None:
    for i in range(Y.shape[1]):
        ax.plot(t, Y[:, i], lw=1.2, label=labels[i])
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("time (s)", fontsize=8)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.grid(alpha=0.3)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=7)


def draw_curves(axes, result: RunResult) -> None:
    """(d) translation velocity, (e) rotation velocity, (f) translation error, (g) rotation error."""
    a = result.arrays
    t = a["t"]
    _curves(axes[0], t, a["twist"][:, :3], "(d) translation velocity", "m/s")
    _curves(axes[1], t, np.degrees(a["twist"][:, 3:]), "(e) rotation velocity", "deg/s")
    _curves(axes[2], t, a["t_err"] * 100.0, "(f) translation error", "cm")
    _curves(axes[3], t, np.degrees(a["r_err"]), "(g) rotation error (θu)", "deg")


def paper_figure(result: RunResult, path: str | Path | None = None):
    """Three images on top, four curves below; returns the Figure."""
    fig = plt.figure(figsize=(12, 7.2), dpi=100)
    gs = fig.add_gridspec(2, 12, height_ratios=[1.0, 0.9], hspace=0.35, wspace=1.2)
    img_axes = [fig.add_subplot(gs[0, 4 * i : 4 * i + 4]) for i in range(3)]
    curve_axes = [fig.add_subplot(gs[1, 3 * i : 3 * i + 3]) for i in range(4)]
    draw_images(img_axes, result)
    draw_curves(curve_axes, result)
    s = result.summary()
    fig.suptitle(
        f"{s['scenario']}: {s['status']} after {s['steps']} steps — final error "
        f"{s['final_translation_mm']:.3f} mm, {s['final_rotation_deg']:.4f}°",
        fontsize=10,
    )
    if path is not None:
        fig.savefig(path, bbox_inches="tight")
    return fig


def error_figure(result: RunResult, path: str | Path | None = None):
    """Control error ε, its norm (log scale) and the RMS grey-level error (Fig. 3 (f)–(g) style)."""
    a = result.arrays
    t = a["t"]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.2), dpi=100)
    labels = ("εv_x", "εv_y", "εv_z", "εω_x", "εω_y", "εω_z")
    _curves(axes[0], t, a["eps"], "control error ε (12)", "", labels=labels)
    axes[1].semilogy(t, np.linalg.norm(a["eps"][:, :3], axis=1), label="‖ε_v‖")
    axes[1].semilogy(t, np.linalg.norm(a["eps"][:, 3:], axis=1), label="‖ε_ω‖")
    axes[1].set_title("norm of the control error", fontsize=9)
    axes[1].legend(fontsize=7)
    axes[1].grid(alpha=0.3)
    axes[2].plot(t, a["rms"])
    axes[2].set_title("RMS grey-level error", fontsize=9)
    axes[2].grid(alpha=0.3)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, bbox_inches="tight")
    return fig


def save_figures(result: RunResult, out: Path) -> list[Path]:
    paths = [out / "figure.png", out / "errors.png"]
    for make, p in zip((paper_figure, error_figure), paths, strict=True):
        plt.close(make(result, p))
    return paths
