"""Scripted (headless) runs beside the live one: each its own Simulation in a worker process
(app.run_worker), driven by a thread of this one.

A queue, not a wall: at most ``max_active`` runs step at a time, the others wait ``queued`` (with
their position) and start in order as workers free up; a batch is queued in one piece, all or none.
The limits say no at submission, never by evicting anything: the queue's length (:class:`Busy`,
HTTP 429), the records kept in memory (``max_stored``, :class:`Full`, 409) and the store's disk quota
(:class:`OverQuota`, 507).  Runs older than ``max_age_s`` are removed, each removal said on stderr.

Given a ``data_dir``, runs are kept in an :class:`~app.run_store.RunStore` there: a finished run's
summary, telemetry, figures and provenance (app.provenance) are written before it shows as done, a
new manager on the same folder serves them unchanged and runs the ones still queued, and a run a
crash or a stop cut short shows as ``interrupted``.  Without one, results live in memory only.

The workers are spawned, so a script that makes a manager (or a Demo) does it under
``if __name__ == "__main__":``, as multiprocessing asks.
"""

from __future__ import annotations

import itertools
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from dvs_core.scenarios import Scenario
from dvs_core.sim import RunResult

from .provenance import machine, seeds
from .run_figures import FIGURES, FigureName
from .run_store import DONE, RunStore, StoredRun
from .run_worker import Outcome, RunFailed, Worker

__all__ = ["FIGURES", "FigureName", "RunManager", "RunRecord", "select"]

Status = Literal["queued", "running", "done", "failed", "cancelled", "interrupted"]
MAX_QUEUED = 10_000  # runs waiting at once: a bound on what one client can make the server hold


class Busy(RuntimeError):
    """The queue is full."""


class Full(RuntimeError):
    """Too many stored results."""


class OverQuota(Full):
    """The store's disk quota is reached."""


class NotReady(RuntimeError):
    """The run has no result yet."""


@dataclass
class RunRecord:
    """What is known about one scripted run (written by its worker, read under the manager's lock)."""

    id: str
    scenario: Scenario
    status: Status = "queued"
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
    started: float | None = None
    machine: dict[str, Any] | None = None  # app.provenance.machine() of the process that ran it
    batch: str | None = None

    @property
    def has_result(self) -> bool:
        return self.result is not None or self.stored

    def provenance(self) -> dict[str, Any] | None:
        """What produced the result: software, machine, seeds and times (None before it starts)."""
        if self.machine is None or self.started is None:
            return None
        return {
            **self.machine,
            "seeds": seeds(self.scenario),
            "queued_s": round(self.started - self.created, 3),
            "wall_s": None if self.finished is None else round(self.finished - self.started, 3),
        }

    def describe(self, position: int | None = None) -> dict[str, Any]:
        """The record as the REST API shows it (``position``: its place in the queue, 1 = next)."""
        return {
            "id": self.id,
            "scenario": self.scenario.name,
            "status": self.status,
            "position": position,
            "step": self.step,
            "max_steps": self.scenario.stop.max_steps,
            "created": self.created,
            "started": self.started,
            "error": self.error,
            "summary": self.summary,
            "finished": self.finished,
            "stored": self.stored,
            "overrides": self.overrides,
            "batch": self.batch,
            "provenance": self.provenance(),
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
            started=row.started,
            machine=row.provenance,
            batch=row.batch,
        )


class RunManager:
    """Scripted runs, in memory or (``data_dir``) in a :class:`RunStore` there.

    Retention: ``max_stored`` records at most (None: no count), ``quota_bytes`` of store on disk
    (None: no quota), runs ended more than ``max_age_s`` ago removed (None: kept).  Queued runs start
    once :meth:`start` has been called (a store's queued runs resume then).  ``figures``: the workers
    draw each run's FIGURES as it ends (a request for them never waits on matplotlib); off for runs
    whose figures nobody asks for (a comparison's variants).  ``store_type``: the store's class (one
    with tables of its own, app.comparison_store).  ``on_result(record, result)`` is called in the
    run's thread with the whole result of every run that ends done, before the record says so."""

    def __init__(
        self,
        *,
        max_active: int = 2,
        max_stored: int | None = 20,
        data_dir: Path | None = None,
        quota_bytes: int | None = None,
        max_age_s: float | None = None,
        max_queued: int = MAX_QUEUED,
        figures: bool = True,
        store_type: type[RunStore] = RunStore,
        on_result: Callable[[RunRecord, RunResult], None] | None = None,
    ) -> None:
        if max_active < 1 or (max_stored is not None and max_stored < 1):
            raise ValueError(
                f"need concurrent runs ({max_active}) and stored runs (--max-stored {max_stored}) ≥ 1"
            )
        if data_dir is None and quota_bytes is not None:
            raise ValueError("a disk quota needs a data folder (--data DIR)")
        self.max_active, self.max_stored, self.max_queued = max_active, max_stored, max_queued
        self.quota_bytes, self.max_age_s, self.figures = quota_bytes, max_age_s, figures
        self.on_result = on_result
        self.store = store_type(data_dir) if data_dir is not None else None
        self._runs: dict[str, RunRecord] = {}
        self._queue: deque[RunRecord] = deque()
        for row in self.store.rows() if self.store is not None else ():
            assert self.store is not None
            try:
                rec = self._runs[row.id] = RunRecord.from_store(row)
            except ValueError as exc:  # e.g. a scenario field this version no longer has
                reason = f"its scenario does not load: {exc}".splitlines()[0]
                print(f"dvs: stored run {row.id} left out, {reason}", file=sys.stderr)
                if row.status == "queued":
                    self.store.end(row.id, "failed", reason)
                continue
            if rec.status == "queued":
                self._queue.append(rec)
        self._working: dict[str, threading.Thread] = {}  # runs still stepping (a deleted run too)
        self._idle: list[Worker] = []  # worker processes between runs
        self._lock = threading.Lock()
        self._ids = itertools.count(1)
        self._open = False

    def start(self) -> None:
        """Remove what is past its age, then start the queued runs (in order)."""
        machine()  # read once here (a git call), not under the lock when the first run starts
        with self._lock:
            self._open = True
            self._expire()
            self._pump()

    def submit(self, scenario: Scenario, overrides: dict[str, Any] | None = None) -> RunRecord:
        """Queue a run of ``scenario`` (``overrides``: what the request changed, kept with the record)."""
        return self.submit_many([(scenario, overrides or {})])[0][0]

    def submit_many(
        self, runs: list[tuple[Scenario, dict[str, Any]]], *, batch: bool = False
    ) -> tuple[list[RunRecord], str | None]:
        """Queue ``runs`` — (scenario, overrides) pairs — all or none, in order; their records and,
        with ``batch``, the id that names them together."""
        with self._lock:
            self._expire()
            self._check_room(len(runs))
            created = time.time()
            if self.store is not None:
                rows = [(sc.model_dump(mode="json"), {"overrides": ov}) for sc, ov in runs]
                ids, batch_id = self.store.new_runs(rows, created, batch=batch)
            else:
                ids = [f"r{next(self._ids)}" for _ in runs]
                batch_id = f"b{ids[0][1:]}" if batch and ids else None
            recs = [
                RunRecord(run_id, sc, created=created, overrides=dict(ov), batch=batch_id)
                for run_id, (sc, ov) in zip(ids, runs, strict=True)
            ]
            for rec in recs:
                self._runs[rec.id] = rec
                self._queue.append(rec)
            self._pump()
        return recs, batch_id

    def _check_room(self, n: int) -> None:
        """Refuse ``n`` more runs (under the lock) when they would pass a limit."""
        if len(self._queue) + n > self.max_queued:
            raise Busy(
                f"{len(self._queue)} runs queued and {n} more asked (limit {self.max_queued}); retry later"
            )
        if self.max_stored is not None and len(self._runs) + n > self.max_stored:
            raise Full(
                f"{len(self._runs)} results stored and {n} more asked (limit {self.max_stored}, set by "
                "`dvs serve --max-stored N`); DELETE /runs/{id} first"
            )
        if self.store is not None and self.quota_bytes is not None:
            used = self.store.used_bytes()
            if used >= self.quota_bytes:
                raise OverQuota(self._over_quota(used))

    def _over_quota(self, used: int) -> str:
        assert self.store is not None and self.quota_bytes is not None
        return (
            f"the run store {self.store.folder} holds {used / 1e6:.1f} MB (quota "
            f"{self.quota_bytes / 1e6:.1f} MB, set by `dvs serve --quota MB`); DELETE /runs/{{id}} first"
        )

    def _expire(self) -> None:
        """Remove (under the lock) the runs that ended more than ``max_age_s`` ago, saying so."""
        if self.max_age_s is None:
            return
        cutoff = time.time() - self.max_age_s
        old = [
            r.id
            for r in self._runs.values()
            if r.status not in ("queued", "running") and r.finished is not None and r.finished < cutoff
        ]
        for run_id in old:
            del self._runs[run_id]
            if self.store is not None:
                self.store.delete(run_id)
        if old:
            days = self.max_age_s / 86400
            named = ", ".join(old[:10]) + (f" and {len(old) - 10} more" if len(old) > 10 else "")
            print(
                f"dvs: removed {len(old)} scripted runs that ended more than {days:g} days ago "
                f"(--max-age {days:g}): {named}",
                file=sys.stderr,
                flush=True,
            )

    def _pump(self) -> None:
        """Start queued runs (under the lock) while workers are free."""
        while self._open and self._queue and len(self._working) < self.max_active:
            rec = self._queue.popleft()
            rec.status, rec.started, rec.machine = "running", time.time(), machine()
            worker = threading.Thread(target=self._work, args=(rec,), name=f"dvs-run-{rec.id}", daemon=True)
            self._working[rec.id] = worker
            worker.start()

    def _work(self, rec: RunRecord) -> None:
        try:
            self._step_through(rec)
        finally:
            with self._lock:
                self._working.pop(rec.id, None)
                self._pump()

    def _begin(self, rec: RunRecord) -> bool:
        """Mark ``rec``'s row running (False: it cannot start, and it is marked failed)."""
        if self.store is None:
            return True
        assert rec.started is not None and rec.machine is not None  # set by _pump
        self.store.start(rec.id, rec.started, rec.machine)
        if self.quota_bytes is not None and (used := self.store.used_bytes()) >= self.quota_bytes:
            self._fail(rec, self._over_quota(used))
            return False
        return True

    def _fail(self, rec: RunRecord, reason: str) -> None:
        with self._lock:
            rec.status, rec.error, rec.finished = "failed", reason, time.time()
        if self.store is not None:
            self.store.end(rec.id, "failed", reason)

    def _worker(self) -> Worker:
        while True:
            with self._lock:
                worker = self._idle.pop() if self._idle else None
            if worker is None:
                return Worker()  # spawned on first need, then kept for the next run
            if worker.alive:
                return worker
            worker.close(0.0)  # died between runs: reaped, and another one taken

    def _step_through(self, rec: RunRecord) -> None:
        if not self._begin(rec):
            return
        worker = self._worker()
        try:
            outcome = worker.run(
                rec.scenario,
                figures=self.figures,
                on_step=lambda k: setattr(rec, "step", k),
                cancel=rec.cancel,
            )
            rec.step = outcome.result.steps
            finished = None if outcome.cancelled else self._keep(rec, outcome.result, outcome)
        except (RunFailed, RuntimeError) as exc:
            self._fail(rec, str(exc) if isinstance(exc, RunFailed) else f"RuntimeError: {exc}")
            return
        finally:
            with self._lock:
                kept = worker.alive and self._open
                if kept:
                    self._idle.append(worker)
            if not kept:
                worker.close(1.0)
        if self.on_result is not None and not outcome.cancelled:
            self.on_result(rec, outcome.result)
        with self._lock:
            rec.stored = finished is not None
            rec.result = None if rec.stored else outcome.result  # a stored one is read from the store
            rec.figures = {} if rec.stored else dict(outcome.figures)
            rec.summary, rec.finished = outcome.summary, finished or time.time()
            rec.status = "cancelled" if outcome.cancelled and not rec.stored else DONE

    def _keep(self, rec: RunRecord, result: RunResult, outcome: Outcome) -> float | None:
        """Write a finished run to the store (its figures drawn by the worker, so they are the same
        bytes later); the time it was marked done, or None without a store or when the run was
        deleted meanwhile."""
        if self.store is None:
            return None
        return self.store.finish(
            rec.id,
            status="done",
            step=rec.step,
            summary=outcome.summary,
            arrays=result.arrays,
            figures=outcome.figures,
        )

    def get(self, run_id: str) -> RunRecord:
        with self._lock:
            if run_id not in self._runs:
                raise KeyError(f"no scripted run {run_id!r}")
            return self._runs[run_id]

    def records(self) -> list[RunRecord]:
        with self._lock:
            return list(self._runs.values())

    def described(self, recs: list[RunRecord]) -> list[dict[str, Any]]:
        """``recs`` as the REST API shows them, with their places in the queue."""
        with self._lock:
            places = {r.id: i for i, r in enumerate(self._queue, start=1)}
            return [r.describe(places.get(r.id)) for r in recs]

    def usage(self) -> dict[str, Any]:
        """The queue, the workers and the retention, as ``GET /runs/store`` shows them."""
        with self._lock:
            counts: dict[str, int] = {}
            for r in self._runs.values():
                counts[r.status] = counts.get(r.status, 0) + 1
            queued, active = len(self._queue), len(self._working)
        return {
            "folder": None if self.store is None else str(self.store.folder),
            "used_bytes": None if self.store is None else self.store.used_bytes(),
            "quota_bytes": self.quota_bytes,
            "max_age_days": None if self.max_age_s is None else self.max_age_s / 86400,
            "max_stored": self.max_stored,
            "max_active": self.max_active,
            "max_queued": self.max_queued,
            "active": active,
            "queued": queued,
            "by_status": counts,
        }

    def delete(self, run_id: str) -> None:
        """Cancel (if running), unqueue (if queued) and forget a run (with a store: its row and its
        folder)."""
        with self._lock:
            rec = self._runs.pop(run_id, None)
            if rec is not None and rec.status == "queued":
                self._queue.remove(rec)
        if rec is None:
            raise KeyError(f"no scripted run {run_id!r}")
        rec.cancel.set()
        if self.store is not None:
            self.store.delete(rec.id)

    def cancel(self, run_id: str, reason: str) -> None:
        """End a queued run as cancelled with ``reason`` (kept, unlike :meth:`delete`), or stop a
        running one."""
        with self._lock:
            rec = self._runs[run_id]
            queued = rec.status == "queued"
            if queued:
                self._queue.remove(rec)
                rec.status, rec.error, rec.finished = "cancelled", reason, time.time()
        rec.cancel.set()
        if queued and self.store is not None:
            self.store.end(rec.id, "cancelled", reason)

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
        """PNG of a finished run's figure ``name`` (one of FIGURES), as its worker drew it: read from
        the store for a stored run (not kept in memory: the store may hold many)."""
        if name not in FIGURES:
            raise KeyError(f"no figure {name!r}; choose from {', '.join(FIGURES)}")
        rec = self._finished(run_id)
        if not self.figures:
            raise KeyError(f"run {run_id} was run without figures")
        if rec.result is None:
            assert self.store is not None  # has_result without a result: stored
            try:
                return self.store.figure(rec.id, name)
            except FileNotFoundError:  # deleted meanwhile
                raise KeyError(f"no scripted run {run_id!r}") from None
        return rec.figures[name]

    def close(self, timeout: float = 2.0) -> None:
        """Stop starting queued runs (a store keeps them queued), cancel the running ones and wait (at
        most ``timeout`` s in all) for their workers to stop."""
        with self._lock:
            self._open = False
            workers = list(self._working.values())
            running = [r for r in self._runs.values() if r.id in self._working]
        for rec in running:
            rec.cancel.set()
        deadline = time.monotonic() + timeout
        for w in workers:
            w.join(max(0.0, deadline - time.monotonic()))
        with self._lock:
            idle, self._idle = self._idle, []
        for worker in idle:
            worker.close(max(0.0, deadline - time.monotonic()))
        if self.store is not None:
            self.store.close()


def select(
    records: list[RunRecord],
    *,
    scenario: str | None = None,
    status: str | None = None,
    since: float | None = None,
    batch: str | None = None,
) -> list[RunRecord]:
    """The records that match every filter given (``since``: created at or after, Unix seconds)."""
    return [
        r
        for r in records
        if (scenario is None or r.scenario.name == scenario)
        and (status is None or r.status == status)
        and (since is None or r.created >= since)
        and (batch is None or r.batch == batch)
    ]
