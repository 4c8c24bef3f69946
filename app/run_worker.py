"""The processes that step scripted runs (app.runs): one per busy worker slot, started fresh (spawn)
and kept for the next run, each taking one run at a time over a pipe.

Why processes: a run is Python between its numba kernels, so two runs in threads of one process take
turns on the interpreter's lock and step no faster than one; in processes, ``dvs serve --workers N``
runs N at once.  Why spawn, not fork: a server's threads could leave a lock held in a forked child.

    parent → child   ("run", scenario JSON, render figures?)   ("cancel",)
    child → parent   ("step", k) on the first step, then at most every REPORT_S
                     ("done", Outcome)   ("error", "Type: message")

A child ends when its pipe closes: the server stopped, or was killed.
"""

from __future__ import annotations

import json
import multiprocessing
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from typing import Any

from dvs_core.scenarios import Scenario
from dvs_core.sim import RunResult, make_simulation

from .run_figures import FIGURES, render_figure

REPORT_S = 0.1  # how often a child says how far its run is (the REST record's ``step``)


class RunFailed(RuntimeError):
    """The run raised in its worker (the message names the exception)."""


@dataclass(frozen=True)
class Outcome:
    """A run's end, as its worker sends it back."""

    result: RunResult
    summary: dict[str, Any]  # as its JSON reads back (numpy scalars → floats): the same after a restart
    cancelled: bool
    figures: dict[str, bytes] = field(default_factory=dict)  # when asked for, rendered in the worker


def _serve(conn: Connection) -> None:
    """A child's loop: one run per message until the pipe closes."""
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg[0] != "run":
            continue  # a cancel that came after its run ended
        try:
            outcome = _run(conn, msg[1], msg[2])
        except (EOFError, OSError):  # the parent is gone
            return
        except Exception as exc:
            traceback.print_exc()
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
            continue
        conn.send(("done", outcome))


def _run(conn: Connection, scenario_json: str, figures: bool) -> Outcome:
    sim = make_simulation(Scenario.model_validate_json(scenario_json))
    reported, cancelled = 0.0, False
    while sim.active and not cancelled:
        sim.step()
        if sim.k == 1 or time.monotonic() - reported >= REPORT_S:
            conn.send(("step", sim.k))
            reported = time.monotonic()
        cancelled = conn.poll() and conn.recv()[0] == "cancel"
    if cancelled:
        sim.stop("cancelled")
    result = sim.result()
    summary = json.loads(json.dumps(result.summary(), default=float))
    drawn: dict[str, bytes] = {}
    if figures and not cancelled:
        drawn = {name: render_figure(result, name) for name in FIGURES}
    return Outcome(result, summary, cancelled, drawn)


class Worker:
    """One child process and its pipe; :meth:`run` is called by one thread at a time."""

    def __init__(self) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_serve, args=(child,), name="dvs-run-worker", daemon=True)
        self.process.start()
        child.close()

    @property
    def alive(self) -> bool:
        return self.process.is_alive() and not self._conn.closed

    def run(
        self, scenario: Scenario, *, figures: bool, on_step: Callable[[int], None], cancel: threading.Event
    ) -> Outcome:
        """Run ``scenario`` to its end (or until ``cancel`` is set); :class:`RunFailed` if it raised,
        RuntimeError if the process died under it."""
        self._conn.send(("run", scenario.model_dump_json(), figures))
        asked_to_stop = False
        while True:
            if cancel.is_set() and not asked_to_stop:
                self._conn.send(("cancel",))
                asked_to_stop = True
            try:
                ready = self._conn.poll(0.05)
                msg = self._conn.recv() if ready else None
            except (EOFError, OSError):
                msg = None
                ready = True
            if msg is None:
                if ready or not self.process.is_alive():
                    self.close(0)
                    raise RuntimeError(f"the worker process ended (exit code {self.process.exitcode})")
                continue
            if msg[0] == "step":
                on_step(msg[1])
            elif msg[0] == "done":
                return msg[1]
            else:
                raise RunFailed(msg[1])

    def close(self, timeout: float) -> None:
        """End the child: its pipe closed, then (if it has not ended within ``timeout`` s) killed."""
        self._conn.close()
        self.process.join(timeout)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(5)
