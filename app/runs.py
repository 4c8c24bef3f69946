"""Scripted (headless) runs beside the live one: each its own Simulation in its own worker thread.

Bounded: at most ``max_active`` runs at a time (more → :class:`Busy`, HTTP 429) and at most
``max_stored`` records kept (more → :class:`Full`, HTTP 409: delete some first).  A run can be
cancelled and removed at any time; the worker checks between steps.
"""

from __future__ import annotations

import io
import itertools
import threading
import time
import traceback
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

from dvs_core.scenarios import Scenario
from dvs_core.sim import RunResult, Simulation

Status = Literal["running", "done", "failed", "cancelled"]
FigureName = Literal["figure", "errors"]  # paper_figure (Fig. 2 layout), error_figure (Fig. 3 (f)-(g) style)
FIGURES: tuple[FigureName, ...] = get_args(FigureName)
_PLOT_LOCK = threading.Lock()  # matplotlib's pyplot state is not thread-safe


class Busy(RuntimeError):
    """Too many scripted runs in progress."""


class Full(RuntimeError):
    """Too many stored results."""


class NotReady(RuntimeError):
    """The run has no result yet."""


@dataclass
class RunRecord:
    """What is known about one scripted run (written by its worker, read under the manager's lock)."""

    id: str
    scenario: Scenario
    status: Status = "running"
    step: int = 0
    created: float = field(default_factory=time.time)
    error: str = ""
    result: RunResult | None = None
    cancel: threading.Event = field(default_factory=threading.Event)
    figures: dict[str, bytes] = field(default_factory=dict)

    def describe(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "scenario": self.scenario.name,
            "status": self.status,
            "step": self.step,
            "max_steps": self.scenario.stop.max_steps,
            "created": self.created,
            "error": self.error,
            "summary": self.result.summary() if self.result is not None else None,
        }


class RunManager:
    def __init__(self, *, max_active: int = 2, max_stored: int = 20) -> None:
        if max_active < 1 or max_stored < max_active:
            raise ValueError(f"need 1 <= max_active <= max_stored, got {max_active}, {max_stored}")
        self.max_active, self.max_stored = max_active, max_stored
        self._runs: dict[str, RunRecord] = {}
        self._working: dict[str, threading.Thread] = {}  # workers still stepping (a deleted run too)
        self._lock = threading.Lock()
        self._ids = itertools.count(1)

    def submit(self, scenario: Scenario) -> RunRecord:
        with self._lock:
            active = len(self._working)
            if active >= self.max_active:
                raise Busy(f"{active} scripted runs in progress (limit {self.max_active}); retry later")
            if len(self._runs) >= self.max_stored:
                raise Full(
                    f"{len(self._runs)} results stored (limit {self.max_stored}); DELETE /runs/{{id}} first"
                )
            rec = RunRecord(f"r{next(self._ids)}", scenario)
            self._runs[rec.id] = rec
            worker = threading.Thread(target=self._work, args=(rec,), name=f"dvs-run-{rec.id}", daemon=True)
            self._working[rec.id] = worker
        worker.start()
        return rec

    def _work(self, rec: RunRecord) -> None:
        try:
            self._step_through(rec)
        finally:
            with self._lock:
                self._working.pop(rec.id, None)

    def _step_through(self, rec: RunRecord) -> None:
        try:
            sim = Simulation(rec.scenario)
            while sim.active and not rec.cancel.is_set():
                sim.step()
                rec.step = sim.k
            if rec.cancel.is_set():
                sim.stop("cancelled")
            result = sim.result()
        except Exception as exc:
            traceback.print_exc()
            with self._lock:
                rec.status, rec.error = "failed", f"{type(exc).__name__}: {exc}"
            return
        with self._lock:
            rec.result = result
            rec.status = "cancelled" if rec.cancel.is_set() else "done"

    def get(self, run_id: str) -> RunRecord:
        with self._lock:
            if run_id not in self._runs:
                raise KeyError(f"no scripted run {run_id!r}")
            return self._runs[run_id]

    def records(self) -> list[RunRecord]:
        with self._lock:
            return list(self._runs.values())

    def delete(self, run_id: str) -> None:
        """Cancel (if running) and forget a run."""
        with self._lock:
            rec = self._runs.pop(run_id, None)
        if rec is None:
            raise KeyError(f"no scripted run {run_id!r}")
        rec.cancel.set()

    def figure(self, run_id: str, name: str) -> bytes:
        """PNG of a finished run's figure ``name`` (one of FIGURES), rendered once and cached."""
        rec = self.get(run_id)
        if name not in FIGURES:
            raise KeyError(f"no figure {name!r}; choose from {', '.join(FIGURES)}")
        if rec.result is None:
            raise NotReady(f"run {run_id} has no result yet (status {rec.status})")
        if name not in rec.figures:
            import matplotlib.pyplot as plt

            from dvs_core.sim.figures import error_figure, paper_figure

            make = {"figure": paper_figure, "errors": error_figure}[name]
            with _PLOT_LOCK:
                fig = make(rec.result)
                buf = io.BytesIO()
                fig.savefig(buf, format="png", bbox_inches="tight")
                plt.close(fig)
            rec.figures[name] = buf.getvalue()
        return rec.figures[name]

    def close(self, timeout: float = 2.0) -> None:
        """Cancel every run and wait (at most ``timeout`` s in all) for the workers to stop."""
        for rec in self.records():
            rec.cancel.set()
        with self._lock:
            workers = list(self._working.values())
        deadline = time.monotonic() + timeout
        for w in workers:
            w.join(max(0.0, deadline - time.monotonic()))
