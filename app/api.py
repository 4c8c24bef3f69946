"""The REST API (FastAPI; OpenAPI at /docs).  Handlers only read engine snapshots and post commands.

Live run:   GET/PUT /gains /calibration /lighting (live) and /method (resets); GET/PUT /scenario;
            POST /run/{start,pause,step,reset}; GET /state; GET /telemetry?since=K[&format=csv];
            GET /images/{reference,current,error}.png
Scripted:   POST /runs; GET /runs; GET /runs/{id}; GET /runs/{id}/telemetry;
            GET /runs/{id}/figures/{figure,errors}.png; DELETE /runs/{id}

Invalid input is a 422 whose items name the field (``loc``) and, for settings, its ``allowed`` range;
non-finite numbers and unknown fields are invalid everywhere.  Scenarios are named from the shipped
set, textures too (never a path); a scenario's cost is bounded (dvs_core.scenarios.served).  Every
request passes the checks of app.security (Host, Origin, JSON body ≤ 64 kB, optional token).  Engine
commands are queued, bounded and merged (app.engine): 429 when the queue is full, 503 when the
engine does not take a command in time (it is dropped).
"""

# no `from __future__ import annotations`: FastAPI reads the generated section models' annotations

import csv
import io
import sys
import traceback
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import FastAPI, HTTPException, Path, Query, Request, Response
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field

from dvs_core.scenarios import Scenario, list_scenarios, load_scenario, served
from dvs_core.sim.telemetry import columns

from .compare import comparisons_router, manager_for
from .docs_offline import serve_docs_offline
from .engine import CommandKind, CommandTimeout, Engine, EngineStopped, QueueFull, Snapshot
from .lessons_api import lessons_router
from .overlay import annotate, png
from .runs import FIGURES, Busy, Full, NotReady, RunManager
from .schemas import (
    CHANGE,
    CSV,
    MAX_PROBLEMS,
    PNG,
    READ,
    STRICT,
    Overrides,
    ScenarioName,
    clip,
    documented,
    unprocessable,
)
from .security import Guard, Policy
from .settings import SECTIONS, Section, allowed_ranges

RANGES = allowed_ranges()


def _num(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


class State(BaseModel):
    """The live run: phase, step, what the method sees (control error ε (12), registration RMS and its
    start-of-run floor), the commanded twist and, marked as such, the GROUND-TRUTH pose error."""

    scenario: str
    phase: Literal["ready", "running", "converged", "suspect", "failed", "budget", "stopped"] = Field(
        description="'suspect': ε is below tolerance but the registration RMS is far above its "
        "start-of-run floor (not a success); 'converged' is a success"
    )
    playing: bool
    step: int
    hz: float = Field(description="measured loop rate while playing, Hz")
    eps: list[float | None] = Field(description="control error (ε_v, ε_ω) of the last step")
    eps_v_norm: float | None = Field(description="‖ε_v‖ of the last step (seen by the method)")
    eps_w_norm: float | None = Field(description="‖ε_ω‖ of the last step, rad (seen by the method)")
    rms_grey: float | None = Field(
        description="registration RMS of the last step, grey levels (seen by the method)"
    )
    rms_floor_grey: float | None = Field(
        description="start-of-run photometric floor of that RMS (null while it is measured)"
    )
    v: list[float] = Field(description="commanded translational velocity, camera frame, m/s")
    omega: list[float] = Field(description="commanded rotational velocity, camera frame, rad/s")
    translation_error_mm: float = Field(
        description="GROUND TRUTH (simulation only, never seen by the method): camera to reference, mm"
    )
    rotation_error_deg: float = Field(
        description="GROUND TRUTH (simulation only, never seen by the method): camera to reference, °"
    )
    reason: str = Field(description="why the run ended (or failed)")
    message: str = Field(description="the last engine fault, if any")


def state_of(s: Snapshot) -> State:
    last = s.telemetry(s.n - 1) if s.n else {"rms": [np.nan], "rms_floor": [np.nan]}
    return State(
        scenario=s.scenario.name,
        phase=s.phase,
        playing=s.playing,
        step=s.k,
        hz=s.rate(),
        eps=[_num(e) for e in s.eps],
        eps_v_norm=_num(np.linalg.norm(s.eps[:3])),
        eps_w_norm=_num(np.linalg.norm(s.eps[3:])),
        rms_grey=_num(last["rms"][-1]),
        rms_floor_grey=_num(last["rms_floor"][-1]),
        v=s.twist[:3].tolist(),
        omega=s.twist[3:].tolist(),
        translation_error_mm=1000.0 * float(np.linalg.norm(s.t_err)),
        rotation_error_deg=float(np.degrees(np.linalg.norm(s.r_err))),
        reason=s.reason,
        message=s.message,
    )


class ScenarioChoice(BaseModel):
    """Select a shipped scenario (a reset), with optional dotted-key overrides."""

    model_config = STRICT
    name: ScenarioName
    overrides: Overrides = {}


class ScenarioInfo(BaseModel):
    name: str
    available: list[str]
    scenario: dict[str, Any] = Field(description="the full live scenario, including live changes")


class RunRequest(BaseModel):
    """A headless run of a shipped scenario with dotted-key overrides, beside the live one."""

    model_config = STRICT
    scenario: ScenarioName = "plane"
    overrides: Overrides = {}


class RunInfo(BaseModel):
    id: str
    scenario: str
    status: Literal["running", "done", "failed", "cancelled"]
    step: int
    max_steps: int
    created: float
    error: str
    summary: dict[str, Any] | None


class TelemetryTable(BaseModel):
    """Per-step telemetry (JSON; NaN → null).  ``data``: field name → one value (or list) per step."""

    since: int
    next: int
    k: list[int]
    data: dict[str, list[Any]]


class PNGResponse(Response):
    media_type = "image/png"


def _problems(errors: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """At most MAX_PROBLEMS items of loc, msg, type and (for settings) the allowed range; never
    the input itself (it may be huge, or NaN, which JSON cannot carry)."""
    items = []
    for e in errors[:MAX_PROBLEMS]:
        loc = [p if isinstance(p, int) else clip(str(p)) for p in e.get("loc", ())]
        item = {"loc": loc, "msg": clip(str(e.get("msg", ""))), "type": str(e.get("type", ""))}
        names = [p for p in loc if isinstance(p, str) and p in RANGES]
        items.append({**item, "allowed": RANGES[names[0]]} if names else item)
    if len(errors) > MAX_PROBLEMS:
        more = len(errors) - MAX_PROBLEMS
        items.append({"loc": ["body"], "msg": f"and {more} more problems", "type": "too_many_errors"})
    return items


def _table(arrays: dict[str, np.ndarray], since: int, fmt: str | None, accept: str) -> Response:
    """Telemetry from step ``since`` on, as JSON (NaN → null) or CSV (one row per step)."""
    n = len(arrays["t"])
    k = list(range(since, since + n))
    if fmt == "csv" or (fmt is None and "text/csv" in accept):
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(["k", *columns()])
        if n:
            M = np.column_stack([a.reshape(n, -1) for a in arrays.values()])
            w.writerows([i, *row] for i, row in zip(k, M.tolist(), strict=True))
        return Response(buf.getvalue(), media_type="text/csv; charset=utf-8")
    data = {name: np.where(np.isfinite(a), a, None).tolist() for name, a in arrays.items()}
    return JSONResponse({"since": since, "next": since + n, "k": k, "data": data})


def create_app(
    engine: Engine, runs: RunManager, *, viewer_url: str = "", policy: Policy | None = None
) -> FastAPI:
    """The FastAPI application over a running engine and a scripted-run manager, behind the
    request checks of ``policy`` (default: loopback only, no token)."""
    app = FastAPI(
        title="dvs — direct visual servoing demonstrator",
        description="Drive the live closed loop (Silveira & Malis 2012) and run headless scripted runs.",
        version="0.1.0",
    )
    app.add_middleware(Guard, policy=policy or Policy())

    @app.exception_handler(RequestValidationError)
    async def _invalid(_: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse({"detail": _problems(jsonable_encoder(exc.errors()))}, status_code=422)

    async def command(kind: CommandKind, arg: Any = None, loc: list[str] | None = None) -> Snapshot:
        """Run an engine command without holding a thread; its failures as 422 / 429 / 503."""
        try:
            engine.check(kind, arg)  # a bad change is refused at once, before it queues
            return await engine.acall(kind, arg)
        except ValueError as exc:
            raise unprocessable(loc or ["body"], exc) from exc
        except QueueFull as exc:
            raise HTTPException(429, detail=str(exc)) from exc
        except (CommandTimeout, EngineStopped) as exc:
            raise HTTPException(503, detail=str(exc)) from exc
        except Exception as exc:  # a scenario the library could not build: still the input's fault
            traceback.print_exc(file=sys.stderr)
            raise unprocessable(loc or ["body"], RuntimeError(f"cannot build it: {exc!r}")) from exc

    @app.get("/", summary="links", responses=READ)
    async def index() -> dict[str, str]:
        return {"docs": "/docs", "viewer": viewer_url, "state": "/state"}

    @app.get("/state", summary="state of the live run", responses=READ)
    async def state() -> State:
        return state_of(engine.snapshot)

    def add_section(section: Section) -> None:
        model = section.model
        effect = "applied to the running loop" if section.live else "starts a new run (reset)"

        async def get_section():
            return section.read(engine.snapshot.scenario)

        async def put_section(update):
            ov = section.overrides(engine.snapshot.scenario, update)
            snap = await command("update", ov, ["body"]) if ov else engine.snapshot
            return section.read(snap.scenario)

        get_section.__annotations__ = {"return": model}
        put_section.__annotations__ = {"update": model, "return": model}
        path = f"/{section.name}"
        app.get(path, summary=f"{section.name} (live values)", responses=READ)(get_section)
        app.put(path, summary=f"change {section.name}: {effect}; omitted fields unchanged", responses=CHANGE)(
            put_section
        )

    for section in SECTIONS.values():
        add_section(section)

    def scenario_info(sc: Scenario) -> ScenarioInfo:
        return ScenarioInfo(name=sc.name, available=list_scenarios(), scenario=sc.model_dump(mode="json"))

    @app.get("/scenario", summary="the live scenario and the list of scenarios", responses=READ)
    async def get_scenario() -> ScenarioInfo:
        return scenario_info(engine.snapshot.scenario)

    @app.put("/scenario", summary="select a shipped scenario (reset)", responses=CHANGE)
    async def put_scenario(choice: ScenarioChoice) -> ScenarioInfo:
        snap = await command("select", (choice.name, choice.overrides), ["body", "overrides"])
        return scenario_info(snap.scenario)

    @app.post(
        "/run/{action}", summary="start, pause, single-step or reset the live run", responses=documented(
            400, 409, 413, 415, 422, 429, 503
        )
    )
    async def run(action: Literal["start", "pause", "step", "reset"]) -> State:
        try:
            return state_of(await command(action))
        except HTTPException as exc:
            if exc.status_code == 422:  # the action is valid; the run's state does not allow it
                raise HTTPException(409, detail=exc.detail[0]["msg"]) from exc
            raise

    @app.get(
        "/telemetry",
        summary="per-step telemetry of the live run (JSON, or CSV)",
        responses={**READ, **CSV},
    )
    def telemetry(
        request: Request,
        since: int = Query(0, ge=0, le=10**9, description="first step"),
        format: Literal["json", "csv"] | None = Query(
            None, description="default: JSON unless Accept: text/csv"
        ),
    ) -> TelemetryTable:
        return _table(engine.snapshot.telemetry(since), since, format, request.headers.get("accept", ""))

    @app.get(
        "/images/{which}.png",
        summary="reference, current or photometric error image",
        response_class=PNGResponse,
        responses={**documented(404, 422, png=True), **PNG},
    )
    def image(
        which: Literal["reference", "current", "error"],
        overlay: bool = Query(True, description="draw the template and the control-point paths"),
    ) -> PNGResponse:
        snap = engine.snapshot
        img = getattr(snap.views, which)
        if img is None:
            raise HTTPException(404, detail=f"no {which} image before the first step")
        if overlay:
            tel = snap.telemetry()
            box = snap.template_box if which != "current" else None
            img = annotate(
                img, box=box, planned=tel["cp_planned"], actual=tel["cp_actual"], p_star=snap.p_star
            )
        return PNGResponse(png(img))

    # ------------------------------------------------------------------ scripted runs
    def record(run_id: str):
        try:
            return runs.get(run_id)
        except KeyError as exc:
            raise HTTPException(404, detail=str(exc.args[0])) from exc

    RunId = Annotated[str, Path(max_length=32)]

    @app.post(
        "/runs", status_code=202, summary="start a headless scripted run", responses=documented(
            400, 409, 413, 415, 422, 429
        )
    )
    def create_run(req: RunRequest) -> RunInfo:
        base = load_scenario(req.scenario)
        try:
            sc = base.with_overrides(req.overrides, context=served(base))
        except ValueError as exc:
            raise unprocessable(["body", "overrides"], exc) from exc
        try:
            return runs.submit(sc).describe()
        except Busy as exc:
            raise HTTPException(429, detail=str(exc)) from exc
        except Full as exc:
            raise HTTPException(409, detail=str(exc)) from exc

    @app.get("/runs", summary="all scripted runs", responses=READ)
    def list_runs() -> list[RunInfo]:
        return [r.describe() for r in runs.records()]

    @app.get("/runs/{run_id}", summary="status and summary of a scripted run", responses=documented(404, 422))
    def get_run(run_id: RunId) -> RunInfo:
        return record(run_id).describe()

    @app.get(
        "/runs/{run_id}/telemetry",
        summary="telemetry of a finished scripted run",
        responses={**documented(404, 409, 422), **CSV},
    )
    def run_telemetry(
        run_id: RunId,
        request: Request,
        since: int = Query(0, ge=0, le=10**9),
        format: Literal["json", "csv"] | None = Query(None),
    ) -> TelemetryTable:
        rec = record(run_id)
        if rec.result is None:
            raise HTTPException(409, detail=f"run {run_id} has no result yet (status {rec.status})")
        arrays = {k: v[since:] for k, v in rec.result.arrays.items()}
        return _table(arrays, since, format, request.headers.get("accept", ""))

    @app.get(
        "/runs/{run_id}/figures/{name}.png",
        summary=f"figure of a finished run: {', '.join(FIGURES)}",
        response_class=PNGResponse,
        responses={**documented(404, 409, 422, png=True), **PNG},
    )
    def run_figure(run_id: RunId, name: Literal[FIGURES]) -> PNGResponse:
        record(run_id)
        try:
            return PNGResponse(runs.figure(run_id, name))
        except KeyError as exc:
            raise HTTPException(404, detail=str(exc.args[0])) from exc
        except NotReady as exc:
            raise HTTPException(409, detail=str(exc)) from exc

    @app.delete(
        "/runs/{run_id}",
        status_code=204,
        summary="cancel (if running) and delete a scripted run",
        responses=documented(404, 422),
    )
    def delete_run(run_id: RunId) -> Response:
        record(run_id)
        runs.delete(run_id)
        return Response(status_code=204)

    serve_docs_offline(app)
    app.include_router(lessons_router())
    app.include_router(comparisons_router(manager_for(engine)))
    return app
