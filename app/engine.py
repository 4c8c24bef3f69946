"""The engine: the one thread that owns the live run (a :class:`~dvs_core.sim.ClosedLoop`).

Everything else (viser callbacks, REST handlers) talks to it in two ways only:

* it **reads** :class:`Snapshot` s — immutable records the engine publishes after every step and
  every command (state, settings, telemetry prefix); a snapshot's display images are made by the
  reader that asks for them (:attr:`Snapshot.views`, once per snapshot), never in the engine thread,
  so the control loop does not pay for the display;
* it **posts** commands (start, pause, step, reset, update, select) to a queue that the engine drains
  between steps; each command returns a Future that resolves to the snapshot after it was applied
  or raises the ValueError that rejected it (a rejected command changes nothing).

Once started, the engine first warms the estimator up (:meth:`Engine._warm_up`): until then its
snapshots carry the :data:`WARM_UP` notice and commands wait in the queue, then are applied.

The Scenario in the snapshot is the single source of truth for every setting shown by the GUI and
the REST API.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future
from concurrent.futures import TimeoutError as FutureTimeout
from concurrent.futures import wait as wait_futures
from contextlib import AbstractContextManager
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any, Literal, TypeVar

import numpy as np
import trimesh

from dvs_core.camera import Camera
from dvs_core.scenarios import Scenario, list_scenarios, load_scenario, served
from dvs_core.sim import ClosedLoop, Phase, Telemetry, make_simulation
from dvs_core.sim.loop import LIVE_PREFIXES
from dvs_core.sim.overlay import error_panel, to_rgb8
from dvs_core.sim.replay import unregistered_error

T = TypeVar("T")
CommandKind = Literal["start", "pause", "step", "reset", "update", "select"]
WARM_UP = "compiling the estimator (first run only)…"
"""The notice of the snapshots published while the engine warms the estimator up: numba compiles its
kernels in the first process of a clone (then loads them from its on-disk cache, much faster)."""


class TelemetryLog:
    """Append-only per-step rows: the engine appends, readers read the prefix a snapshot names."""

    def __init__(self) -> None:
        self._rows: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self._rows)

    def extend(self, rows: list[np.ndarray]) -> None:
        self._rows.extend(_ro(r) for r in rows)

    def telemetry(self, since: int, until: int) -> Telemetry:
        if since < 0:
            raise ValueError(f"since must be >= 0, got {since}")
        return Telemetry(rows=self._rows[since:until])


@dataclass(frozen=True)
class SceneInfo:
    """What the viewer draws once per run: textured objects (name, mesh, texture, T_wo), the true
    camera, the reference pose and the robot kind (copies taken by the engine)."""

    objects: tuple[tuple[str, trimesh.Trimesh, np.ndarray, np.ndarray], ...]
    camera: Camera
    T_wc_ref: np.ndarray
    robot: str


@dataclass(frozen=True)
class Views:
    """Display images, RGB uint8: reference, current and photometric error (None before step 0),
    and the run's initial image with its unregistered error I − I* (what step 0 will see)."""

    reference: np.ndarray
    initial: np.ndarray
    initial_error: np.ndarray
    current: np.ndarray | None = None
    error: np.ndarray | None = None


@dataclass(frozen=True)
class ViewSource:
    """What one snapshot's display images are made from: the run's initial views, and after step 0
    the current image (a copy) with its registration and the estimator's ``error_image`` (32), which
    runs in the reader's thread and reads only the estimator's template and photometric model."""

    initial: Views
    box: tuple[int, int, int, int]
    image: np.ndarray | None = None
    error_crop: Callable[[np.ndarray], np.ndarray | None] | None = None

    def views(self) -> Views:
        if self.image is None or self.error_crop is None:
            return self.initial
        current = _frozen(to_rgb8(self.image))
        crop = self.error_crop(self.image)
        if crop is None:
            return replace(self.initial, current=current)
        full = error_panel(crop, self.box, self.image.shape)
        return replace(self.initial, current=current, error=_frozen(full))


@dataclass(frozen=True)
class Snapshot:
    """Everything readers may know about the live run at one instant (never mutated)."""

    version: int
    run: int  # increments on every new Simulation (reset / select / non-live change)
    scenario: Scenario
    phase: Phase
    reason: str
    k: int
    playing: bool
    hz: float  # measured loop rate while playing (median of recent steps), 0 when paused
    eps: np.ndarray  # control error (12) of the last step (NaN before step 0)
    rms: float  # RMS grey-level error of the last registration (32) (NaN before step 0)
    t: float  # simulated time of the last step, s (NaN before step 0)
    twist: np.ndarray  # (v, ω) commanded at the last step
    t_err: np.ndarray  # ground truth T_c*c translation, m
    r_err: np.ndarray  # ground truth T_c*c θu, rad
    T_wc: np.ndarray
    links: np.ndarray  # (K, 3) robot chain, world
    feature_box: tuple[int, int, int, int]  # what the method compares: the template for DVS
    p_star: tuple[float, float] | None
    scene: SceneInfo
    source: ViewSource = field(repr=False)
    log: TelemetryLog = field(repr=False)
    n: int = 0  # telemetry rows of this snapshot: log rows [0, n)
    message: str = ""  # the last engine fault, if any
    stepped_at: float = 0.0  # time.perf_counter() of the last step
    notice: str = ""  # what holds the engine before it takes commands (WARM_UP), "" once it does

    def rate(self, now: float | None = None) -> float:
        """Loop rate while playing, Hz: 1 / max(median step interval, time since the last step), so a
        stalled loop reads as slow at once instead of showing its last rate."""
        if self.hz <= 0:
            return 0.0
        since = (time.perf_counter() if now is None else now) - self.stepped_at
        return min(self.hz, 1.0 / since) if since > 0 else self.hz

    @cached_property
    def views(self) -> Views:
        """The display images (made on first use by the reading thread, then kept)."""
        return self.source.views()

    def telemetry(self, since: int = 0, until: int | None = None) -> dict[str, np.ndarray]:
        """Telemetry arrays (dvs_core.sim.telemetry.FIELDS) of steps since..until-1 (to n-1)."""
        return self.log.telemetry(since, self.n if until is None else min(until, self.n)).arrays()


def shipped_scenario(name: Any) -> str:
    """``name`` if it names a shipped scenario, else ValueError.  A selection comes from the network
    (REST, the browser view), and :func:`~dvs_core.scenarios.load_scenario` also reads paths: a
    value is matched against the shipped names only, never looked up on disk, so no file is read
    and the answer does not depend on what exists."""
    names = list_scenarios()
    if isinstance(name, str) and name in names:
        return name
    raise ValueError(f"unknown scenario {name!r:.64}; choose from {', '.join(names)}")


def _frozen(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def _pixel(p: np.ndarray) -> tuple[float, float]:
    return float(p[0]), float(p[1])


def _ro(a: Any) -> np.ndarray:
    """A read-only float copy."""
    return _frozen(np.array(a, dtype=float))


def _initial_views(sim: ClosedLoop, reference: np.ndarray) -> Views:
    """Views of a new run: the image the camera sees at step 0 (rendered with a copy of the run's
    noise generator, so it is that very image) and its error I − I* over what the method compares,
    unregistered."""
    frame = sim.preview()
    return Views(reference, _frozen(to_rgb8(frame.image)), _frozen(unregistered_error(sim, frame.image)))


def _scene_info(sim: ClosedLoop) -> SceneInfo:
    objs = tuple((o.name, o.mesh.copy(), o.texture.copy(), _ro(o.T_wo)) for o in sim.scene.objects)
    return SceneInfo(objs, sim.true_camera, _ro(sim.T_wc_ref), sim.scenario.robot.kind)


@dataclass
class _Command:
    """A queued command: one kind, and the (argument, future) of every request merged into it."""

    kind: CommandKind
    parts: list[tuple[Any, Future]]


class QueueFull(RuntimeError):
    """The engine's command queue is full: retry later (HTTP 429)."""


class EngineStopped(RuntimeError):
    """The engine is not running (not started yet, or closed)."""


class CommandTimeout(TimeoutError):
    """The engine did not take a command in time; the command was dropped, nothing changed (HTTP 503)."""


MERGED: tuple[CommandKind, ...] = ("update", "reset", "start", "pause")  # a repeat joins the pending one


class Engine:
    """Owns and steps the live Simulation at ``rate`` Hz (None: real time 1/dt; 0: flat out).

    Commands are bounded: at most ``max_queue`` pending (then :class:`QueueFull`), a command that
    repeats the last pending one's kind (update, reset, start, pause) is merged into it, and a step
    that is due runs before the next command.  Changes asked for over the network (update, select)
    are validated with :func:`~dvs_core.scenarios.served`: shipped texture names only, bounded cost;
    a select names a shipped scenario (:func:`shipped_scenario`), never a file.  The command timeout
    counts from the end of the warm-up: a command sent during it waits for it, then is applied.

    >>> eng = Engine(load_scenario("plane")); eng.start()
    >>> eng.call("start"); snap = eng.wait(lambda s: s.k >= 10)
    >>> eng.call("update", {"control.lam": 5.0}); eng.close()
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        rate: float | None = None,
        defaults: dict[str, Any] | None = None,
        max_queue: int = 16,
        max_merged: int = 256,
        command_timeout: float = 15.0,
        turn: Callable[[], AbstractContextManager[object]] = contextlib.nullcontext,
        warm_up: bool = True,
    ) -> None:
        if rate is not None and not (np.isfinite(rate) and rate >= 0):
            raise ValueError(f"rate must be None or a finite number >= 0, got {rate!r}")
        if max_queue < 1 or max_merged < 1 or not command_timeout > 0:
            raise ValueError("max_queue, max_merged and command_timeout must be positive")
        self.rate = rate
        self._turn = turn  # each playing step runs inside it: a share of the cores (app.sandbox)
        self._warm = warm_up  # False: the kernels are compiled already in this process (app.sandbox)
        self.defaults = dict(defaults or {})  # overrides applied to every scenario selected later
        self.max_queue, self.max_merged, self.command_timeout = max_queue, max_merged, command_timeout
        self._pending: deque[_Command] = deque()
        self._qcond = threading.Condition()
        self._closing = False
        self._hold: threading.Event | None = None  # set by held(); the loop sets it when it holds
        self._cond = threading.Condition()
        self._thread = threading.Thread(target=self._loop, name="dvs-engine", daemon=True)
        self._playing = False
        self._intervals: deque[float] = deque(maxlen=30)
        self._last_step_t = 0.0
        self._version = 0
        self._run = 0
        self._message = ""
        self._notice = WARM_UP  # from the first snapshot on: nothing is warmed up before start()
        # resolved when the warm-up ends; running, so that no waiter can cancel it for the others
        self._ready: Future[None] = Future()
        self._ready.set_running_or_notify_cancel()
        self._build(scenario)  # in the caller's thread: the engine thread does not run yet

    # ------------------------------------------------------------------ public (any thread)
    @property
    def snapshot(self) -> Snapshot:
        return self._snap

    def start(self) -> None:
        self._thread.start()

    def check(self, kind: CommandKind, arg: Any = None) -> None:
        """Raise the ValueError the engine would reject ``update`` / ``select`` with, now (cheap)."""
        if kind == "update":
            self._updated(self._snap.scenario, arg)
        elif kind == "select":
            self._selected(arg)

    def submit(self, kind: CommandKind, arg: Any = None) -> Future:
        """Queue a command; the Future gives the snapshot after it, or the error that rejected it
        (:class:`QueueFull` when the queue is full).  Cancelling the Future before the engine takes
        the command drops it."""
        fut: Future = Future()
        with self._qcond:
            last = self._pending[-1] if self._pending else None
            if self._closing or not self._thread.is_alive():
                fut.set_exception(EngineStopped("the engine is not running"))
            elif kind in MERGED and last and last.kind == kind and len(last.parts) < self.max_merged:
                last.parts.append((arg, fut))
            elif len(self._pending) >= self.max_queue:
                fut.set_exception(QueueFull(f"{len(self._pending)} engine commands pending; retry later"))
            else:
                self._pending.append(_Command(kind, [(arg, fut)]))
                self._qcond.notify()
        return fut

    @contextlib.contextmanager
    def held(self) -> Iterator[None]:
        """Hold the engine thread for the duration of the block: it ends the command or step under
        way, then neither steps nor takes a command until the block ends (entering waits for that).
        Commands submitted meanwhile queue, merge and time out exactly as behind a slow command:
        what a replay needs (:meth:`replay`), and a test of the queue, without depending on how long
        a command takes."""
        holding = threading.Event()
        with self._qcond:
            if self._hold is not None:
                raise RuntimeError("the engine is held already")
            self._hold = holding
            self._qcond.notify_all()
        try:
            while not holding.wait(0.1):
                if not self._thread.is_alive():
                    raise EngineStopped("the engine is not running")
            yield
        finally:
            with self._qcond:
                self._hold = None
                self._qcond.notify_all()

    def replay(self, fn: Callable[[ClosedLoop], T]) -> T:
        """``fn(sim)`` on the live run's Simulation between the engine's steps and commands (the
        engine held meanwhile): a replay renders with the run's renderer, which must not run beside
        a step (dvs_core.sim.replay).  ValueError while the run plays: pause it first."""
        with self.held():
            if self._playing:
                raise ValueError("the run is playing: pause it (or let it end) to replay it")
            return fn(self.sim)

    def call(self, kind: CommandKind, arg: Any = None, *, timeout: float | None = None) -> Snapshot:
        """Submit and wait; raises what the engine raised (ValueError for a rejected change), or
        :class:`CommandTimeout` — the command dropped — if the engine did not take it within
        ``timeout`` of the end of its warm-up (the warm-up holds every command, and may take a while
        on a fresh clone: it must not drop them)."""
        timeout = self.command_timeout if timeout is None else timeout
        fut = self.submit(kind, arg)
        wait_futures((fut, self._ready), return_when=FIRST_COMPLETED)
        try:
            return fut.result(timeout)
        except FutureTimeout:
            if fut.cancel():
                raise CommandTimeout(self._late(kind, timeout)) from None
            return fut.result()  # the engine is applying it right now: its outcome comes soon

    async def acall(self, kind: CommandKind, arg: Any = None, *, timeout: float | None = None) -> Snapshot:
        """:meth:`call` for an event loop: waits without holding a thread."""
        timeout = self.command_timeout if timeout is None else timeout
        fut = self.submit(kind, arg)
        waiter = asyncio.wrap_future(fut)
        ready = asyncio.wrap_future(self._ready)
        await asyncio.wait({waiter, ready}, return_when=asyncio.FIRST_COMPLETED)
        done, _ = await asyncio.wait({waiter}, timeout=timeout)
        if not done and fut.cancel():
            raise CommandTimeout(self._late(kind, timeout))
        return await waiter

    @staticmethod
    def _late(kind: str, timeout: float) -> str:
        return f"the engine did not take the {kind!r} command within {timeout:g} s; it was dropped"

    def wait(self, predicate: Callable[[Snapshot], bool], *, timeout: float = 60.0) -> Snapshot:
        """Block until a published snapshot satisfies ``predicate`` (TimeoutError otherwise)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while not predicate(self._snap):
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"engine: condition not met within {timeout:g} s")
                self._cond.wait(left)
            return self._snap

    def close(self, timeout: float = 5.0) -> None:
        """Stop the loop after its current step or command; pending commands fail."""
        with self._qcond:
            self._closing = True
            self._qcond.notify()
        if self._thread.is_alive():
            self._thread.join(timeout)

    # ------------------------------------------------------------------ engine thread only
    def _build(self, scenario: Scenario) -> None:
        """A new Simulation (a reset); raises, leaving the old one in place, if it cannot be built."""
        sim = make_simulation(scenario)
        self.sim = sim
        self._run += 1
        self._message = ""
        self._playing = False
        self._intervals.clear()
        self._log = TelemetryLog()
        self._scene = _scene_info(sim)
        self._initial = _initial_views(sim, _frozen(to_rgb8(sim.reference_frame.image)))
        self._initial_of = sim.scenario  # a live change before step 0 (lighting, noise) redoes it
        self._publish()

    def _publish(self) -> None:
        sim = self.sim
        self._log.extend(sim.telemetry.rows[len(self._log) :])
        last = sim.last
        nan6 = np.full(6, np.nan)
        t_err, r_err = sim.ground_truth_pose_error()  # ground truth T_c*c (display only)
        self._version += 1
        snap = Snapshot(
            version=self._version,
            run=self._run,
            scenario=sim.scenario,
            phase=sim.phase,
            reason=sim.reason,
            k=sim.k,
            playing=self._playing,
            hz=1.0 / float(np.median(self._intervals)) if self._playing and self._intervals else 0.0,
            eps=_ro(last.eps if last else nan6),
            rms=float(last.rms) if last else np.nan,
            t=(sim.k - 1) * sim.scenario.dt if last else np.nan,
            twist=_ro(last.twist if last else np.zeros(6)),
            t_err=_ro(t_err),
            r_err=_ro(r_err),
            T_wc=_ro(sim.robot.T_wc),
            links=_ro(np.asarray(sim.robot.link_points(), dtype=float).reshape(-1, 3)),
            feature_box=sim.feature_box,
            p_star=_pixel(sim.controller.p_star) if sim.controller else None,
            scene=self._scene,
            source=self._view_source(),
            log=self._log,
            n=len(self._log),
            message=self._message,
            stepped_at=self._last_step_t,
            notice=self._notice,
        )
        with self._cond:
            self._snap = snap
            self._cond.notify_all()

    def _view_source(self) -> ViewSource:
        sim = self.sim
        if sim.current_frame is None or sim.last is None:
            if sim.scenario is not self._initial_of:
                self._initial = _initial_views(sim, self._initial.reference)
                self._initial_of = sim.scenario
            return ViewSource(self._initial, sim.feature_box)
        return ViewSource(
            self._initial,
            sim.feature_box,
            _frozen(np.array(sim.current_frame.image, dtype=np.float32)),
            functools.partial(sim.error_crop, info=sim.last),
        )

    def _updated(self, current: Scenario, overrides: Any) -> Scenario:
        if not isinstance(overrides, dict) or not overrides:
            raise ValueError("update: expected a non-empty dict of dotted scenario keys")
        return current.with_overrides(overrides, context=served(current))

    def _selected(self, arg: Any) -> Scenario:
        name, overrides = arg
        # the session's own --set (defaults) are trusted; the request's overrides are not
        base = load_scenario(shipped_scenario(name)).with_overrides(self.defaults)
        return base.with_overrides(overrides or {}, context=served(base))

    def _apply(self, overrides: dict[str, Any]) -> None:
        """Live keys change the running loop; any other key defines a new run (reset)."""
        new = self._updated(self.sim.scenario, overrides)  # validates everything first
        if all(k.startswith(LIVE_PREFIXES) for k in overrides):
            self.sim.update(overrides)
            self._publish()
        else:
            self._build(new)

    def _handle(self, kind: CommandKind, arg: Any) -> None:
        """Apply one command; a build or a step publishes with fresh views, the rest without."""
        if kind == "start":
            if not self.sim.active:
                self._build(self.sim.scenario)
            self._playing = True
            self._intervals.clear()
            self._last_step_t = 0.0  # the first step is due now and measures no interval
            self._publish()
        elif kind == "pause":
            self._playing = False
            self._publish()
        elif kind == "step":
            self._playing = False
            if not self.sim.active:
                raise ValueError(f"the run has finished ({self.sim.phase}); reset to run again")
            self._step()
        elif kind == "reset":
            self._build(self.sim.scenario)
        elif kind == "update":
            self._apply(arg)
        elif kind == "select":
            self._build(self._selected(arg))
        else:
            raise ValueError(f"unknown engine command {kind!r}")

    def _run_command(self, cmd: _Command) -> None:
        """Run a (merged) command for the requests still waiting; a cancelled one is dropped."""
        parts = [(arg, fut) for arg, fut in cmd.parts if fut.set_running_or_notify_cancel()]
        if not parts:
            return
        if cmd.kind == "update":  # merged live updates: later keys win, as if applied in turn
            arg: Any = {k: v for a, _ in parts for k, v in (a if isinstance(a, dict) else {}).items()}
        else:
            arg = parts[-1][0]
        try:
            self._handle(cmd.kind, arg)
        except Exception as exc:  # rejected: nothing changed; the callers get the reason
            for _, fut in parts:
                fut.set_exception(exc)
        else:
            for _, fut in parts:
                fut.set_result(self._snap)

    def _step(self) -> None:
        t = time.perf_counter()
        if self._playing and self._last_step_t:
            self._intervals.append(t - self._last_step_t)
        self._last_step_t = t
        try:
            self.sim.step()
        except Exception as exc:  # a fault of the library: keep serving, report it, stop playing
            traceback.print_exc(file=sys.stderr)
            self._message = f"step {self.sim.k} failed: {type(exc).__name__}: {exc}"
            self._playing = False
        if not self.sim.active:
            self._playing = False
        self._publish()

    def _period(self) -> float:
        rate = 1.0 / self.sim.scenario.dt if self.rate is None else self.rate
        return 0.0 if rate == 0 else 1.0 / rate

    def _next_step_in(self) -> float | None:
        """Seconds until the next step is due (0: due now), None while paused."""
        if not self._playing:
            return None
        return max(0.0, self._last_step_t + self._period() - time.perf_counter())

    def _take(self) -> _Command | None:
        """The next command, waiting for one at most until the next step is due."""
        with self._qcond:
            wait = self._next_step_in()
            if not self._pending and not self._closing and wait != 0.0:
                self._qcond.wait(wait)
            if self._hold is not None:  # asked to hold while waiting: hold before anything else
                return None
            return self._pending.popleft() if self._pending and not self._closing else None

    def _hold_if_asked(self) -> None:
        """While :meth:`held` holds the engine: say so, then wait for the end of its block."""
        with self._qcond:
            while self._hold is not None and not self._closing:
                self._hold.set()
                self._qcond.wait()

    def _warm_up(self) -> None:
        """Compile the estimator's numba kernels (or load them from numba's cache) before the first
        Start rather than inside it, where the view would sit at "ready (playing) · step 0" with no
        word of why and commands would time out behind it: one step of a throwaway Simulation of the
        live scenario runs what the live run's first step will (registration, its checks, the
        control law).  The live Simulation is not touched.  A failure is only printed: the live run's
        first step meets it again and reports it as its own fault."""
        try:
            if self._warm:
                make_simulation(self.sim.scenario).step()
        except Exception:
            traceback.print_exc(file=sys.stderr)
        finally:
            self._notice = ""
            self._publish()
            self._ready.set_result(None)

    def _loop(self) -> None:
        """The warm-up, then one command at a time, each step that is due first (a flood of commands
        cannot starve it)."""
        try:
            self._warm_up()
            while not self._closing:
                self._hold_if_asked()
                if self._next_step_in() == 0.0:
                    with self._turn():
                        self._step()
                cmd = self._take()
                if cmd is not None:
                    self._run_command(cmd)
        finally:
            self._playing = False
            with self._qcond:
                pending, self._pending = list(self._pending), deque()
            for cmd in pending:
                for _, fut in cmd.parts:
                    if fut.set_running_or_notify_cancel():
                        fut.set_exception(EngineStopped("the engine stopped"))
