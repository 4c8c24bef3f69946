"""A real headless Chromium shows the live charts drawing while a run goes, in the flows a user takes:
the page opened at step 0 then Start, then Reset and Start again, then a scenario switch and Start.

"Drawn" is read from the page itself: each of the view's uPlot charts (viser's E2E registry
``window.__viserTestpoints.uplots``) holds the run's samples, its x scale has a finite, non-empty
range, and its canvas has pixels of its series' colours across most of the plotting area's width —
a line, not the single placeholder point of a cleared chart nor axes alone.  (A chart that received
zero-length data once keeps all later samples with its x scale unset and draws no line: the samples
alone do not tell.)
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import Any

import pytest

from app.browser import Browser, available

if available() is None:
    pytest.skip(
        "CHROMIUM IS NOT INSTALLED: the browser test did not run (apt-get install chromium; .ci/run does)",
        allow_module_level=True,
    )

STEPS = 20  # the run is watched once it has this many steps
COVERED = 0.5  # a drawn line has series-coloured pixels in at least this fraction of the columns
TOLERANCE = 60  # max per-channel difference of a pixel to a series colour (anti-aliasing)

CHARTS = """((uuids) => JSON.stringify(uuids.map(uuid => {
  const entry = (window.__viserTestpoints?.uplots ?? {})[uuid];
  if (!entry) return {uuid, missing: true};
  const u = entry.chart, x = u.scales.x, n = u.data[0].length;
  const colours = u.series.slice(1).map((s, i) => {
    const c = typeof s.stroke === 'function' ? s.stroke(u, i + 1) : s.stroke;
    return [1, 3, 5].map(j => parseInt(c.slice(j, j + 2), 16));
  });
  const {left, top, width, height} = u.bbox;  // the plotting area, canvas pixels
  let covered = 0;
  if (width > 0 && height > 0) {
    const px = u.ctx.getImageData(left, top, width, height).data;
    for (let col = 0; col < width; col++) {
      let hit = false;
      for (let row = 0; row < height && !hit; row++) {
        const o = 4 * (row * width + col);
        hit = px[o + 3] > 0 && colours.some(c =>
          Math.abs(px[o] - c[0]) <= %(tol)d && Math.abs(px[o + 1] - c[1]) <= %(tol)d
          && Math.abs(px[o + 2] - c[2]) <= %(tol)d);
      }
      covered += hit;
    }
  }
  return {uuid, n, xmin: x.min, xmax: x.max,
          covered: width > 0 ? covered / width : 0};
})))(%(uuids)s)"""


def _uuids(demo) -> list[str]:
    return [chart._impl.uuid for chart in demo.viewer.charts]  # viser's id of each chart's component


def _charts(b: Browser, uuids: list[str]) -> list[dict[str, Any]]:
    return json.loads(b.evaluate(CHARTS % {"tol": TOLERANCE, "uuids": json.dumps(uuids)}))


def _drawn(chart: dict[str, Any]) -> bool:
    lo, hi = chart.get("xmin"), chart.get("xmax")
    finite = isinstance(lo, (int, float)) and isinstance(hi, (int, float)) and hi > lo
    return chart.get("n", 0) >= STEPS and finite and chart["covered"] >= COVERED


def _wait_charts(b: Browser, uuids: list[str], ok: Callable[[dict[str, Any]], bool], what: str) -> None:
    """Poll the page until every chart satisfies ``ok`` (AssertionError with their last state if not)."""
    deadline = time.monotonic() + 60.0
    while True:
        charts = _charts(b, uuids)
        if all(ok(c) for c in charts):
            return
        assert time.monotonic() < deadline, f"charts not {what}: {charts}"
        time.sleep(0.25)


def _run_and_check(api, demo, b: Browser, uuids: list[str]) -> None:
    """From step 0: the page shows the cleared charts; Start; after STEPS steps every chart draws."""
    eng = demo.engine
    run = eng.snapshot.run
    _wait_charts(b, uuids, lambda c: not c.get("missing") and c["n"] <= 1, "cleared")
    assert api.post("/run/start").status_code == 200
    eng.wait(lambda s: s.run == run and s.k >= STEPS, timeout=180)
    _wait_charts(b, uuids, _drawn, "drawn")
    assert eng.snapshot.run == run and eng.snapshot.phase == "running"  # the run went on meanwhile
    api.post("/run/pause")


def test_the_charts_draw_after_start_reset_and_a_scenario_switch(api, demo, lasting):
    """A run that lasts (no convergence, no budget, 20 steps/s), watched in a 1400×900 page."""
    uuids = _uuids(demo)
    with Browser(width=1400, height=900, timeout=60) as b:
        b.open(demo.viewer_url)
        b.wait_for(
            "document.body.innerText.includes('plane ·') && document.body.innerText.includes('step 0')"
        )
        _run_and_check(api, demo, b, uuids)  # the page opened at step 0, then Start

        assert api.post("/run/reset").status_code == 200
        _run_and_check(api, demo, b, uuids)  # Reset, then Start

        switched = api.put("/scenario", json={"name": "paper-fig2-saddle", "overrides": lasting})
        assert switched.status_code == 200, switched.text
        b.wait_for("document.body.innerText.includes('paper-fig2-saddle ·')")
        _run_and_check(api, demo, b, uuids)  # another scenario, then Start
