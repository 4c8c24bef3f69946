"""What the REST routers share: the request limits and the documented error responses.

Every router (app.api, app.compare, app.lessons_api) declares its errors with :func:`documented`, so
the OpenAPI lists each status code and content type the server can answer (the fuzz test checks it).
"""

# no `from __future__ import annotations`: FastAPI reads these annotations

from typing import Annotated, Any, Literal

from fastapi import HTTPException
from pydantic import BaseModel, ConfigDict, Field, StringConstraints

from dvs_core.scenarios import list_scenarios

from .security import MAX_BODY
from .settings import describe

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


def documented(*codes: int, png: bool = False) -> dict[int | str, dict[str, Any]]:
    """Documented errors (with 401 and 403, which any request can meet).  ``png``: for a route whose
    own media type is PNG, under which FastAPI would file the error model."""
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
    }
    if png:
        problem = {"application/json": {"schema": {"$ref": "#/components/schemas/Problem"}}}
        return {c: {"description": why[c], "content": problem} for c in (401, 403, *codes)}
    return {c: {"model": Problem, "description": why[c]} for c in (401, 403, *codes)}


READ = documented(422)
CHANGE = documented(400, 413, 415, 422, 429, 503)
PNG = {200: {"content": {"image/png": {}}, "description": "PNG image"}}
CSV = {200: {"content": {"text/csv": {"schema": {"type": "string"}}}, "description": "JSON or CSV"}}
