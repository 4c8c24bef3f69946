"""The REST API (FastAPI; OpenAPI at /docs): the routers of each part, assembled, behind the checks.

Live run (app.live_api):       GET /, /state, /telemetry, /images/{reference,current,error}.png;
                               POST /run/{start,pause,step,reset}
Settings (app.settings_api):   GET/PUT /gains /calibration /lighting (live) and /method (resets);
                               GET/PUT /scenario
Scripted runs (app.runs_api):  POST /runs; POST /runs/batch; GET /runs[?filters]; GET /runs/store;
                               GET /runs/{id}[/telemetry|/figures/{figure,errors}.png|/export];
                               DELETE /runs/{id}
Lessons (app.lessons_api):     GET /lessons; GET /lessons/{name}
Comparisons (app.compare):     POST /comparisons; GET /comparisons[/{id}[/figure.png|/telemetry.csv]];
                               DELETE /comparisons/{id}

Each router carries its tag, so /docs groups the endpoints by part.  Invalid input is a 422 whose
items name the field (``loc``) and, for settings, its ``allowed`` range; non-finite numbers and
unknown fields are invalid everywhere.  Scenarios are named from the shipped set, textures too (never
a path); a scenario's cost is bounded (dvs_core.scenarios.served).  Every request passes the checks of
app.security (Host, Origin, JSON body ≤ 64 kB, optional token).  Engine commands are queued, bounded
and merged (app.engine): 429 when the queue is full, 503 when the engine does not take a command in
time (it is dropped).
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from .compare import TAG as COMPARISONS
from .compare import ComparisonManager, comparisons_router
from .docs_offline import serve_docs_offline
from .engine import Engine
from .lessons_api import TAG as LESSONS
from .lessons_api import lessons_router
from .live_api import TAG as LIVE
from .live_api import live_router
from .runs import RunManager
from .runs_api import TAG as RUNS
from .runs_api import runs_router
from .schemas import MAX_PROBLEMS, clip
from .security import Guard, Policy
from .settings import allowed_ranges
from .settings_api import TAG as SETTINGS
from .settings_api import settings_router

RANGES = allowed_ranges()
GROUPS = {  # the groups of /docs, in this order
    LIVE: "drive the live closed loop: state, start/pause/step/reset, telemetry, images",
    SETTINGS: "the live run's settings (gains, calibration, lighting live; method resets) and scenario",
    RUNS: "headless scripted runs beside the live one: telemetry and figures",
    LESSONS: "the guided experiments of the Lessons tab",
    COMPARISONS: "2-4 variants of one task side by side: one figure, one CSV",
}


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


async def _invalid(_: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)  # registered for that class only
    return JSONResponse({"detail": _problems(jsonable_encoder(exc.errors()))}, status_code=422)


def create_app(
    engine: Engine,
    runs: RunManager,
    comparisons: ComparisonManager,
    *,
    viewer_url: str = "",
    policy: Policy | None = None,
) -> FastAPI:
    """The FastAPI application over a running engine, a scripted-run manager and the comparisons
    (the Lessons tab's too), behind the request checks of ``policy`` (default: loopback only, no
    token)."""
    app = FastAPI(
        title="dvs — direct visual servoing demonstrator",
        description="Drive the live closed loop (Silveira & Malis 2012) and run headless scripted runs.",
        version="0.1.0",
        openapi_tags=[{"name": n, "description": d} for n, d in GROUPS.items()],
    )
    app.add_middleware(Guard, policy=policy or Policy())
    app.exception_handler(RequestValidationError)(_invalid)
    app.include_router(live_router(engine, viewer_url=viewer_url))
    app.include_router(settings_router(engine))
    app.include_router(runs_router(runs))
    serve_docs_offline(app)
    app.include_router(lessons_router())
    app.include_router(comparisons_router(comparisons))
    return app
