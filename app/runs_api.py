"""Scripted (headless) runs over REST (tag "scripted runs"), beside the live one (app.runs).

    POST /runs                                   {scenario, overrides} → 202 and the run's record
    GET  /runs; GET /runs/{id}                   status and summary
    GET  /runs/{id}/telemetry[?since=K&format=csv]
    GET  /runs/{id}/figures/{figure,errors}.png
    DELETE /runs/{id}                            cancel (if running) and forget

429 when ``max_active`` runs are in progress, 409 when ``max_stored`` records are kept.  With a data
folder (``dvs serve --data``) the records outlive the server; a run it stopped shows as ``interrupted``.
"""

# no `from __future__ import annotations`: FastAPI reads the request and response models' annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, HTTPException, Path, Query, Request, Response
from pydantic import BaseModel

from dvs_core.scenarios import load_scenario, served

from .runs import FIGURES, Busy, FigureName, Full, NotReady, RunManager, RunRecord, Status
from .schemas import (
    CSV,
    PNG,
    READ,
    STRICT,
    Overrides,
    PNGResponse,
    ScenarioName,
    TelemetryTable,
    documented,
    telemetry_table,
    unprocessable,
)

TAG = "scripted runs"
RunId = Annotated[str, Path(max_length=32)]


class RunRequest(BaseModel):
    """A headless run of a shipped scenario with dotted-key overrides, beside the live one."""

    model_config = STRICT
    scenario: ScenarioName = "plane"
    overrides: Overrides = {}


class RunInfo(BaseModel):
    id: str
    scenario: str
    status: Status
    step: int
    max_steps: int
    created: float
    error: str  # why it failed or was interrupted
    summary: dict[str, Any] | None
    finished: float | None = None
    stored: bool = False  # kept in the server's data folder: it outlives a restart
    overrides: dict[str, Any] = {}


def _info(rec: RunRecord) -> RunInfo:
    return RunInfo.model_validate(rec.describe())


def runs_router(runs: RunManager) -> APIRouter:
    """POST/GET/DELETE /runs... over ``runs``."""
    router = APIRouter(prefix="/runs", tags=[TAG])

    def record(run_id: str) -> RunRecord:
        try:
            return runs.get(run_id)
        except KeyError as exc:
            raise HTTPException(404, detail=str(exc.args[0])) from exc

    @router.post(
        "",
        status_code=202,
        summary="start a headless scripted run",
        responses=documented(400, 409, 413, 415, 422, 429),
    )
    def create_run(req: RunRequest) -> RunInfo:
        base = load_scenario(req.scenario)
        try:
            sc = base.with_overrides(req.overrides, context=served(base))
        except ValueError as exc:
            raise unprocessable(["body", "overrides"], exc) from exc
        try:
            return _info(runs.submit(sc, req.overrides))
        except Busy as exc:
            raise HTTPException(429, detail=str(exc)) from exc
        except Full as exc:
            raise HTTPException(409, detail=str(exc)) from exc

    @router.get("", summary="all scripted runs", responses=READ)
    def list_runs() -> list[RunInfo]:
        return [_info(r) for r in runs.records()]

    @router.get("/{run_id}", summary="status and summary of a scripted run", responses=documented(404, 422))
    def get_run(run_id: RunId) -> RunInfo:
        return _info(record(run_id))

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
        responses={**documented(404, 409, 422, png=True), **PNG},
    )
    def run_figure(run_id: RunId, name: FigureName) -> PNGResponse:
        record(run_id)
        try:
            return PNGResponse(runs.figure(run_id, name))
        except KeyError as exc:
            raise HTTPException(404, detail=str(exc.args[0])) from exc
        except NotReady as exc:
            raise HTTPException(409, detail=str(exc)) from exc

    @router.delete(
        "/{run_id}",
        status_code=204,
        summary="cancel (if running) and delete a scripted run",
        responses=documented(404, 422),
    )
    def delete_run(run_id: RunId) -> Response:
        record(run_id)
        runs.delete(run_id)
        return Response(status_code=204)

    return router
