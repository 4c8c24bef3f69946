"""Headless Chromium: a lesson runs through its steps, a comparison shows two trajectories and a chart
legend with two variants, and /docs renders from local assets only (no network needed).

The lesson test clicks the page's own Lessons tab and Next / Back / Restart buttons (real mouse events over
DevTools); the screenshot is kept as artifacts/lesson.png.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from app.browser import Browser, available
from app.lessons_gui import COMPARISON_CHARTS, LessonsTab

if available() is None:
    pytest.skip(
        "CHROMIUM IS NOT INSTALLED: the browser tests did not run (apt-get install chromium; .ci/run does)",
        allow_module_level=True,
    )

LESSON = "04-path-planning"  # steps: reset, compare (planned / proportional), set proportional, set planned
VARIANTS = ("planned (24)/(26)", "proportional (20)")


def next_step(b: Browser, tab: LessonsTab, index: int) -> None:
    """Click "Next" until the lesson (server side) is at step ``index`` (0-based): a click that lands
    while the panel is still laying out misses the button, and the lesson stays where it was."""
    deadline = time.monotonic() + 60
    while tab.index < index:
        assert time.monotonic() < deadline, f"the lesson did not reach step {index + 1}"
        b.click_text("button", "Next")
        t_click = time.monotonic()
        while tab.index < index and time.monotonic() < t_click + 10:
            time.sleep(0.2)
    assert tab.index == index
    b.wait_for(f"document.body.innerText.includes('step {index + 1} of 4')", timeout=180)


def test_docs_render_from_local_assets(demo):
    with Browser(timeout=180) as b:
        b.open(demo.api_url + "/docs")
        b.wait_for("document.querySelectorAll('.swagger-ui .opblock').length > 10")
        title = b.evaluate("document.querySelector('.swagger-ui .info .title').innerText")
        tags = b.evaluate("[...document.querySelectorAll('.opblock-tag')].map(e => e.dataset.tag)")
        loaded = b.evaluate("performance.getEntriesByType('resource').map(e => e.name)")
    assert title.startswith("dvs")
    assert {"lessons", "comparisons"} <= set(tags)
    assert any(u.endswith("/swagger-ui-bundle.js") for u in loaded)
    assert all(u.startswith(demo.api_url) for u in loaded), loaded  # nothing from a CDN


@pytest.fixture()
def short_runs(demo):
    """Short live and comparison runs for this test; the plane scenario is restored afterwards."""
    demo.engine.defaults["stop.max_steps"] = 10
    yield
    tab = demo.viewer.lessons
    tab.wait(120)
    if tab.comparison is not None:
        tab.manager.delete(tab.comparison.id)
    del demo.engine.defaults["stop.max_steps"]
    demo.engine.call("select", ("plane", None))


@pytest.mark.slow
def test_a_lesson_runs_through_its_steps_with_a_comparison(api, demo, short_runs, artifacts):
    tab = demo.viewer.lessons
    scene = demo.viewer.server
    with Browser(timeout=240) as b:
        b.open(demo.viewer_url)
        b.wait_for("document.body.innerText.includes('plane ·')")
        selected = (
            "document.querySelector('[role=tab][title=Lessons]').getAttribute('aria-selected') === 'true'"
        )
        deadline = time.monotonic() + 30
        while not b.evaluate(selected):  # the panel may still be laying out: click until selected
            assert time.monotonic() < deadline, "the Lessons tab could not be selected"
            b.click_text("[role=tab]", "Lessons")
            time.sleep(0.5)
        b.wait_for("document.body.innerText.includes('Choose a lesson')")
        tab.choice.value = tab.lessons[LESSON].title  # the dropdown, as a user picks it
        b.wait_for("document.body.innerText.includes('step 1 of 4')", timeout=240)
        tab.wait(120)
        assert api.get("/state").json()["scenario"] == "paper-fig2-saddle"

        next_step(b, tab, 1)  # step 2: the side-by-side comparison
        tab.wait(120)
        deadline = time.monotonic() + 180
        while tab.comparison.status == "running":
            assert time.monotonic() < deadline, "the comparison did not finish"
            time.sleep(0.2)
        assert tab.comparison.status == "done"
        legends = b.wait_for(
            "(() => { const l = [...document.querySelectorAll('.u-legend')].map(e => e.innerText)"
            f".filter(t => t.includes('{VARIANTS[0]}') && t.includes('{VARIANTS[1]}'));"
            " return l.length ? l : null; })()",
            timeout=120,
        )
        assert len(legends) == len(COMPARISON_CHARTS)  # |t|, |θu|, ε, RMS, v, ω: each names both
        b.wait_for("document.body.innerText.includes('(blue)') && document.body.innerText.includes('(red)')")
        time.sleep(1.0)
        shot = b.screenshot()

        next_step(b, tab, 2)  # step 3: planning off in the live run
        tab.wait(120)
        assert demo.engine.snapshot.scenario.control.law == "proportional"
        next_step(b, tab, 3)  # step 4: back on
        tab.wait(120)
        assert demo.engine.snapshot.scenario.control.law == "planned"
        b.click_text("button", "Back")  # going back restores step 3's settings
        b.wait_for("document.body.innerText.includes('step 3 of 4')", timeout=180)
        tab.wait(120)
        assert demo.engine.snapshot.scenario.control.law == "proportional"

        # two trajectories in the 3-D view, each its own colour, from the same start to different ends
        nodes = scene.scene._handle_from_node_name  # viser keeps no public node list
        lines = [nodes[f"/comparison/{i}"] for i in range(2)]
        assert "/comparison/2" not in nodes
        colours = [tuple(np.asarray(h.colors).reshape(-1, 3)[0]) for h in lines]
        assert colours[0] != colours[1]
        starts = [np.asarray(h.points)[0, 0] for h in lines]
        ends = [np.asarray(h.points)[-1, 1] for h in lines]
        np.testing.assert_allclose(starts[0], starts[1], atol=1e-6)
        assert np.linalg.norm(ends[0] - ends[1]) > 1e-4

        run = demo.engine.snapshot.run
        b.click_text("button", "Restart")  # the lesson from its first step, its comparison cleared
        b.wait_for("document.body.innerText.includes('step 1 of 4')", timeout=180)
        tab.wait(120)
        assert tab.index == 0 and demo.engine.snapshot.run > run
        b.wait_for("document.body.innerText.includes('no comparison yet')", timeout=180)
        assert not any(name.startswith("/comparison/") for name in nodes)
    (artifacts / "lesson.png").write_bytes(shot)
