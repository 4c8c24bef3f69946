"""Scripted (headless) runs beside the live one: each its own Simulation in its own worker thread.

Bounded: at most ``max_active`` runs at a time (more → :class:`Busy`, HTTP 429) and at most
``max_stored`` records kept (more → :class:`Full`, HTTP 409: delete some first; nothing is evicted
without a word).  A run can be cancelled and removed at any time; the worker checks between steps.

Given a ``data_dir``, runs are kept in an :class:`~app.run_store.RunStore` there: a finished run's
summary, telemetry and figures are written before it shows as done, a new manager on the same folder
serves them unchanged, and a run a crash or a stop cut short shows as ``interrupted``.  Without one,
results live in memory only.
"""

from __future__ import annotations

import io
import itertools
import json
import sys
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np

from dvs_core.scenarios import Scenario
from dvs_core.sim import RunResult, Simulation

from .run_store import DONE, RunStore, StoredRun

Status = Literal["running", "done", "failed", "cancelled", "interrupted"]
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
    overrides: dict[str, Any] = field(default_factory=dict)
    summary: dict[str, Any] | None = None
    finished: float | None = None
    stored: bool = False  # its artefacts are in the manager's store (``result`` may be None then)

    @property
    def has_result(self) -> bool:
        return self.result is not None or self.stored

    def describe(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "scenario": self.scenario.name,
            "status": self.status,
            "step": self.step,
            "max_steps": self.scenario.stop.max_steps,
            "created": self.created,
            "error": self.error,
            "summary": self.summary,
            "finished": self.finished,
            "stored": self.stored,
            "overrides": self.overrides,
        }

    @classmethod
    def from_store(cls, row: StoredRun) -> RunRecord:
        return cls(
            row.id,
            Scenario.model_validate(row.scenario),
            status=row.status,  # type: ignore[arg-type]  # written by this module
            step=row.step,
            created=row.created,
            error=row.reason,
            overrides=row.request.get("overrides", {}),
            summary=row.summary,
            finished=row.finished,
            stored=row.status == DONE,
        )


def _canonical(summary: dict[str, Any]) -> dict[str, Any]:
    """The summary as its JSON reads back (numpy scalars → floats), the same before and after a restart."""
    return json.loads(json.dumps(summary, default=float))


def render_figure(result: RunResult, name: str) -> bytes:
    """PNG bytes of figure ``name`` (one of FIGURES) of ``result``."""
    import matplotlib.pyplot as plt

    from dvs_core.sim.figures import error_figure, paper_figure

    make = {"figure": paper_figure, "errors": error_figure}[name]
    with _PLOT_LOCK:
        fig = make(result)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", bbox_inches="tight")
        plt.close(fig)
    return buf.getvalue()


class RunManager:
    """Scripted runs, in memory or (``data_dir``) in a :class:`RunStore` there.

    ``max_stored`` is the retention: a count of records kept (finished, failed, interrupted or
    running); at the limit a new run is refused (:class:`Full`) until some are deleted."""

    def __init__(self, *, max_active: int = 2, max_stored: int = 20, data_dir: Path | None = None) -> None:
        if max_active < 1 or max_stored < max_active:
            raise ValueError(
                f"need 1 <= concurrent runs ({max_active}) <= stored runs (--max-stored {max_stored})"
            )
        self.max_active, self.max_stored = max_active, max_stored
        self.store = RunStore(data_dir) if data_dir is not None else None
        self._runs: dict[str, RunRecord] = {}
        for row in self.store.rows() if self.store is not None else ():
            try:
                self._runs[row.id] = RunRecord.from_store(row)
            except ValueError as exc:  # e.g. a scenario field this version no longer has
                print(
                    f"dvs: stored run {row.id} left out, its scenario does not load: {exc}".splitlines()[0],
                    file=sys.stderr,
                )
        self._working: dict[str, threading.Thread] = {}  # workers still stepping (a deleted run too)
        self._lock = threading.Lock()
        self._ids = itertools.count(1)

    def submit(self, scenario: Scenario, overrides: dict[str, Any] | None = None) -> RunRecord:
        """Start a run of ``scenario`` (``overrides``: what the request changed, kept with the record)."""
        with self._lock:
            active = len(self._working)
            if active >= self.max_active:
                raise Busy(f"{active} scripted runs in progress (limit {self.max_active}); retry later")
            if len(self._runs) >= self.max_stored:
                raise Full(
                    f"{len(self._runs)} results stored (limit {self.max_stored}, set by `dvs serve "
                    "--max-stored N`); DELETE /runs/{id} first"
                )
            created = time.time()
            run_id = (
                self.store.new_run(scenario.model_dump(mode="json"), {"overrides": overrides or {}}, created)
                if self.store is not None
                else f"r{next(self._ids)}"
            )
            rec = RunRecord(run_id, scenario, created=created, overrides=dict(overrides or {}))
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
            summary = _canonical(result.summary())
            finished = None if rec.cancel.is_set() else self._keep(rec, result, summary)
        except Exception as exc:
            traceback.print_exc()
            with self._lock:
                rec.status, rec.error = "failed", f"{type(exc).__name__}: {exc}"
                rec.finished = time.time()
            if self.store is not None:
                self.store.end(rec.id, "failed", rec.error)
            return
        with self._lock:
            rec.stored = finished is not None
            rec.result = None if rec.stored else result  # a stored result is read back from the store
            rec.summary, rec.finished = summary, finished or time.time()
            rec.status = "cancelled" if rec.cancel.is_set() and not rec.stored else DONE

    def _keep(self, rec: RunRecord, result: RunResult, summary: dict[str, Any]) -> float | None:
        """Write a finished run to the store (figures rendered now, so they are the same bytes later);
        the time it was marked done, or None without a store or when the run was deleted meanwhile."""
        if self.store is None:
            return None
        figures: dict[str, bytes] = {name: render_figure(result, name) for name in FIGURES}
        return self.store.finish(
            rec.id, status="done", step=rec.step, summary=summary, arrays=result.arrays, figures=figures
        )

    def get(self, run_id: str) -> RunRecord:
        with self._lock:
            if run_id not in self._runs:
                raise KeyError(f"no scripted run {run_id!r}")
            return self._runs[run_id]

    def records(self) -> list[RunRecord]:
        with self._lock:
            return list(self._runs.values())

    def delete(self, run_id: str) -> None:
        """Cancel (if running) and forget a run (with a store: its row and its folder)."""
        with self._lock:
            rec = self._runs.pop(run_id, None)
        if rec is None:
            raise KeyError(f"no scripted run {run_id!r}")
        rec.cancel.set()
        if self.store is not None:
            self.store.delete(rec.id)

    def _finished(self, run_id: str) -> RunRecord:
        rec = self.get(run_id)
        if not rec.has_result:
            raise NotReady(f"run {run_id} has no result yet (status {rec.status})")
        return rec

    def arrays(self, run_id: str) -> dict[str, np.ndarray]:
        """The telemetry arrays of a finished run (read from the store for a stored one)."""
        rec = self._finished(run_id)
        if rec.result is not None:
            return rec.result.arrays
        assert self.store is not None  # has_result without a result: stored
        try:
            return self.store.arrays(rec.id)
        except FileNotFoundError:  # deleted meanwhile
            raise KeyError(f"no scripted run {run_id!r}") from None

    def figure(self, run_id: str, name: str) -> bytes:
        """PNG of a finished run's figure ``name`` (one of FIGURES): read from the store for a stored
        run (not kept in memory: the store may hold many), else rendered once and cached."""
        if name not in FIGURES:
            raise KeyError(f"no figure {name!r}; choose from {', '.join(FIGURES)}")
        rec = self._finished(run_id)
        if rec.result is None:
            assert self.store is not None  # has_result without a result: stored
            try:
                return self.store.figure(rec.id, name)
            except FileNotFoundError:  # deleted meanwhile
                raise KeyError(f"no scripted run {run_id!r}") from None
        if name not in rec.figures:
            rec.figures[name] = render_figure(rec.result, name)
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
        if self.store is not None:
            self.store.close()
