"""The run figures a student reads: the title names the overrides and the control error, no axis
label overlaps any tick label, the units are the browser view's (mm, deg, m/s, deg/s).  They are
made without pyplot: importing the figure modules neither loads pyplot nor chooses a backend."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from dvs_core.scenarios import load_scenario
from dvs_core.sim import Simulation
from dvs_core.sim.figures import error_figure, paper_figure
from dvs_core.sim.overrides import overrides_of

SMALL = {"camera.width": 320, "camera.height": 240, "camera.au": 250.0, "camera.av": 250.0}
SET = {**SMALL, "stop.max_steps": 12, "control.error": "plane", "control.lam": 5.0}


@pytest.fixture(scope="module")
def result():
    return Simulation(load_scenario("plane").with_overrides(SET)).run()


def test_overrides_are_the_keys_that_differ_from_the_shipped_file(result):
    assert overrides_of(result.scenario) == SET
    assert overrides_of(load_scenario("plane").model_dump(mode="json")) == {}
    assert overrides_of({"name": "not-shipped", "control": {"lam": 1.0}}) == {}


def _overlaps(fig) -> list[tuple[str, str]]:
    """(label, what it covers): an axis label or title whose drawn box intersects a tick label or
    another axes' plot area, over every pair of axes."""
    canvas = FigureCanvasAgg(fig)  # a renderer to measure the drawn boxes with
    canvas.draw()
    r = canvas.get_renderer()
    labels, others = [], []
    for i, ax in enumerate(fig.axes):
        for lab in (ax.xaxis.label, ax.yaxis.label, ax.title):
            if lab.get_text():
                labels.append((i, lab.get_text(), lab.get_window_extent(r)))
        for t in ax.get_xticklabels() + ax.get_yticklabels():
            if t.get_text() and t.get_visible():
                others.append((None, f"tick {t.get_text()}", t.get_window_extent(r)))
        others.append((i, f"axes {ax.get_title()}", ax.get_window_extent(r)))
    return [(a, b) for i, a, ba in labels for j, b, bb in others if j != i and ba.overlaps(bb)]


def test_paper_figure_title_labels_and_units(result):
    fig = paper_figure(result)
    title = fig._suptitle.get_text()
    assert "plane (9)-(10)" in title
    for key, value in SET.items():
        assert f"{key}={value}" in title
    assert _overlaps(fig) == []
    units = {ax.get_title(): ax.get_ylabel() for ax in fig.axes if ax.get_ylabel()}
    assert units == {
        "(d) translation velocity v": "m/s",
        "(e) rotation velocity ω": "deg/s",
        "(f) translation error t": "mm",
        "(g) rotation error θu": "deg",
    }
    t_curve = next(ax for ax in fig.axes if ax.get_ylabel() == "mm").lines[0].get_ydata()
    np.testing.assert_allclose(t_curve, 1000.0 * result.arrays["t_err"][:, 0])  # mm, not cm


def test_error_figure_names_the_error_and_does_not_overlap(result):
    fig = error_figure(result)
    assert fig.axes[0].get_title() == "control error ε, plane (9)-(10)"
    assert "control.lam=5.0" in fig._suptitle.get_text()
    assert _overlaps(fig) == []


def test_the_figures_need_no_pyplot_and_choose_no_backend(result, tmp_path):
    code = (
        "import sys, matplotlib\n"
        "import dvs_core.sim.figures, dvs_core.sim.compare, dvs_core.cli.compare, app.run_figures\n"
        "print('matplotlib.pyplot' in sys.modules, matplotlib.rcParams._get_backend_or_none())\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}  # a backend chosen by nobody
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.stdout.split() == ["False", "None"], out
    paths = [tmp_path / "figure.png", tmp_path / "errors.png"]
    for make, path in zip((paper_figure, error_figure), paths, strict=True):
        make(result, path)
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 20_000
