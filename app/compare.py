"""Side-by-side comparisons over REST (and for the Lessons tab): 2–4 variants of one task at once.

Each variant is a scripted run of :class:`app.runs.RunManager` (the same worker processes, limits and
cancellation as ``POST /runs``); a comparison groups them and, once all are done, draws ONE figure
and writes ONE CSV (:mod:`dvs_core.sim.compare`).  Comparisons live in memory: unlike scripted runs,
a restart forgets them.

    POST /comparisons                      {scenario, overrides, variants: [{name, overrides}, ...]}
    GET  /comparisons                      all comparisons
    GET  /comparisons/{id}                 status and the summary of each variant
    GET  /comparisons/{id}/figure.png      trajectories, control-point paths, error curves, a legend
    GET  /comparisons/{id}/telemetry.csv   one row per variant and step
    DELETE /comparisons/{id}               cancel (if running) and forget

There is one :class:`ComparisonManager` per engine (:func:`manager_for`), shared by REST and the GUI.
"""

# no `from __future__ import annotations`: FastAPI reads the request model's annotations

import io
import itertools
import threading
import weakref
from dataclasses import dataclass, field
from typing import Any

from fastapi import APIRouter, HTTPException, Response
from pydantic import BaseModel, ConfigDict, Field, field_validator

from dvs_core.scenarios import Scenario, load_scenario, served
from dvs_core.sim.compare import (
    MAX_VARIANTS,
    Comparison,
    ComparisonSpec,
    Variant,
    VariantError,
    distinct_names,
)

from .run_figures import PLOT_LOCK
from .runs import Busy, Full, NotReady, RunManager, RunRecord
from .schemas import CSV, PNG, STRICT, Overrides, ScenarioName, documented, unprocessable

TAG = "comparisons"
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
    id: str
    spec: ComparisonSpec
    base: Scenario
    runs: list[RunRecord]
    png: bytes | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)

    @property
    def status(self) -> str:
        """running while any variant waits or runs; then failed / cancelled if any did; else done."""
        states = ["running" if r.status == "queued" else r.status for r in self.runs]
        for s in ("running", "failed", "cancelled"):
            if s in states:
                return s
        return "done"

    def describe(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "scenario": self.base.name,
            "status": self.status,
            "differs": self.spec.differs,
            "variants": [
                {"name": v.name, "overrides": v.overrides, **r.describe()}
                for v, r in zip(self.spec.variants, self.runs, strict=True)
            ],
        }

    def comparison(self) -> Comparison:
        if self.status != "done":
            raise NotReady(f"comparison {self.id} has no result yet (status {self.status})")
        results = []
        for r in self.runs:
            assert r.result is not None  # a finished comparison has every variant's result
            results.append(r.result)
        return Comparison(self.spec.names, results, self.spec.differs)


class ComparisonManager:
    """Comparisons over a RunManager of their own: all variants of one comparison run at once."""

    def __init__(self, *, max_active: int = MAX_VARIANTS, max_stored: int = 5) -> None:
        self.runs = RunManager(max_active=max_active, max_stored=max_active * max_stored, figures=False)
        self.runs.start()
        self.max_stored = max_stored
        self._items: dict[str, ComparisonRecord] = {}
        self._lock = threading.Lock()
        self._ids = itertools.count(1)

    def submit(
        self, base: Scenario, spec: ComparisonSpec, *, context: dict[str, Any] | None = None
    ) -> ComparisonRecord:
        """Start every variant (ValueError for a bad override; Busy / Full past the limits).
        ``context``: validation context of the variants' overrides (``served()`` over REST)."""
        scenarios = spec.scenarios(base, context=context)
        with self._lock:
            if len(self._items) >= self.max_stored:
                raise Full(f"{len(self._items)} comparisons stored (limit {self.max_stored}); delete some")
            started, _ = self.runs.submit_many([(sc, {}) for sc in scenarios])  # all or none
            item = ComparisonRecord(f"c{next(self._ids)}", spec, base, started)
            self._items[item.id] = item
        return item

    def get(self, comparison_id: str) -> ComparisonRecord:
        with self._lock:
            if comparison_id not in self._items:
                raise KeyError(f"no comparison {comparison_id!r}")
            return self._items[comparison_id]

    def records(self) -> list[ComparisonRecord]:
        with self._lock:
            return list(self._items.values())

    def delete(self, comparison_id: str) -> None:
        with self._lock:
            item = self._items.pop(comparison_id, None)
        if item is None:
            raise KeyError(f"no comparison {comparison_id!r}")
        for rec in item.runs:
            self.runs.delete(rec.id)

    def figure(self, comparison_id: str) -> bytes:
        """PNG of the comparison figure (rendered once, cached)."""
        item = self.get(comparison_id)
        cmp = item.comparison()
        with item.lock:
            if item.png is None:
                import matplotlib.pyplot as plt

                with PLOT_LOCK:
                    fig = cmp.figure()
                    buf = io.BytesIO()
                    fig.savefig(buf, format="png", bbox_inches="tight")
                    plt.close(fig)
                item.png = buf.getvalue()
        return item.png

    def close(self, timeout: float = 2.0) -> None:
        """Cancel every variant still running and wait for its worker (at most ``timeout`` s)."""
        self.runs.close(timeout=timeout)


_MANAGERS: "weakref.WeakKeyDictionary[Any, ComparisonManager]" = weakref.WeakKeyDictionary()
_MANAGERS_LOCK = threading.Lock()


def manager_for(owner: Any) -> ComparisonManager:
    """The one ComparisonManager of a demonstrator (keyed by its engine), created on first use."""
    with _MANAGERS_LOCK:
        if owner not in _MANAGERS:
            _MANAGERS[owner] = ComparisonManager()
        return _MANAGERS[owner]


def comparisons_router(manager: ComparisonManager) -> APIRouter:
    """POST/GET/DELETE /comparisons... over ``manager`` (include it in the FastAPI app)."""
    router = APIRouter(prefix="/comparisons", tags=[TAG])

    def item(comparison_id: str) -> ComparisonRecord:
        try:
            return manager.get(comparison_id)
        except KeyError as exc:
            raise HTTPException(404, detail=str(exc.args[0])) from exc

    def ready(comparison_id: str) -> Comparison:
        try:
            return item(comparison_id).comparison()
        except NotReady as exc:
            raise HTTPException(409, detail=str(exc)) from exc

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
        ready(comparison_id)
        return Response(manager.figure(comparison_id), media_type="image/png")

    @router.get(
        "/{comparison_id}/telemetry.csv",
        summary="one CSV: a row per variant and step",
        responses={**documented(404, 409, 422), **CSV},
    )
    def telemetry(comparison_id: str) -> Response:
        return Response(ready(comparison_id).csv_text(), media_type="text/csv")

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
