"""A student's own run: a copy of the presenter's setting that one watching page drives alone.

With a presenter key (app.presenter) every other page watches.  Its panel also offers **My own
run**: the student gets an engine of their own, started from the presenter's current scenario (its
settings, at step 0, paused), and their page switches to it — the same panel and 3-D view, drawn in
that page's own scope (viser's ``client.gui`` and ``client.scene``: widgets and scene nodes of the
same names shadow the presenter's on that one page, which the others never see).  **Back to the
presenter** ends the own run and shows the presenter's again.

* **Bounded.** At most ``max_runs`` own runs at once (:func:`default_runs`: RUNS_PER_CORE per core
  the presenter's loop leaves), which the presenter's note counts; the next student is told that
  every own run is taken, and when one frees, and keeps watching.
* **Fair.** Own runs step in turn (:class:`FairShare`: ``cores − 1`` slots, at least one, each
  stepping at most DUTY of the time; the waiting run that has used the least time steps next), so
  that the presenter's loop keeps most of its rate however many students run, and no student's run
  starves another's.
* **Paused when not seen.** A page that is hidden (another tab, a closed laptop lid) or closed
  pauses its run; shown again, a run that was playing goes on.  A page reports its visibility by
  pressing a button of its own that it keeps out of sight (viser passes nothing else from a page).
* **Dropped when left.** A run whose page has been hidden or closed for ``idle_s`` seconds is
  ended and its seat freed.  A page reopened or reloaded before then (the same browser: its seat
  cookie) offers **Back to my run**.

Scripted REST runs are not affected: they have their own workers (app.runs).
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
import traceback
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import viser
from viser import _messages

from .engine import Engine
from .viewer import View

if TYPE_CHECKING:  # the Viewer attaches its Seats
    from .viewer import Viewer

RUNS_PER_CORE = 4  # own runs at once by default, per spare core (docs/benchmarks.md: what they get)
IDLE_S = 600.0  # an own run unseen (page hidden or closed) this long is dropped
DUTY = 0.5  # own runs step at most this fraction of the time, per slot (FairShare)
REAP_PERIOD_S = 1.0
# the scene nodes of the presenter's view an own run hides on its page when it has none of that
# name (another object, a comparison's trajectories): the top-level names app.viewer draws under
SHADOWED = ("/world/", "/cameras/", "/trajectory", "/robot", "/p_star", "/comparison/")
OFFER = "My own run"
RESUME = "Back to my run"
LEAVE = "Back to the presenter"
HIDDEN, SHOWN = "page hidden", "page shown"  # the page's visibility button (VISIBILITY_SCRIPT)
OWN_NOTE = (
    '<div class="dvs-own-run" style="font-size:0.85em;padding:0.4em 0.75em;margin:0 0.75rem 0.5rem;'
    'border-left:3px solid #ff7f0e;background:rgba(255,127,14,0.08)">'
    "<b>Your own run.</b> A copy of the presenter's setting that only you drive; the presenter's "
    "run goes on. It pauses while this page is hidden, and ends after {idle} unseen.</div>"
)
FREE_SCRIPT = f"window.__dvsFree = {json.dumps([OFFER, RESUME])};"
OFFER_HINT = (
    "Take a copy of the presenter's current setting (scenario and settings, at step 0) and drive it "
    "alone: Start, gains, calibration, lighting. The presenter's run is not changed."
)

# The page presses HIDDEN or SHOWN when its visibility changes; the button's widget is kept out of
# sight (the innermost ancestor holding only its two buttons), as viser re-renders it.
VISIBILITY_SCRIPT = """
(() => {
  if (window.__dvsVisibility) return;
  window.__dvsVisibility = true;
  const buttons = () => [...document.querySelectorAll("button")].filter(
    (b) => ["HIDDEN", "SHOWN"].includes(b.innerText.trim()),
  );
  const tuck = () => {
    for (const b of buttons()) {
      let box = b;
      while (box.parentElement && box.parentElement.querySelectorAll("button, input, img").length <= 2) {
        box = box.parentElement;
      }
      if (box.style.display !== "none") box.style.display = "none";
    }
  };
  new MutationObserver(tuck).observe(document.documentElement, { childList: true, subtree: true });
  document.addEventListener("visibilitychange", () => {
    const label = document.hidden ? "HIDDEN" : "SHOWN";
    buttons().find((b) => b.innerText.trim() === label)?.click();
  });
})();
""".replace("HIDDEN", HIDDEN).replace("SHOWN", SHOWN)


def spare_cores() -> int:
    """The cores the presenter's loop leaves to own runs: all but one, at least one."""
    return max(1, len(os.sched_getaffinity(0)) - 1)


def default_runs() -> int:
    """How many own runs a server offers at once unless told: RUNS_PER_CORE per spare core."""
    return RUNS_PER_CORE * spare_cores()


class FairShare:
    """Steps of several engines on ``slots`` slots, each busy at most ``duty`` of the time: a step
    takes a free slot, which then rests ``(1 − duty) / duty`` of the step's time, and when slots are
    short the waiting engine that has used the least time goes first.  A newcomer, or an engine
    back from a pause, starts level with the least used of the others (its idle time is no credit).

    The duty is what leaves the presenter's loop its share: the engines are threads of one process,
    and a step holds the interpreter for much of its time whatever the cores."""

    def __init__(self, slots: int, duty: float = 1.0) -> None:
        if slots < 1:
            raise ValueError(f"slots must be >= 1, got {slots}")
        if not 0 < duty <= 1:
            raise ValueError(f"duty must be in (0, 1], got {duty!r}")
        self.slots, self.duty = slots, duty
        self._cond = threading.Condition()
        self._held = [False] * slots
        self._free_at = [0.0] * slots  # when each slot has rested after its last step
        self._used: dict[int, float] = {}  # seconds of steps, per engine
        self._waiting: set[int] = set()

    def _slot(self, key: int) -> tuple[int | None, float | None]:
        """(a slot ``key`` may take now, None) or (None, seconds to wait at most before looking again)."""
        if key != min(self._waiting, key=self._used.__getitem__):
            return None, None  # another engine is owed its turn first
        now = time.perf_counter()
        resting = [t for held, t in zip(self._held, self._free_at, strict=True) if not held]
        for i, (held, free_at) in enumerate(zip(self._held, self._free_at, strict=True)):
            if not held and free_at <= now:
                return i, None
        return None, (min(resting) - now) if resting else None

    @contextmanager
    def turn(self, key: int) -> Iterator[None]:
        """Hold one slot for the block (one step of engine ``key``)."""
        with self._cond:
            floor = min((self._used[k] for k in self._waiting), default=self._used.get(key, 0.0))
            self._used[key] = max(self._used.get(key, 0.0), floor)
            self._waiting.add(key)
            try:
                slot, wait = self._slot(key)
                while slot is None:
                    self._cond.wait(wait)
                    slot, wait = self._slot(key)
            finally:
                self._waiting.discard(key)
            self._held[slot] = True
            self._cond.notify_all()  # the next least used may take another slot
        start = time.perf_counter()
        try:
            yield
        finally:
            end = time.perf_counter()
            with self._cond:
                self._held[slot] = False
                self._free_at[slot] = end + (end - start) * (1.0 - self.duty) / self.duty
                self._used[key] += end - start
                self._cond.notify_all()

    def used(self, key: int) -> float:
        """Seconds of steps engine ``key`` has taken (0 if none)."""
        with self._cond:
            return self._used.get(key, 0.0)

    def waiting(self) -> int:
        """How many steps wait for a slot now."""
        with self._cond:
            return len(self._waiting)

    def forget(self, key: int) -> None:
        with self._cond:
            self._used.pop(key, None)


@dataclass
class OwnRun:
    """One student's engine, and the page that shows it (None while the page is closed)."""

    seat: str
    engine: Engine
    key: int
    client: viser.ClientHandle | None = None
    view: View | None = None
    handles: list[Any] = field(default_factory=list)  # the page-scope widgets of the view
    leave: viser.GuiButtonGroupHandle | None = None  # its page's "Back to the presenter"
    visibility: viser.GuiButtonGroupHandle | None = None  # the button its page presses (VISIBILITY_SCRIPT)
    unseen_since: float | None = None  # monotonic time the page was hidden or closed
    resume: bool = False  # it was playing when its page was hidden or closed


class Seats:
    """The own runs of one viewer server (at most ``max_runs``), one per seat cookie."""

    def __init__(self, max_runs: int, *, idle_s: float = IDLE_S, slots: int | None = None) -> None:
        if max_runs < 1:
            raise ValueError(f"the number of own runs must be >= 1, got {max_runs}")
        if not (np.isfinite(idle_s) and idle_s > 0):
            raise ValueError(
                f"the idle time of an own run must be a positive number of seconds, got {idle_s!r}"
            )
        self.max_runs, self.idle_s = max_runs, idle_s
        self.share = FairShare(spare_cores() if slots is None else slots, duty=DUTY)
        self._runs: dict[str, OwnRun] = {}
        self._offers: dict[int, viser.GuiButtonGroupHandle] = {}
        self._lock = threading.RLock()
        self._keys = iter(range(1, 1 << 62))
        self._stop = threading.Event()
        self._viewer: Viewer | None = None
        self._reaper = threading.Thread(target=self._reap, name="dvs-own-runs", daemon=True)

    # ------------------------------------------------------------------ public
    def attach(self, viewer: Viewer) -> None:
        """Offer own runs to the watchers of ``viewer``'s server (called by the Viewer)."""
        self._viewer = viewer
        viewer.roles.aside = self._in_use  # the presenter's note says how many own runs are in use
        viewer.server.on_client_connect(self._welcome)
        viewer.server.on_client_disconnect(self._gone)
        self._reaper.start()

    def counts(self) -> dict[str, int]:
        """Own runs: open, shown on a page now, and the bound."""
        with self._lock:
            shown = sum(r.client is not None and r.unseen_since is None for r in self._runs.values())
            return {"open": len(self._runs), "shown": shown, "max": self.max_runs}

    def _in_use(self) -> str:
        with self._lock:
            return f"{len(self._runs)} of {self.max_runs} own runs in use"

    def _changed(self) -> None:
        """Own runs were taken or ended: the presenter's note says how many are in use."""
        if self._viewer is not None:
            self._viewer.roles.recount()

    def offer(self, client_id: int) -> viser.GuiButtonGroupHandle | None:
        """The "My own run" (or "Back to my run") button of page ``client_id``, while it shows one."""
        with self._lock:
            return self._offers.get(client_id)

    def run_of(self, client_id: int) -> OwnRun | None:
        """The own run page ``client_id`` shows, if any."""
        with self._lock:
            return next(
                (r for r in self._runs.values() if r.client and r.client.client_id == client_id), None
            )

    def close(self) -> None:
        """End every own run (the server stops)."""
        self._stop.set()
        with self._lock:
            runs = list(self._runs.values())
            self._runs.clear()
        for run in runs:
            self._end(run, page=False)

    # ------------------------------------------------------------------ a page comes and goes
    def _welcome(self, client: viser.ClientHandle) -> None:
        assert self._viewer is not None
        roles = self._viewer.roles
        seat = roles.seat(client.client_id)
        if not roles.watches(client.client_id) or seat is None:
            return  # the presenter drives the shared run; a page without a seat cookie has no seat
        # first: the watcher's page keeps these buttons usable (app.presenter's WATCH_SCRIPT)
        _send(client, _messages.RunJavascriptMessage(source=FREE_SCRIPT))
        with self._lock:
            run = self._runs.get(seat)
            label = RESUME if run is not None else OFFER
            offer = client.gui.add_button_group("Own run", (label,), hint=OFFER_HINT, order=-0.9)
            self._offers[client.client_id] = offer
        offer.on_click(lambda ev: self._take(client, seat))

    def _gone(self, client: viser.ClientHandle) -> None:
        with self._lock:
            self._offers.pop(client.client_id, None)
            run = self.run_of(client.client_id)
            if run is None:
                return
            self._detach(run)
            run.client = None

    # ------------------------------------------------------------------ taking and leaving a run
    def _take(self, client: viser.ClientHandle, seat: str) -> None:
        assert self._viewer is not None
        with self._lock:
            run = self._runs.get(seat)
            if run is None and len(self._runs) >= self.max_runs:
                client.add_notification(
                    "Every own run is taken",
                    f"All {self.max_runs} own runs are in use: you keep watching the presenter's run. "
                    f"A run is freed when its page has been hidden or closed for "
                    f"{_duration(self.idle_s)}; try again then.",
                    auto_close_seconds=15.0,
                    color="yellow",
                )
                return
            if run is None:
                live = self._viewer.engine
                key = next(self._keys)
                engine = Engine(
                    live.snapshot.scenario,
                    rate=live.rate,
                    defaults=live.defaults,
                    turn=lambda: self.share.turn(key),
                    warm_up=False,  # the presenter's warm-up compiled this process's kernels
                )
                engine.start()
                run = self._runs[seat] = OwnRun(seat, engine, key)
                self._changed()
            elif run.client is not None and run.client.client_id != client.client_id:
                other = run.client  # the same browser's other page lets it go, and may take it back
                self._release(run)
                self._welcome(other)
            self._show(run, client)

    def _show(self, run: OwnRun, client: viser.ClientHandle) -> None:
        """Draw ``run`` on ``client``'s page, in its own scope, and hide the presenter's panel there."""
        assert self._viewer is not None
        viewer = self._viewer
        offer = self._offers.pop(client.client_id, None)
        if offer is not None:
            offer.remove()
        note = viewer.roles.watch_notes.get(client.client_id)
        if note is not None:
            note.visible = False  # a page-scope widget: hidden on this page only
        before = set(_root(client.gui))
        client.gui.add_html(OWN_NOTE.format(idle=_duration(self.idle_s)), order=-0.95)
        leave = client.gui.add_button_group("Own run", (LEAVE,), order=-0.9)
        visibility = client.gui.add_button_group("page", (HIDDEN, SHOWN))
        aimed: list[bool] = []

        def aim(position: np.ndarray, look_at: np.ndarray, up: np.ndarray) -> None:
            if not aimed:  # once: a reset must not take the student's camera away
                aimed.append(True)
                client.camera.position, client.camera.look_at = position, look_at
                client.camera.up_direction = up

        with client.atomic():
            run.view = View(
                run.engine,
                client.gui,
                client.scene,
                atomic=client.atomic,
                looking=lambda: run.unseen_since is None,
                aim=aim,
                view_hz=1.0 / viewer.period,
                scene_hz=1.0 / viewer.scene_period,
            )
            for handle in _root(viewer.gui).values():  # the presenter's panel, hidden on this page
                _send(client, _messages.GuiUpdateMessage(handle._impl.uuid, {"visible": False}))
        run.handles = [h for uuid, h in _root(client.gui).items() if uuid not in before]
        run.client, run.leave, run.visibility = client, leave, visibility
        leave.on_click(lambda _: self._leave(client))
        visibility.on_click(lambda ev: self._seen(run, client, ev.target.value == SHOWN))
        _send(client, _messages.RunJavascriptMessage(source=VISIBILITY_SCRIPT))
        run.view.start()
        run.view.refresh()
        self._shadow(run)
        self._seen_again(run)

    def _leave(self, client: viser.ClientHandle) -> None:
        with self._lock:
            run = self.run_of(client.client_id)
            if run is not None:
                del self._runs[run.seat]
                self._end(run, page=True)
        self._changed()
        if client.client_id in self._viewer_clients():
            self._welcome(client)

    def _viewer_clients(self) -> dict[int, viser.ClientHandle]:
        assert self._viewer is not None
        return self._viewer.server.get_clients()

    def _detach(self, run: OwnRun) -> None:
        """The page stops showing ``run`` (closed, or the run moved to another page): paused."""
        if run.view is not None:
            run.view.stop()
            run.view = None
        self._unseen(run)

    @staticmethod
    def _unseen(run: OwnRun) -> None:
        """No page shows ``run`` now (hidden, closed or left): paused, remembering whether it
        played, and unseen from now on (the idle time counts)."""
        if run.unseen_since is None:
            run.unseen_since = time.monotonic()
            run.resume = run.engine.snapshot.playing
            run.engine.submit("pause")

    @staticmethod
    def _seen_again(run: OwnRun) -> None:
        """A page shows ``run`` again: a run that played when it was last seen goes on."""
        run.unseen_since = None
        if run.resume:
            run.resume = False
            run.engine.submit("start")

    def _end(self, run: OwnRun, *, page: bool) -> None:
        """End ``run``: its engine, and (``page``) its widgets and nodes on the page that shows it."""
        if page:
            self._release(run)
        else:
            self._detach(run)
        run.engine.close(timeout=2.0)
        self.share.forget(run.key)

    def _release(self, run: OwnRun) -> None:
        """The page that shows ``run`` shows the presenter's run again: the run's widgets and nodes
        removed there, the presenter's panel and the page's note shown (the run is paused)."""
        client = run.client
        self._detach(run)
        run.client = None
        if client is None:
            return
        assert self._viewer is not None
        with client.atomic():
            for handle in run.handles:
                if not handle._impl.removed:
                    handle.remove()
            for node in list(client.scene._handle_from_node_name.values()):
                if not node._impl.removed:
                    node.remove()  # the presenter's node of that name shows again
            for handle in _root(self._viewer.gui).values():
                _send(client, _messages.GuiUpdateMessage(handle._impl.uuid, {"visible": handle.visible}))
        note = self._viewer.roles.watch_notes.get(client.client_id)
        if note is not None:
            note.visible = True

    def _seen(self, run: OwnRun, client: viser.ClientHandle, shown: bool) -> None:
        """The page was hidden (pause, remembering whether it played) or shown again (go on)."""
        with self._lock:
            if run.client is not client:
                return
            if not shown:
                self._unseen(run)
            elif run.unseen_since is not None:
                self._seen_again(run)

    # ------------------------------------------------------------------ upkeep
    def _shadow(self, run: OwnRun) -> None:
        """Hide, on the run's page, the presenter's scene nodes that the run draws none of (another
        object, a comparison's trajectories): an invisible page-scope node of the same name."""
        assert self._viewer is not None
        client = run.client
        if client is None:
            return
        theirs = set(self._viewer.scene._handle_from_node_name)
        mine = set(client.scene._handle_from_node_name)
        for name in sorted(theirs - mine):
            if name.startswith(SHADOWED):
                client.scene.add_frame(name, show_axes=False, visible=False)

    def _reap(self) -> None:
        """Every REAP_PERIOD_S: :meth:`_upkeep`; a fault is reported and the next round goes on (a
        page that closed meanwhile must not end the upkeep of every other run)."""
        while not self._stop.wait(REAP_PERIOD_S):
            try:
                self._upkeep()
            except Exception:
                traceback.print_exc(file=sys.stderr)

    def _upkeep(self) -> None:
        """Drop the runs unseen for idle_s; keep the shadows of the others up to date."""
        now = time.monotonic()
        with self._lock:
            stale = [r for r in self._runs.values() if r.unseen_since and now - r.unseen_since > self.idle_s]
            for run in stale:
                del self._runs[run.seat]
            shown = [r for r in self._runs.values() if r.client is not None]
        if stale:
            self._changed()
        for run in stale:
            client = run.client  # a hidden page, still open: offered a new run
            self._end(run, page=True)
            if client is not None and client.client_id in self._viewer_clients():
                self._welcome(client)
        for run in shown:
            self._shadow(run)


def _root(gui: Any) -> dict[str, Any]:
    """The widgets at the top of a scope's panel, by uuid (viser keeps no public list)."""
    return dict(gui._container_handle_from_uuid["root"]._children)


def _send(client: viser.ClientHandle, message: Any) -> None:
    client._websock_connection.queue_message(message)


def _duration(seconds: float) -> str:
    return f"{seconds / 60:g} min" if seconds >= 60 else f"{seconds:g} s"
