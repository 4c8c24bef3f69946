"""Scripted (headless) runs over REST (tag "scripted runs"), beside the live one (app.runs).

    POST /runs                                   {scenario, overrides} → 202 and the run's record
    POST /runs/batch                             {runs: [...]} or {sweep: {...}} → 202 and the ids
    GET  /runs[?scenario=&status=&since=&batch=&limit=&offset=]; GET /runs/{id}
    GET  /runs/store                             the queue, the workers and the retention
    GET  /runs/{id}/telemetry[?since=K&format=csv]
    GET  /runs/{id}/figures/{figure,errors}.png
    GET  /runs/{id}/export                       one zip: record, scenario, summary, CSV, NPZ, figures
    DELETE /runs/{id}                            cancel (if running), unqueue, and forget

Runs beyond the concurrency limit wait ``queued``; a full queue is 429, the record limit 409, the disk
quota 507.  With a data folder (``dvs serve --data``) the records outlive the server, queued runs run
after a restart, and a run it stopped shows as ``interrupted``.
"""

# no `from __future__ import annotations`: FastAPI reads the request and response models' annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from fastapi import APIRouter, HTTPException, Path, Query, Request, Response
from pydantic import BaseModel

from dvs_core.scenarios import Scenario, load_scenario, served

from .batch import BatchRequest, BatchTooLarge, expand
from .run_export import export_archive
from .runs import FIGURES, Busy, FigureName, Full, NotReady, OverQuota, RunManager, RunRecord, Status, select
from .schemas import (
    CSV,
    PNG,
    READ,
    ZIP,
    PNGResponse,
    RunRequest,
    ScenarioName,
    TelemetryTable,
    ZipResponse,
    documented,
    telemetry_table,
    unprocessable,
)

TAG = "scripted runs"
RunId = Annotated[str, Path(max_length=32)]
QUEUE = documented(400, 409, 413, 415, 422, 429, 507)  # a full queue, a record limit, the disk quota


class RunInfo(BaseModel):
    id: str
    scenario: str
    status: Status
    position: int | None = None  # in the queue, 1 = next to start (queued runs only)
    step: int
    max_steps: int
    created: float
    started: float | None = None
    error: str  # why it failed or was interrupted
    summary: dict[str, Any] | None
    finished: float | None = None
    stored: bool = False  # kept in the server's data folder: it outlives a restart
    overrides: dict[str, Any] = {}
    batch: str | None = None
    provenance: dict[str, Any] | None = None  # dvs version and commit, Python, numpy, machine, seeds, times


class BatchInfo(BaseModel):
    batch: str
    ids: list[str]


class StoreInfo(BaseModel):
    folder: str | None  # None: results in memory only (dvs serve --data none)
    used_bytes: int | None
    quota_bytes: int | None
    max_age_days: float | None
    max_stored: int | None
    max_active: int
    max_queued: int
    active: int
    queued: int
    by_status: dict[str, int]


def _scenario(base: Scenario, overrides: dict[str, Any], loc: list[Any]) -> Scenario:
    """``base`` with ``overrides``, bounded as a request from the network may be; a 422 at ``loc``."""
    try:
        return base.with_overrides(overrides, context=served(base))
    except ValueError as exc:
        raise unprocessable(loc, exc) from exc


def _refusal(exc: Exception) -> HTTPException:
    code = 429 if isinstance(exc, Busy) else 507 if isinstance(exc, OverQuota) else 409
    return HTTPException(code, detail=str(exc))


def runs_router(runs: RunManager) -> APIRouter:
    """POST/GET/DELETE /runs... over ``runs``."""
    router = APIRouter(prefix="/runs", tags=[TAG])

    def record(run_id: str) -> RunRecord:
        try:
            return runs.get(run_id)
        except KeyError as exc:
            raise HTTPException(404, detail=str(exc.args[0])) from exc

    def info(*recs: RunRecord) -> list[RunInfo]:
        return [RunInfo.model_validate(d) for d in runs.described(list(recs))]

    @router.post("", status_code=202, summary="queue a headless scripted run", responses=QUEUE)
    def create_run(req: RunRequest) -> RunInfo:
        sc = _scenario(load_scenario(req.scenario), req.overrides, ["body", "overrides"])
        try:
            return info(runs.submit(sc, req.overrides))[0]
        except (Busy, Full) as exc:
            raise _refusal(exc) from exc

    @router.post(
        "/batch",
        status_code=202,
        summary="queue many runs at once: a list, or a sweep (a grid or random sampling of overrides)",
        responses=QUEUE,
    )
    def create_batch(req: BatchRequest) -> BatchInfo:
        try:
            planned = expand(req)
        except BatchTooLarge as exc:
            raise unprocessable(["body", exc.field], exc) from exc
        bases = {name: load_scenario(name) for name in {p.scenario for p in planned}}  # each file once
        made = [_scenario(bases[p.scenario], p.overrides, ["body", *p.loc]) for p in planned]
        try:
            recs, batch_id = runs.submit_many(
                [(sc, p.overrides) for sc, p in zip(made, planned, strict=True)], batch=True
            )
        except (Busy, Full) as exc:
            raise _refusal(exc) from exc
        assert batch_id is not None  # a batch has at least one run (BatchRequest)
        return BatchInfo(batch=batch_id, ids=[r.id for r in recs])

    @router.get("/store", summary="the queue, the workers and the retention limits", responses=READ)
    def store_info() -> StoreInfo:
        return StoreInfo.model_validate(runs.usage())

    @router.get("", summary="scripted runs, oldest first, filtered", responses=READ)
    def list_runs(
        response: Response,
        scenario: ScenarioName | None = None,
        status: Status | None = None,
        since: Annotated[
            datetime | None, Query(description="created at or after (ISO 8601 or Unix s)")
        ] = None,
        batch: Annotated[str | None, Query(max_length=32)] = None,
        limit: int = Query(1000, ge=1, le=10_000),
        offset: int = Query(0, ge=0, le=10**9),
    ) -> list[RunInfo]:
        chosen = select(
            runs.records(),
            scenario=scenario,
            status=status,
            since=None if since is None else since.timestamp(),
            batch=batch,
        )
        response.headers["X-Total-Count"] = str(len(chosen))  # the page is chosen[offset:offset+limit]
        return info(*chosen[offset : offset + limit])

    @router.get("/{run_id}", summary="status and summary of a scripted run", responses=documented(404, 422))
    def get_run(run_id: RunId) -> RunInfo:
        return info(record(run_id))[0]

    @router.get(
        "/{run_id}/telemetry",
        summary="telemetry of a finished scripted run",
        response_model=TelemetryTable,  # the JSON form; telemetry_table answers JSON or CSV
        responses={**documented(404, 409, 422), **CSV},
    )
    def run_telemetry(
        run_id: RunId,
        request: Request,
        since: int = Query(0, ge=0, le=10**9),
        format: Literal["json", "csv"] | None = Query(None),
    ) -> Response:
        record(run_id)
        try:
            arrays = {k: v[since:] for k, v in runs.arrays(run_id).items()}
        except NotReady as exc:
            raise HTTPException(409, detail=str(exc)) from exc
        return telemetry_table(arrays, since, format, request.headers.get("accept", ""))

    @router.get(
        "/{run_id}/figures/{name}.png",
        summary=f"figure of a finished run: {', '.join(FIGURES)}",
        response_class=PNGResponse,
        responses={**documented(404, 409, 422, binary=True), **PNG},
    )
    def run_figure(run_id: RunId, name: FigureName) -> PNGResponse:
        record(run_id)
        try:
            return PNGResponse(runs.figure(run_id, name))
        except KeyError as exc:
            raise HTTPException(404, detail=str(exc.args[0])) from exc
        except NotReady as exc:
            raise HTTPException(409, detail=str(exc)) from exc

    @router.get(
        "/{run_id}/export",
        summary="one zip of a finished run: record, scenario, summary, telemetry CSV and NPZ, figures",
        response_class=ZipResponse,
        responses={**documented(404, 409, 422, binary=True), **ZIP},
    )
    def run_export(run_id: RunId) -> ZipResponse:
        rec = record(run_id)
        try:
            figures: dict[str, bytes] = {name: runs.figure(run_id, name) for name in FIGURES}
            arrays = runs.arrays(run_id)
        except KeyError as exc:
            raise HTTPException(404, detail=str(exc.args[0])) from exc
        except NotReady as exc:
            raise HTTPException(409, detail=str(exc)) from exc
        data = export_archive(runs.described([rec])[0], rec.scenario.model_dump(mode="json"), arrays, figures)
        return ZipResponse(data, headers={"Content-Disposition": f'attachment; filename="dvs-{rec.id}.zip"'})

    @router.delete(
        "/{run_id}",
        status_code=204,
        summary="cancel (if running), unqueue (if queued) and delete a scripted run",
        responses=documented(404, 422),
    )
    def delete_run(run_id: RunId) -> Response:
        record(run_id)
        runs.delete(run_id)
        return Response(status_code=204)

    return router
