"""Headless Chromium on the real view: the 3-D legend, the scenario's description and the true K are
on the page, a control's hint shows on hover naming its equation, and the pose-error and RMS charts
are uPlot charts on a log scale."""

from __future__ import annotations

import json

import pytest

from app.browser import Browser, available
from app.controls import SCENARIO_HINT
from app.lessons_gui import HINTS
from app.settings import DOCS

if available() is None:
    pytest.skip(
        "CHROMIUM IS NOT INSTALLED: the browser tests did not run (apt-get install chromium; .ci/run does)",
        allow_module_level=True,
    )

TOOLTIP = "[...document.querySelectorAll('[role=tooltip]')].map(e => e.innerText).join('|')"
LOG_SCALES = """JSON.stringify(Object.values(window.__viserTestpoints.uplots).map(u => [
  u.chart.series.map(s => s.label).join(','),
  Object.entries(u.chart.scales).filter(([, s]) => s.distr === 3).map(([k]) => k).sort().join(',')]))"""


def _hover_hint(b: Browser, element_js: str) -> str:
    """The text of the hint's tooltip once the mouse is on the element (viser: 0.5 s delay)."""
    b.send("Input.dispatchMouseEvent", type="mouseMoved", x=1, y=1)
    b.wait_for(f"({TOOLTIP}) === ''", timeout=10)  # the last tooltip has closed
    b.hover(element_js)
    return b.wait_for(TOOLTIP, timeout=10)


def _input_of(label: str) -> str:
    """JS: the input a viser label names (``<label for=uuid>`` → ``#uuid``)."""
    return (
        "document.getElementById([...document.querySelectorAll('label')]"
        f".find(l => l.innerText.trim() === '{label}').htmlFor)"
    )


def test_legend_description_true_k_hints_and_log_charts_in_the_page(api, demo):
    sc = demo.engine.snapshot.scenario
    with Browser(timeout=90) as b:
        b.open(demo.viewer_url)
        b.wait_for("document.body.innerText.includes('plane ·')")
        legend = b.wait_for(
            "document.querySelector('.dvs-legend') && document.querySelector('.dvs-legend').innerText"
        )
        for item in ("reference camera c*", "current camera c", "camera trajectory", "p*"):
            assert item in legend
        assert sc.description.strip() in b.evaluate("document.body.innerText")

        hint = _hover_hint(b, _input_of("Scenario"))  # the scenario chooser
        assert SCENARIO_HINT in hint and "(11)" in hint

        charts = dict(json.loads(b.wait_for(LOG_SCALES)))
        assert charts["t (s, simulated),|t| mm,|θu| deg"] == "deg,mm"  # both axes of the pose error
        assert charts["t (s, simulated),RMS grey levels"] == "y"
        assert charts["t (s, simulated),ωx deg/s,ωy deg/s,ωz deg/s"] == ""  # linear

        b.select_tab("Settings")
        text = b.wait_for("document.body.innerText.includes('true K') && document.body.innerText")
        assert "true K (ground truth" in text and "αu 250 · αv 250" in text
        hint = _hover_hint(b, _input_of("γ"))
        assert hint == f"{DOCS['gamma']} Allowed: [0, 1000]." and "(28)" in hint  # and its interval

        b.select_tab("Lessons")  # a button's hint too (the comparison's)
        button = "[...document.querySelectorAll('button')].find(e => e.innerText.includes('with the live'))"
        assert _hover_hint(b, button) == HINTS["compare"]
