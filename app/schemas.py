"""What the REST routers share: the request limits, the documented error responses, an engine command
as HTTP (:func:`engine_command`) and the telemetry table (:func:`telemetry_table`).

Every router (app.live_api, app.settings_api, app.runs_api, app.lessons_api, app.compare) declares its
errors with :func:`documented`, so the OpenAPI lists each status code and content type the server can
answer (the fuzz test checks it).
"""

# no `from __future__ import annotations`: FastAPI reads these annotations

import sys
import traceback
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
from fastapi import HTTPException, Response
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field, StringConstraints

from dvs_core.scenarios import list_scenarios
from dvs_core.sim.telemetry import csv_table

from .engine import CommandKind, CommandTimeout, Engine, EngineStopped, QueueFull, Snapshot
from .security import MAX_BODY
from .settings import describe

if TYPE_CHECKING:  # the checker sees a name; pydantic and the OpenAPI see the shipped set
    ScenarioName = str
else:
    ScenarioName = Literal[tuple(list_scenarios())]  # the shipped set: a name, never a path
OverrideKey = Annotated[str, StringConstraints(max_length=100)]
OVERRIDES_DOC = (
    "Dotted-key overrides of the scenario: each key is a path into the scenario (GET /scenario shows "
    "the whole tree), each value replaces that field and is validated like the scenario file "
    "(a bad key or value is a 422 naming it). Common keys: control.error (nonmetric (12), modified "
    "(16), plane (9), pose (4)), control.law (planned (24)/(27) or proportional (20)), control.lam and "
    "control.gamma (28), assumed.au / assumed.av (K̂ of (11), px), estimator.parallax (ρ* of (29)), "
    "estimator.photometric (30), stop.max_steps, initial.translation_cm / initial.rotation_deg "
    "(the start pose T_c*c)."
)
OVERRIDES_EXAMPLE = {"control.error": "plane", "assumed.au": 900.0, "stop.max_steps": 300}
Overrides = Annotated[
    dict[OverrideKey, Any],
    Field(max_length=64, description=OVERRIDES_DOC, examples=[OVERRIDES_EXAMPLE]),
]
STRICT = ConfigDict(extra="forbid", allow_inf_nan=False)


class Problem(BaseModel):
    """An error: a reason, or a list of problems each naming its field (``loc``)."""

    detail: str | list[dict[str, Any]]


MAX_PROBLEMS, MAX_MESSAGE = 20, 500  # a 422 body stays small whatever the request


def clip(text: str) -> str:
    """``text`` cut to MAX_MESSAGE characters."""
    return text if len(text) <= MAX_MESSAGE else text[: MAX_MESSAGE - 3] + "..."


def unprocessable(loc: list[Any], exc: BaseException, *, prefix: str = "") -> HTTPException:
    """A 422 with one problem naming the field ``loc``: ``prefix`` + the reason of ``exc``."""
    problem = {"loc": loc, "msg": clip(prefix + describe(exc)), "type": "value_error"}
    return HTTPException(422, detail=[problem])


Responses = dict[int | str, dict[str, Any]]  # FastAPI's ``responses``


def documented(*codes: int, binary: bool = False) -> Responses:
    """Documented errors (with 401 and 403, which any request can meet).  ``binary``: for a route whose
    own media type is not JSON (PNG, zip), under which FastAPI would file the error model."""
    why = {
        400: "the body is not parseable JSON (e.g. nested too deep)",
        401: "the server runs with a token and the request has none (or a wrong one)",
        403: "Host or Origin is not this server's",
        404: "no such resource",
        409: "not possible in the current state",
        413: f"request body over {MAX_BODY} bytes",
        415: "request body is not JSON",
        422: "invalid input: each problem names its field",
        429: "too many commands or runs pending; retry later",
        503: "the engine did not take the command in time (dropped), or is stopped",
        507: "the run store's disk quota is reached (dvs serve --quota); delete runs first",
    }
    if binary:
        problem = {"application/json": {"schema": {"$ref": "#/components/schemas/Problem"}}}
        return {c: {"description": why[c], "content": problem} for c in (401, 403, *codes)}
    return {c: {"model": Problem, "description": why[c]} for c in (401, 403, *codes)}


READ = documented(422)
CHANGE = documented(400, 413, 415, 422, 429, 503)
PNG: Responses = {200: {"content": {"image/png": {}}, "description": "PNG image"}}
CSV: Responses = {
    200: {"content": {"text/csv": {"schema": {"type": "string"}}}, "description": "JSON or CSV"}
}


ZIP: Responses = {200: {"content": {"application/zip": {}}, "description": "zip archive"}}
VIDEO: Responses = {200: {"content": {"video/mp4": {}, "image/gif": {}}, "description": "MP4 or GIF"}}


class PNGResponse(Response):
    media_type = "image/png"


class ZipResponse(Response):
    media_type = "application/zip"


class VideoResponse(Response):
    media_type = "video/mp4"


class RunRequest(BaseModel):
    """A headless run of a shipped scenario with dotted-key overrides, beside the live one."""

    model_config = STRICT
    scenario: ScenarioName = "plane"
    overrides: Overrides = {}


class TelemetryTable(BaseModel):
    """Per-step telemetry (JSON; NaN → null).  ``data``: field name → one value (or list) per step."""

    since: int
    next: int
    k: list[int]
    data: dict[str, list[Any]]


def telemetry_table(arrays: dict[str, np.ndarray], since: int, fmt: str | None, accept: str) -> Response:
    """Telemetry from step ``since`` on, as JSON (NaN → null) or CSV (one row per step)."""
    n = len(arrays["t"])
    if fmt == "csv" or (fmt is None and "text/csv" in accept):
        return Response(csv_table(arrays, since), media_type="text/csv; charset=utf-8")
    k = list(range(since, since + n))
    null = np.array(None, dtype=object)  # what np.where makes of None: JSON null where not finite
    data = {name: np.where(np.isfinite(a), a, null).tolist() for name, a in arrays.items()}
    return JSONResponse({"since": since, "next": since + n, "k": k, "data": data})


async def engine_command(
    engine: Engine, kind: CommandKind, arg: Any = None, loc: list[str] | None = None
) -> Snapshot:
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
