"""Headless Chromium at a projector's 1400×900: a lesson step's text is on screen together with the
panels and charts it refers to.  The text is a card over the 3-D view, so the View
tab's images and, scrolled to, its charts are beside it; the whole text shows (viser's 200 px cap on
a notification is lifted); the card follows Next, comes back at the next step once closed, and goes
when the lesson is left."""

from __future__ import annotations

import json

import pytest

from app.browser import Browser, available
from app.lessons_gui import plain

if available() is None:
    pytest.skip(
        "CHROMIUM IS NOT INSTALLED: the browser test did not run (apt-get install chromium; .ci/run does)",
        allow_module_level=True,
    )

LESSON = "01-fig2"
CARD = (  # the lesson cards among the page's notifications (viser adds its own, e.g. about WebGL)
    "[...document.querySelectorAll('.mantine-Notification-root')]"
    ".filter(n => / · step \\d+ of \\d+/"
    ".test(n.querySelector('.mantine-Notification-title')?.innerText ?? ''))"
)
ON_SCREEN = """((el) => { if (!el) return false; const r = el.getBoundingClientRect();
  return r.width > 0 && r.height > 0 && r.top >= 0 && r.left >= 0 && r.bottom <= innerHeight
    && r.right <= innerWidth; })"""


def _card(b: Browser) -> list[dict[str, str]]:
    return json.loads(
        b.evaluate(
            f"JSON.stringify({CARD}.map(n => ({{title: n.querySelector('.mantine-Notification-title')"
            "?.innerText ?? '', body: n.querySelector('.mantine-Notification-description')?.innerText ?? '',"
            f" shown: {ON_SCREEN}(n), whole: n.scrollHeight <= n.clientHeight + 1}})))"
        )
    )


def test_a_lesson_step_is_read_beside_the_panels_and_charts(api, demo):
    tab = demo.viewer.lessons
    lesson = tab.lessons[LESSON]
    # JS string literals of the titles of steps 1 to 3 (a title may hold a quote)
    first, second, third = (
        json.dumps(f"{lesson.title} · step {i} of {len(lesson.steps)}") for i in (1, 2, 3)
    )
    try:
        with Browser(width=1400, height=900, timeout=180) as b:
            b.open(demo.viewer_url)
            b.wait_for("document.body.innerText.includes('plane ·')")
            assert _card(b) == []  # no lesson, no card
            tab.open(LESSON)
            tab.wait(120)
            b.wait_for(f"{CARD}.some(n => n.innerText.includes({first}))", timeout=180)
            b.wait_for(f"{ON_SCREEN}({CARD}[0])", timeout=120)  # slid in
            (card,) = _card(b)
            assert card["shown"] and card["whole"]  # on screen, and not cut off
            assert card["body"] == plain(lesson.steps[0].text)
            selected = "document.querySelector('[role=tab][aria-selected=true]').innerText.trim()"
            assert b.evaluate(selected) == "View"  # the images and charts' tab, not Lessons
            panels = json.loads(
                b.evaluate(
                    "JSON.stringify([...document.querySelectorAll('img')].map(i => "
                    "{ const r = i.getBoundingClientRect(); return [r.top, r.bottom, r.width]; }))"
                )
            )
            # most of an image panel is on screen with the card: how far down the panels start
            # depends on how many lines the status above them takes (its notice and messages vary
            # with the run's timing)
            images = [(top, bottom) for top, bottom, width in panels if width > 100]
            assert any(min(bot, 900) - max(top, 0) >= 0.5 * (bot - top) for top, bot in images), panels
            charts = "[...document.querySelectorAll('.uplot')]"
            b.evaluate(f"{charts}[0].scrollIntoView()")  # the sidebar scrolled to the charts
            assert b.evaluate(f"{ON_SCREEN}({charts}[0])") and _card(b)[0]["shown"]

            tab.move(1)
            tab.wait(120)
            b.wait_for(f"{CARD}.length === 1 && {CARD}[0].innerText.includes({second})", timeout=180)
            b.click(f"{CARD}[0].querySelector('button')")  # closed by the user …
            b.wait_for(f"{CARD}.length === 0", timeout=120)
            tab.move(1)
            tab.wait(120)
            b.wait_for(f"{CARD}.length === 1 && {CARD}[0].innerText.includes({third})", timeout=180)

            tab.choice.value = "—"  # … and gone with the lesson
            tab.wait(120)
            b.wait_for(f"{CARD}.length === 0", timeout=120)
    finally:
        tab.wait(120)
        demo.engine.call("select", ("plane", None))
