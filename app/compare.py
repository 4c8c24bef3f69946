"""Side-by-side comparisons over REST (and for the Lessons tab): 2–4 variants of one task at once.

Each variant is a scripted run of :class:`app.runs.RunManager` (the same worker processes, limits and
cancellation as ``POST /runs``); a comparison groups them and, once all are done, draws ONE figure
and writes ONE CSV (:mod:`dvs_core.sim.compare`).  With a data folder (``dvs serve --data``) they are
kept in it (:mod:`app.comparison_store`) and outlive the server, as scripted runs do.

    POST /comparisons                      {scenario, overrides, variants: [{name, overrides}, ...]}
    GET  /comparisons                      all comparisons
    GET  /comparisons/{id}                 status and the summary of each variant
    GET  /comparisons/{id}/figure.png      trajectories, control-point paths, error curves, a legend
    GET  /comparisons/{id}/telemetry.csv   one row per variant and step
    DELETE /comparisons/{id}               cancel (if running) and forget

A demonstrator has one :class:`ComparisonManager` (app.serve's ``Demo.comparisons``), handed to the
REST router and to the Lessons tab.
"""

# no `from __future__ import annotations`: FastAPI reads the request model's annotations

import itertools
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fastapi import APIRouter, HTTPException, Response
from pydantic import BaseModel, ConfigDict, Field, field_validator

from dvs_core.scenarios import Scenario, load_scenario, served
from dvs_core.sim import RunResult
from dvs_core.sim.compare import (
    MAX_VARIANTS,
    Comparison,
    ComparisonSpec,
    Variant,
    VariantError,
    distinct_names,
)

from .comparison_store import Artefact, ComparisonStore, StoredComparison
from .run_figures import png_of
from .run_store import INTERRUPTED
from .runs import Busy, Full, NotReady, RunManager, RunRecord
from .schemas import CSV, PNG, STRICT, Overrides, ScenarioName, documented, unprocessable

TAG = "comparisons"
RESULTS_KEPT = 5  # drawn comparisons whose whole results stay in memory (with a store)
MAX_IN_MEMORY = 5  # comparisons kept at most without a store
EXAMPLE: dict[str, Any] = {
    "scenario": "paper-fig2-saddle",
    "overrides": {"stop.max_steps": 400},
    "variants": [
        {"name": "K̂ = K", "overrides": {"assumed.au": 500.0, "assumed.av": 500.0}},
        {"name": "K̂ +80 %", "overrides": {"assumed.au": 900.0, "assumed.av": 900.0}},
    ],
}


class ComparisonRequest(BaseModel):
    """Variants of one scenario: common ``overrides`` for all, then each variant's own."""

    model_config = ConfigDict(**STRICT, json_schema_extra={"examples": [EXAMPLE]})

    scenario: ScenarioName = Field("paper-fig2-saddle", description="a shipped scenario (GET /scenario)")
    overrides: Overrides = Field({}, description="dotted scenario keys common to all variants")
    variants: list[Variant] = Field(min_length=2, max_length=MAX_VARIANTS)

    _distinct = field_validator("variants")(lambda variants: distinct_names(variants))


@dataclass
class ComparisonRecord:
    """One comparison: its variants' run records and, once all are done, its figure and CSV."""

    id: str
    spec: ComparisonSpec
    base: Scenario
    runs: list[RunRecord]
    created: float = field(default_factory=time.time)
    results: dict[str, RunResult] = field(default_factory=dict)  # by run id, while in memory
    drawn: bool = False  # the figure and the CSV exist (in ``png``/``csv`` or in the store)
    png: bytes | None = None
    csv: bytes | None = None
    ended: str | None = None  # a status the manager decided (interrupted, failed), with ``reason``
    reason: str = ""

    @property
    def status(self) -> str:
        """running while any variant waits, runs or is being drawn; then failed / cancelled /
        interrupted if any variant ended so; done once the figure and the CSV are there."""
        states = {r.status for r in self.runs}
        if self.drawn and states == {"done"}:
            return "done"
        if self.ended is not None:
            return self.ended
        if states & {"queued", "running"} or len(self.results) == len(self.runs):
            return "running"
        for s in ("failed", "cancelled", "interrupted"):
            if s in states:
                return s
        return "interrupted"  # every variant done, but not drawn and no longer in memory

    def describe(self) -> dict[str, Any]:
        status = self.status
        pairs = list(zip(self.spec.variants, self.runs, strict=True))
        failed = [f"{v.name!r}: {r.error}" for v, r in pairs if r.error]
        return {
            "id": self.id,
            "scenario": self.base.name,
            "status": status,
            "reason": self.reason or ("; ".join(failed) if status != "done" else ""),
            "created": self.created,
            "differs": self.spec.differs,
            "variants": [{"name": v.name, "overrides": v.overrides, **r.describe()} for v, r in pairs],
        }

    def comparison(self) -> Comparison:
        """The variants' whole results (the Lessons tab draws them); NotReady before they are all
        done, or when they are no longer in memory (the figure and the CSV are)."""
        if self.status != "done":
            raise NotReady(f"comparison {self.id} has no result yet (status {self.status})")
        if len(self.results) < len(self.runs):
            raise NotReady(f"comparison {self.id}: its runs are on disk only (its figure and CSV are kept)")
        return self.whole()

    def whole(self) -> Comparison:
        """The comparison of the variants' results (all in ``results``)."""
        return Comparison(self.spec.names, [self.results[r.id] for r in self.runs], self.spec.differs)


class ComparisonManager:
    """Comparisons over a RunManager of their own: ``max_active`` variants step at once, in worker
    processes (by default as many as a comparison has variants; ``dvs serve`` gives its --workers,
    so that comparisons do not take more cores than scripted runs may).

    Given a ``data_dir``, they are kept in a :class:`ComparisonStore` there with their variants' runs
    (the same ``quota_bytes`` and ``max_age_s`` as scripted runs): a new manager on the folder lists
    them with the same figure and CSV bytes, runs the variants still queued and shows one a crash cut
    short as ``interrupted``.  ``max_stored``: comparisons kept at most (None: no count; the in-memory
    default bounds what memory holds)."""

    def __init__(
        self,
        *,
        max_active: int = MAX_VARIANTS,
        max_stored: int | None = MAX_IN_MEMORY,
        data_dir: Path | None = None,
        quota_bytes: int | None = None,
        max_age_s: float | None = None,
    ) -> None:
        self.runs = RunManager(
            max_active=max_active,
            max_stored=None if max_stored is None else MAX_VARIANTS * max_stored,
            data_dir=data_dir,
            quota_bytes=quota_bytes,
            max_age_s=max_age_s,
            figures=False,
            store_type=ComparisonStore,
            on_result=self._on_result,
        )
        self.store = self.runs.store if isinstance(self.runs.store, ComparisonStore) else None
        self.max_stored = max_stored
        self._items: dict[str, ComparisonRecord] = {}
        self._of_run: dict[str, ComparisonRecord] = {}  # a variant's run id → its comparison
        self._lock = threading.Lock()
        self._ids = itertools.count(1)
        for row in self.store.comparisons() if self.store is not None else ():
            self._restore(row)
        self.runs.start()  # expires what is past its age, then the queued variants run
        self._prune()

    def _restore(self, row: StoredComparison) -> None:
        """A stored comparison, as the last server left it; one cut short ends ``interrupted`` (its
        queued variants are cancelled: without the others' results it could not be drawn)."""
        try:
            runs = [self.runs.get(run_id) for run_id in row.runs]
            item = ComparisonRecord(
                row.id,
                ComparisonSpec.model_validate(row.spec),
                Scenario.model_validate(row.base),
                runs,
                created=row.created,
                drawn=row.drawn,
            )
        except (KeyError, ValueError) as exc:  # a run left out (see RunManager), or an old spec
            assert self.store is not None  # restored from it
            self.store.delete_comparison(row.id)
            print(f"dvs: stored comparison {row.id} removed: {exc}".splitlines()[0], file=sys.stderr)
            return
        if not row.drawn and any(r.status != "queued" for r in runs):
            item.ended, item.reason = "interrupted", INTERRUPTED
            for r in runs:
                if r.status == "queued":
                    self.runs.cancel(r.id, INTERRUPTED)
        self._items[item.id] = item
        self._of_run.update({r.id: item for r in runs})

    def _prune(self) -> None:
        """Forget the comparisons that lost a variant's run (removed past its age) and the runs that
        belong to no comparison (a crash between their submission and the comparison's row)."""
        known = {r.id for r in self.runs.records()}
        with self._lock:
            gone = [c for c in self._items.values() if any(r.id not in known for r in c.runs)]
            for c in gone:
                self._forget(c)
            kept = set(self._of_run)
        for run_id in known - kept:
            self.runs.delete(run_id)
        if gone:
            print(
                f"dvs: removed {len(gone)} comparisons whose runs were past their age: "
                + ", ".join(c.id for c in gone),
                file=sys.stderr,
                flush=True,
            )

    def _forget(self, item: ComparisonRecord) -> None:
        """Drop ``item`` (under the lock) and its row; its runs are the caller's."""
        del self._items[item.id]
        for r in item.runs:
            self._of_run.pop(r.id, None)
        if self.store is not None:
            self.store.delete_comparison(item.id)

    def submit(
        self, base: Scenario, spec: ComparisonSpec, *, context: dict[str, Any] | None = None
    ) -> ComparisonRecord:
        """Start every variant (ValueError for a bad override; Busy / Full past the limits).
        ``context``: validation context of the variants' overrides (``served()`` over REST)."""
        scenarios = spec.scenarios(base, context=context)
        with self._lock:
            if self.max_stored is not None and len(self._items) >= self.max_stored:
                raise Full(f"{len(self._items)} comparisons stored (limit {self.max_stored}); delete some")
            started, _ = self.runs.submit_many([(sc, {}) for sc in scenarios])  # all or none
            ids = [r.id for r in started]
            if self.store is not None:
                cid = self.store.new_comparison(
                    base.model_dump(mode="json"), spec.model_dump(mode="json"), ids, started[0].created
                )
            else:
                cid = f"c{next(self._ids)}"
            item = ComparisonRecord(cid, spec, base, started, created=started[0].created)
            self._items[item.id] = item
            self._of_run.update({run_id: item for run_id in ids})
        self._prune()  # the submission may have removed runs past their age
        return item

    def _on_result(self, rec: RunRecord, result: RunResult) -> None:
        """A variant is done (in its run's thread): once all are, draw the figure and the CSV."""
        with self._lock:
            item = self._of_run.get(rec.id)
            if item is None:  # deleted meanwhile
                return
            item.results[rec.id] = result
            if len(item.results) < len(item.runs):
                return
        try:
            png, csv = _drawn(item.whole())
        except Exception as exc:  # a figure that cannot be drawn fails the comparison, not the server
            item.ended, item.reason = "failed", f"its figure could not be drawn: {type(exc).__name__}: {exc}"
            return
        with self._lock:
            if self.store is not None and item.id in self._items:
                self.store.draw(item.id, png, csv)
                self._release_older(item)
            else:
                item.png, item.csv = png, csv
            item.drawn = True

    def _release_older(self, newest: ComparisonRecord) -> None:
        """Keep (under the lock) the results of the last few drawn comparisons in memory only: the
        store holds every figure and CSV, and the Lessons tab draws the newest from its results."""
        drawn = [c for c in self._items.values() if c.drawn and c.results and c is not newest]
        for c in drawn[: max(0, len(drawn) - RESULTS_KEPT + 1)]:
            c.results = {}

    def get(self, comparison_id: str) -> ComparisonRecord:
        with self._lock:
            if comparison_id not in self._items:
                raise KeyError(f"no comparison {comparison_id!r}")
            return self._items[comparison_id]

    def records(self) -> list[ComparisonRecord]:
        with self._lock:
            return list(self._items.values())

    def delete(self, comparison_id: str) -> None:
        """Cancel (if running) and forget a comparison and its variants' runs."""
        with self._lock:
            item = self._items.get(comparison_id)
            if item is None:
                raise KeyError(f"no comparison {comparison_id!r}")
            self._forget(item)
        for rec in item.runs:
            try:
                self.runs.delete(rec.id)
            except KeyError:  # removed past its age meanwhile
                pass

    def artefact(self, comparison_id: str, name: Artefact) -> bytes:
        """The comparison's figure (PNG) or CSV, as drawn when its last variant ended."""
        item = self.get(comparison_id)
        if item.status != "done":
            raise NotReady(f"comparison {comparison_id} has no result yet (status {item.status})")
        kept = item.png if name == "figure" else item.csv
        if kept is not None:
            return kept
        assert self.store is not None  # drawn, and not in memory: in the store
        return self.store.artefact(comparison_id, name)

    def close(self, timeout: float = 2.0) -> None:
        """Cancel every variant still running and wait for its worker (at most ``timeout`` s)."""
        self.runs.close(timeout=timeout)


def _drawn(cmp: Comparison) -> tuple[bytes, bytes]:
    """The comparison's figure (PNG) and CSV (UTF-8)."""
    return png_of(cmp.figure), cmp.csv_text().encode()


def comparisons_router(manager: ComparisonManager) -> APIRouter:
    """POST/GET/DELETE /comparisons... over ``manager`` (include it in the FastAPI app)."""
    router = APIRouter(prefix="/comparisons", tags=[TAG])

    def item(comparison_id: str) -> ComparisonRecord:
        try:
            return manager.get(comparison_id)
        except KeyError as exc:
            raise HTTPException(404, detail=str(exc.args[0])) from exc

    def artefact(comparison_id: str, name: Artefact) -> bytes:
        item(comparison_id)
        try:
            return manager.artefact(comparison_id, name)
        except NotReady as exc:
            raise HTTPException(409, detail=str(exc)) from exc
        except KeyError as exc:  # deleted meanwhile
            raise HTTPException(404, detail=str(exc.args[0])) from exc

    @router.post(
        "",
        status_code=202,
        summary="start 2-4 variants of one task side by side",
        responses=documented(400, 409, 413, 415, 422, 429),
    )
    def create(req: ComparisonRequest) -> dict[str, Any]:
        try:
            base = load_scenario(req.scenario).with_overrides(req.overrides, context=served())
        except ValueError as exc:
            raise unprocessable(["body", "overrides"], exc) from exc
        spec = ComparisonSpec(variants=req.variants)
        try:
            return manager.submit(base, spec, context=served()).describe()
        except VariantError as exc:
            i = spec.names.index(exc.variant)
            loc = ["body", "variants", i, "overrides"]
            raise unprocessable(loc, exc.cause, prefix=f"variant {exc.variant!r}: ") from exc
        except Busy as exc:
            raise HTTPException(429, detail=str(exc)) from exc
        except Full as exc:
            raise HTTPException(409, detail=str(exc)) from exc

    @router.get("", summary="all comparisons", responses=documented())
    def list_all() -> list[dict[str, Any]]:
        return [c.describe() for c in manager.records()]

    @router.get(
        "/{comparison_id}",
        summary="status and per-variant summaries of a comparison",
        responses=documented(404, 422),
    )
    def get(comparison_id: str) -> dict[str, Any]:
        return item(comparison_id).describe()

    @router.get(
        "/{comparison_id}/figure.png",
        summary="one figure with all variants (finished only)",
        responses={**documented(404, 409, 422, binary=True), **PNG},
    )
    def figure(comparison_id: str) -> Response:
        return Response(artefact(comparison_id, "figure"), media_type="image/png")

    @router.get(
        "/{comparison_id}/telemetry.csv",
        summary="one CSV: a row per variant and step",
        responses={**documented(404, 409, 422), **CSV},
    )
    def telemetry(comparison_id: str) -> Response:
        return Response(artefact(comparison_id, "csv"), media_type="text/csv")

    @router.delete(
        "/{comparison_id}",
        status_code=204,
        summary="cancel (if running) and delete",
        responses=documented(404, 422),
    )
    def delete(comparison_id: str) -> Response:
        item(comparison_id)
        manager.delete(comparison_id)
        return Response(status_code=204)

    return router
