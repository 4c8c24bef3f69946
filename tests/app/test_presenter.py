"""One presenter, many watchers, on a server started with a token.

The presenter's link sets a cookie and drops the key from the address; a viewer connection's role
comes from its websocket handshake; a watcher's GUI messages are refused whatever they are, a
presenter's are checked and applied as before.  In headless Chromium, the presenter's page drives
the run and a lesson while a watcher's page shows every control disabled and follows both.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator

import httpx
import pytest
from conftest import small_demo
from test_viewer_messages import send, until, viewer_socket, widget

from app.browser import Browser, available
from app.gui_guard import WATCHING
from app.presenter import KEY_PARAM
from app.serve import Demo

TOKEN = "a-lecture-key"
LESSON = "01-fig2"  # step 1 resets, step 2 starts the run
RUN_BUTTONS = ("Start", "Pause", "Step", "Reset")


@pytest.fixture(scope="module")
def lecture() -> Iterator[Demo]:
    d = small_demo(token=TOKEN)
    yield d
    d.close()


def presenter_cookie(demo: Demo) -> str:
    """The Cookie header a browser sends after following the presenter's link."""
    r = httpx.get(f"{demo.viewer_url}/?{KEY_PARAM}={TOKEN}", timeout=30)
    assert r.status_code == 303
    return f"{demo.roles.cookie}={r.cookies[demo.roles.cookie]}"


def test_the_presenter_link_sets_a_cookie_and_leaves_no_key_in_the_address(lecture, demo):
    r = httpx.get(f"{lecture.viewer_url}/?present&{KEY_PARAM}={TOKEN}", timeout=30)
    assert r.status_code == 303
    assert r.headers["location"] == "/?present="  # the other parameters kept, the key gone
    set_cookie = r.headers["set-cookie"]
    assert set_cookie.startswith(f"{lecture.roles.cookie}=")
    assert {"HttpOnly", "SameSite=Strict", "Path=/"} <= {p.strip() for p in set_cookie.split(";")}
    assert TOKEN not in set_cookie  # a digest: the cookie does not carry the REST token
    wrong = httpx.get(f"{lecture.viewer_url}/?{KEY_PARAM}=guess", timeout=30)
    assert (wrong.status_code, wrong.text) == (403, "wrong presenter key\n")
    assert httpx.get(f"{lecture.viewer_url}/", timeout=30).status_code == 200  # a watcher's page
    # without a token there is no presenter (every view drives): a key is refused, saying why
    assert not demo.roles.locked
    r = httpx.get(f"{demo.viewer_url}/?{KEY_PARAM}={TOKEN}", timeout=30)
    assert (r.status_code, r.text) == (403, "this server has no presenter key (no --token)\n")


def test_a_watcher_changes_nothing_and_the_presenter_drives(lecture, caplog):
    caplog.set_level(logging.WARNING, logger="app.gui_guard")
    engine, controls = lecture.engine, lecture.viewer.controls
    lam = widget(controls, "lam")
    lam0 = engine.snapshot.scenario.control.lam
    watched, presented = lam0 / 2.0 + 0.5, lam0 / 3.0 + 0.25  # in range, two other values

    def refusals() -> int:
        return sum(WATCHING in r.getMessage() for r in caplog.records)

    forged = (f"{lecture.roles.cookie}={TOKEN}", f"{lecture.roles.cookie}=0", "garbage;;=")
    with (
        viewer_socket(lecture) as watcher,
        viewer_socket(lecture, cookie=presenter_cookie(lecture)) as presenter,
        viewer_socket(lecture, cookie=forged[0]) as forger_a,
        viewer_socket(lecture, cookie=forged[1]) as forger_b,
        viewer_socket(lecture, cookie=forged[2]) as forger_c,
    ):
        assert lecture.roles.counts() == {"presenters": 1, "watchers": 4}
        for ws in (watcher, forger_a, forger_b, forger_c):
            send(ws, "GuiUpdateMessage", uuid=lam._impl.uuid, updates={"value": watched})
            send(ws, "GuiUpdateMessage", uuid=controls.run._impl.uuid, updates={"value": "Start"})
        until(lambda: refusals() == 8, lambda: f"8 watcher messages refused, {refusals()} so far")
        assert lam.value == lam0 and engine.snapshot.scenario.control.lam == lam0
        assert not engine.snapshot.playing
        send(presenter, "GuiUpdateMessage", uuid=lam._impl.uuid, updates={"value": presented})
        until(lambda: engine.snapshot.scenario.control.lam == presented, "the presenter's λ applies")
    until(lambda: lecture.roles.counts() == {"presenters": 0, "watchers": 0}, "the roles are dropped")
    assert refusals() == 8
    lecture.engine.call("update", {"control.lam": lam0})


needs_chromium = pytest.mark.skipif(
    available() is None,
    reason="CHROMIUM IS NOT INSTALLED: the browser test did not run (apt-get install chromium; .ci/run does)",
)

LOCKED = (  # every Run button of the page disabled and out of the pointer's reach
    "(() => { const b = [...document.querySelectorAll('button')].filter(e => "
    f"{list(RUN_BUTTONS)}.includes(e.innerText.trim()));"
    " return b.length === 4 && b.every(e => e.disabled && getComputedStyle(e).pointerEvents === 'none'); })()"
)


@needs_chromium
@pytest.mark.slow
def test_in_the_browser_the_presenter_drives_and_a_watcher_follows_read_only(lecture):
    engine, lessons = lecture.engine, lecture.viewer.lessons
    page = {"width": 1400, "height": 900, "timeout": 120}
    with Browser(**page) as chair, Browser(**page) as seat:  # the lecturer's page and a student's
        chair.open(f"{lecture.viewer_url}/?{KEY_PARAM}={TOKEN}")
        chair.wait_for("document.body.innerText.includes('Presenting.')")
        assert KEY_PARAM not in chair.evaluate("location.href")
        seat.open(lecture.viewer_url)
        seat.wait_for("document.body.innerText.includes('Watching.')")
        seat.wait_for(LOCKED)
        assert not chair.evaluate(LOCKED)
        chair.wait_for("document.body.innerText.includes('1 viewer watches read-only')")
        seat.select_tab("Settings")  # the tabs stay usable: they change only what this page shows
        seat.wait_for(  # the settings are shown disabled too
            "[...document.querySelectorAll('input')].filter(e => e.disabled).length >= 10"
        )

        lessons.open(LESSON)  # the lesson chosen; the presenter then steps through it by clicking
        lessons.wait(120)
        seat.wait_for("document.body.innerText.includes('step 1 of 4')", timeout=120)
        chair.select_tab("Lessons")
        chair.click_text("button", "Next")  # step 2 starts the run
        until(lambda: lessons.index == 1, "the presenter's Next reaches step 2")
        seat.wait_for("document.body.innerText.includes('step 2 of 4')", timeout=120)
        engine.wait(lambda s: s.k > 0, timeout=120)
        seat.wait_for(  # the watcher's status line follows the presenter's run
            "/step [1-9]/.test(document.querySelector('[data-dvs-playing]').innerText)", timeout=120
        )
        seat.select_tab("Lessons")
        seat.wait_for(  # and its lesson buttons are disabled
            "[...document.querySelectorAll('button')].filter(e => e.innerText.trim() === 'Next')"
            ".every(e => e.disabled)"
        )
    lessons.wait(120)
    engine.call("select", ("plane", None))
