"""A student's own run, on a server started with a token.

Over real viewer websockets (as a page sends): a watcher takes an own run, a copy of the
presenter's setting, drives it alone (its widgets are its page's; the presenter's stay refused),
pauses it by hiding the page, finds it again after closing and reopening the page (its seat
cookie), and leaves it.  The bound: the next student is told that every own run is taken.  Unseen
runs are dropped after the idle time.  The fair share: one slot, the least used engine first.  In
headless Chromium: the student's page switches to the own run and its Start drives it, the
page's visibility pauses it, and back to the presenter the page watches again.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Iterator
from typing import Any

import httpx
import msgspec
import pytest
import zstandard
from conftest import small_demo
from test_presenter import TOKEN, needs_chromium
from test_viewer_messages import send, until, viewer_socket, widget

from app.browser import Browser
from app.engine import EngineStopped
from app.gui_guard import WATCHING
from app.presenter import KEY_PARAM
from app.sandbox import HIDDEN, LEAVE, OFFER, RESUME, SHOWN, FairShare, Seats
from app.serve import Demo
from app.viewer import NODES


@pytest.fixture(scope="module")
def lecture() -> Iterator[Demo]:
    d = small_demo(token=TOKEN, own_runs=1)
    yield d
    d.close()


def seat_cookie(demo: Demo) -> str:
    """The Cookie header of a browser that opened the page once (its seat cookie)."""
    r = httpx.get(f"{demo.viewer_url}/", timeout=30)
    assert r.status_code == 200
    return f"{demo.roles.seat_cookie}={r.cookies[demo.roles.seat_cookie]}"


def client_of(demo: Demo, known: set[int]) -> int:
    """The id of the one viewer connection not in ``known``."""
    (new,) = set(demo.viewer.server.get_clients()) - known
    return new


def click(ws: Any, handle: Any, option: str) -> None:
    send(ws, "GuiUpdateMessage", uuid=handle._impl.uuid, updates={"value": option})


def offer(seats: Seats, client_id: int) -> Any:
    until(lambda: seats.offer(client_id) is not None, "the page is offered an own run")
    return seats.offer(client_id)


def messages(ws: Any) -> Iterator[dict[str, Any]]:
    """The messages a page receives, decoded as viser's client does (zstd msgpack windows)."""
    unzip = zstandard.ZstdDecompressor()
    while True:
        frame = ws.recv(timeout=60)
        inner, packed = (int.from_bytes(frame[i : i + 8], "little") for i in (0, 8))
        window = msgspec.msgpack.decode(unzip.decompress(frame[16 : 16 + packed], max_output_size=inner))
        yield from window["messages"]


def test_a_page_gets_a_seat_cookie_once():
    d = small_demo(token=TOKEN, own_runs=1)
    try:
        r = httpx.get(f"{d.viewer_url}/", timeout=30)
        set_cookie = r.headers["set-cookie"]
        assert set_cookie.startswith(f"{d.roles.seat_cookie}=")
        assert {"HttpOnly", "SameSite=Strict", "Path=/"} <= {p.strip() for p in set_cookie.split(";")}
        again = httpx.get(f"{d.viewer_url}/", cookies=r.cookies, timeout=30)
        assert "set-cookie" not in again.headers  # the same browser keeps its seat
        assert d.seats is not None and d.seats.counts() == {"open": 0, "shown": 0, "max": 1}
    finally:
        d.close()
    free = small_demo()  # without a token every page drives the shared run: no own runs
    try:
        assert free.seats is None
    finally:
        free.close()


def test_a_watcher_drives_its_own_run_alone_and_finds_it_again(lecture, caplog):
    caplog.set_level(logging.WARNING, logger="app.gui_guard")
    seats, live = lecture.seats, lecture.engine
    assert seats is not None
    lecture.engine.call("update", {"control.lam": 2.5})  # the presenter's setting, copied at the take
    cookie = seat_cookie(lecture)
    known = set(lecture.viewer.server.get_clients())
    with viewer_socket(lecture, cookie=cookie) as ws:
        me = client_of(lecture, known)
        take = offer(seats, me)
        assert take.options == (OFFER,)
        click(ws, take, OFFER)
        until(
            lambda: seats.run_of(me) is not None and seats.run_of(me).view is not None, "the own run is shown"
        )
        run = seats.run_of(me)
        own = run.engine
        assert own is not live and own.snapshot.scenario == live.snapshot.scenario
        assert own.snapshot.k == 0 and not own.snapshot.playing  # a copy at step 0, paused
        assert seats.counts() == {"open": 1, "shown": 1, "max": 1}
        # the own run's widgets are the page's: applied to its engine, the presenter's untouched
        lam = widget(run.view.controls, "lam")
        click(ws, lam, 4.0)
        until(lambda: own.snapshot.scenario.control.lam == 4.0, "the own λ applies")
        assert live.snapshot.scenario.control.lam == 2.5
        click(ws, run.view.controls.run, "Start")
        until(lambda: own.snapshot.k >= 3, "the own run steps")
        assert not live.snapshot.playing and live.snapshot.k == 0
        # the presenter's widgets stay the presenter's
        refused = sum(WATCHING in r.getMessage() for r in caplog.records)
        click(ws, lecture.viewer.controls.run, "Start")
        until(
            lambda: sum(WATCHING in r.getMessage() for r in caplog.records) == refused + 1,
            "the shared Start refused",
        )
        assert not live.snapshot.playing
        # a hidden page pauses its run; shown again, it goes on
        buttons = run.visibility
        assert buttons is not None and buttons.options == (HIDDEN, SHOWN)
        click(ws, buttons, HIDDEN)
        until(lambda: not own.snapshot.playing, "hidden: the own run pauses")
        assert seats.counts()["shown"] == 0
        click(ws, buttons, SHOWN)
        until(lambda: own.snapshot.playing, "shown again: the own run goes on")
        k_closed = own.snapshot.k
    # the page closed: its run is paused and kept for the same browser
    until(lambda: not own.snapshot.playing, "closed: the own run pauses")
    assert seats.counts() == {"open": 1, "shown": 0, "max": 1}
    known = set(lecture.viewer.server.get_clients())
    with viewer_socket(lecture, cookie=cookie) as ws:
        me = client_of(lecture, known)
        back = offer(seats, me)
        assert back.options == (RESUME,)
        click(ws, back, RESUME)
        until(lambda: seats.run_of(me) is not None and seats.run_of(me).view is not None, "the run is back")
        assert seats.run_of(me).engine is own and own.snapshot.k >= k_closed
        until(lambda: own.snapshot.playing, "it plays again, as it did when the page closed")
        click(ws, seats.run_of(me).leave, LEAVE)
        until(lambda: seats.counts()["open"] == 0, "the own run ends")
        assert offer(seats, me).options == (OFFER,)  # offered again
    lecture.engine.call("update", {"control.lam": 1.0})


def test_a_second_page_of_the_same_browser_takes_the_run_over(lecture):
    seats = lecture.seats
    assert seats is not None
    cookie = seat_cookie(lecture)
    known = set(lecture.viewer.server.get_clients())
    with viewer_socket(lecture, cookie=cookie) as first:
        a = client_of(lecture, known)
        click(first, offer(seats, a), OFFER)
        until(lambda: seats.run_of(a) is not None and seats.run_of(a).view is not None, "the run on page a")
        run = seats.run_of(a)
        widgets = list(run.handles)
        known = set(lecture.viewer.server.get_clients())
        with viewer_socket(lecture, cookie=cookie) as second:  # the same browser, another tab
            b = client_of(lecture, known)
            click(second, offer(seats, b), RESUME)
            until(lambda: seats.run_of(b) is run and run.view is not None, "the run moves to page b")
            assert seats.run_of(a) is None and seats.counts()["open"] == 1
            assert all(w._impl.removed for w in widgets)  # page a's own-run panel is gone
            assert offer(seats, a).options == (RESUME,)  # and page a may take it back
            click(second, run.leave, LEAVE)
            until(lambda: seats.counts()["open"] == 0, "the run ends")
            assert offer(seats, b).options == (OFFER,)  # page b is offered a new one before it closes


def test_the_next_student_is_told_every_own_run_is_taken(lecture):
    seats = lecture.seats
    assert seats is not None and seats.max_runs == 1
    known = set(lecture.viewer.server.get_clients())
    with viewer_socket(lecture, cookie=seat_cookie(lecture)) as first:
        a = client_of(lecture, known)
        click(first, offer(seats, a), OFFER)
        until(lambda: seats.counts()["open"] == 1, "the first student's own run")
        known = set(lecture.viewer.server.get_clients())
        with viewer_socket(lecture, cookie=seat_cookie(lecture)) as second:
            b = client_of(lecture, known)
            click(second, offer(seats, b), OFFER)
            told = next(m for m in messages(second) if m.get("type") == "NotificationShowMessage")
            assert told["props"]["title"] == "Every own run is taken"
            assert "All 1 own runs are in use" in told["props"]["body"]
            assert seats.counts()["open"] == 1 and seats.run_of(b) is None
        click(first, seats.run_of(a).leave, LEAVE)
        until(lambda: seats.counts()["open"] == 0, "the seat is free again")
        assert offer(seats, a).options == (OFFER,)  # before the page closes: it is offered one again


def test_an_unseen_own_run_is_dropped_after_the_idle_time():
    d = small_demo(token=TOKEN, own_runs=2, own_idle_s=1.0)
    try:
        seats = d.seats
        assert seats is not None
        known = set(d.viewer.server.get_clients())
        with viewer_socket(d, cookie=seat_cookie(d)) as ws:
            me = client_of(d, known)
            click(ws, offer(seats, me), OFFER)
            until(lambda: seats.run_of(me) is not None and seats.run_of(me).view is not None, "own run")
            engine = seats.run_of(me).engine
            click(ws, seats.run_of(me).visibility, HIDDEN)
            until(lambda: seats.counts()["open"] == 0, "the hidden page's run is dropped")
            with pytest.raises(EngineStopped):  # its engine is stopped, its seat free
                engine.call("start", timeout=30)
            assert offer(seats, me).options == (OFFER,)  # the page may take a new one
    finally:
        d.close()


def test_the_fair_share_gives_the_slot_to_the_least_used_engine():
    share = FairShare(1)
    with share.turn(1):  # engine 1 has used some time
        threading.Event().wait(0.02)
    assert share.used(1) > 0
    order: list[int] = []

    def step(key: int) -> None:
        with share.turn(key):
            order.append(key)

    with share.turn(3):  # the slot is busy: 2 then 1 queue behind it
        waiters = []
        for key in (2, 1):
            t = threading.Thread(target=step, args=(key,))
            t.start()
            waiters.append(t)
            until(lambda n=len(waiters): share.waiting() == n, "the engine waits for the slot")
    for t in waiters:
        t.join(30)
    # engine 2 came first and had used nothing; engine 1, back later, started from the least used
    # waiting one's time but kept its own, larger one
    assert order == [2, 1]
    with pytest.raises(ValueError, match="slots must be >= 1"):
        FairShare(0)


def test_the_fair_share_never_runs_more_steps_than_slots():
    share, inside, most = FairShare(2), [0], [0]
    lock = threading.Lock()

    def steps(key: int) -> None:
        for _ in range(50):
            with share.turn(key):
                with lock:
                    inside[0] += 1
                    most[0] = max(most[0], inside[0])
                threading.Event().wait(0.001)
                with lock:
                    inside[0] -= 1

    threads = [threading.Thread(target=steps, args=(key,)) for key in range(5)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert most[0] <= 2 and inside[0] == 0
    assert all(share.used(key) > 0 for key in range(5))  # every engine had its turns


def test_bad_own_run_options_are_refused_in_one_line():
    with pytest.raises(ValueError, match="own runs must be >= 0"):
        Demo("plane", token=TOKEN, own_runs=-1)  # refused before any port is taken
    with pytest.raises(ValueError, match="idle time of an own run"):
        Seats(2, idle_s=0)


VISIBLE_BUTTON = (
    "[...document.querySelectorAll('button')]"
    ".some(b => b.offsetParent !== null && b.innerText.trim() === '{}')"
)
SET_HIDDEN = (
    "Object.defineProperty(document, 'hidden', {{value: {}, configurable: true}});"
    "document.dispatchEvent(new Event('visibilitychange')); true"
)


@needs_chromium
@pytest.mark.slow
def test_in_the_browser_a_student_takes_an_own_run_beside_the_presenter(lecture):
    seats, live = lecture.seats, lecture.engine
    assert seats is not None
    page = {"width": 1400, "height": 900, "timeout": 120}
    with Browser(**page) as chair, Browser(**page) as student:
        chair.open(f"{lecture.viewer_url}/?{KEY_PARAM}={TOKEN}")
        chair.wait_for("document.body.innerText.includes('Presenting.')")
        student.open(lecture.viewer_url)
        student.wait_for("document.body.innerText.includes('Watching.')")
        student.wait_for(VISIBLE_BUTTON.format(OFFER))
        assert not chair.evaluate(VISIBLE_BUTTON.format(OFFER))  # the presenter is offered none
        student.click_text_until("button", OFFER, "document.body.innerText.includes('Your own run.')")
        until(lambda: seats.counts()["shown"] == 1, "the student's own run is shown")
        (run,) = seats._runs.values()
        # the page shows one Start (its own), enabled: the presenter's panel is hidden there
        student.wait_for(
            "(() => { const b = [...document.querySelectorAll('button')].filter(e => e.offsetParent !== null"
            " && e.innerText.trim() === 'Start'); return b.length === 1 && !b[0].disabled; })()"
        )
        assert not student.evaluate("document.body.innerText.includes('Watching.')")
        chair.wait_for("document.body.innerText.includes('1 of 1 own runs in use')")  # the lecturer knows
        # its 3-D view is its own: the same nodes in the page's scope, shadowing the presenter's
        assert set(NODES) <= set(run.view.scene._handle_from_node_name)
        assert run.view.scene is run.client.scene
        student.click_text_until("button", "Start", "document.body.innerText.includes('(playing)')")
        until(lambda: run.engine.snapshot.k >= 3, "the student's Start drives the own run")
        assert not live.snapshot.playing and live.snapshot.k == 0
        student.wait_for(f"document.body.innerText.includes('{live.snapshot.scenario.name} ·')")
        # the page's own visibility script: hidden pauses the run, shown resumes it
        student.evaluate(SET_HIDDEN.format("true"))
        until(lambda: not run.engine.snapshot.playing, "the hidden page's run pauses")
        student.evaluate(SET_HIDDEN.format("false"))
        until(lambda: run.engine.snapshot.playing, "shown again, it goes on")
        assert not student.evaluate(VISIBLE_BUTTON.format(HIDDEN))  # the page keeps it out of sight
        student.click_text_until("button", LEAVE, "document.body.innerText.includes('Watching.')")
        until(lambda: seats.counts()["open"] == 0, "the own run ends")
        chair.wait_for("document.body.innerText.includes('0 of 1 own runs in use')")
        student.wait_for(VISIBLE_BUTTON.format(OFFER))
        student.wait_for(  # watching again: the presenter's Run buttons are locked on this page
            "[...document.querySelectorAll('button')].filter(e => e.offsetParent !== null && "
            "e.innerText.trim() === 'Start').every(e => e.disabled)"
        )
        assert not live.snapshot.playing
