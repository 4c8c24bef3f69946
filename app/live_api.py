"""The live run over REST: its state, commands, telemetry and images (tag "live run").

    GET  /                     links (docs, viewer, state)
    GET  /state                phase, step, ε (12), registration RMS, twist, GROUND-TRUTH pose error
    POST /run/{action}         start, pause, step, reset (409 when the run's state does not allow it)
    GET  /telemetry?since=K[&format=csv]
    GET  /images/{reference,current,error}.png[?overlay=false]
    GET  /video.{mp4,gif}[?fps=25]   the run so far as a video, from its telemetry (app.replay_view)

Handlers only read engine snapshots and post commands (app.engine).
"""

# no `from __future__ import annotations`: FastAPI reads the response models' annotations

from typing import Any, Literal

import numpy as np
from fastapi import APIRouter, HTTPException, Query, Request, Response
from pydantic import BaseModel, Field

from dvs_core.sim import Phase
from dvs_core.sim.overlay import annotate, png, whole_planned_path
from dvs_core.sim.video import MAX_FPS

from .engine import Engine, Snapshot
from .replay_view import MAX_FRAMES, VIDEO_FPS, TooLong, video_bytes
from .schemas import (
    CSV,
    PNG,
    READ,
    VIDEO,
    PNGResponse,
    TelemetryTable,
    VideoResponse,
    documented,
    engine_command,
    telemetry_table,
)

TAG = "live run"


def _num(x: float | np.floating) -> float | None:
    return float(x) if np.isfinite(x) else None


class State(BaseModel):
    """The live run: phase, step, what the method sees (control error ε (12), registration RMS and its
    start-of-run floor), the commanded twist and, marked as such, the GROUND-TRUTH pose error."""

    scenario: str
    phase: Phase = Field(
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
    notice: str = Field(
        description="what the engine is busy with before it takes commands, e.g. 'compiling the "
        "estimator (first run only)…' after a start (commands sent meanwhile are held, then "
        "applied); empty once it is ready"
    )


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
        notice=s.notice,
    )


def live_router(engine: Engine, *, viewer_url: str = "") -> APIRouter:
    """GET /, /state, /telemetry, /images/...; POST /run/{action} over the live ``engine``."""
    router = APIRouter(tags=[TAG])

    @router.get("/", summary="links", responses=READ)
    async def index() -> dict[str, str]:
        return {"docs": "/docs", "viewer": viewer_url, "state": "/state"}

    @router.get("/state", summary="state of the live run", responses=READ)
    async def state() -> State:
        return state_of(engine.snapshot)

    @router.post(
        "/run/{action}",
        summary="start, pause, single-step or reset the live run",
        responses=documented(400, 409, 413, 415, 422, 429, 503),
    )
    async def run(action: Literal["start", "pause", "step", "reset"]) -> State:
        try:
            return state_of(await engine_command(engine, action))
        except HTTPException as exc:
            if exc.status_code == 422:  # the action is valid; the run's state does not allow it
                problems: Any = exc.detail  # engine_command's list of problems
                raise HTTPException(409, detail=problems[0]["msg"]) from exc
            raise

    @router.get(
        "/telemetry",
        summary="per-step telemetry of the live run (JSON, or CSV)",
        response_model=TelemetryTable,  # the JSON form; telemetry_table answers JSON or CSV
        responses={**READ, **CSV},
    )
    def telemetry(
        request: Request,
        since: int = Query(0, ge=0, le=10**9, description="first step"),
        format: Literal["json", "csv"] | None = Query(
            None, description="default: JSON unless Accept: text/csv"
        ),
    ) -> Response:
        accept = request.headers.get("accept", "")
        return telemetry_table(engine.snapshot.telemetry(since), since, format, accept)

    @router.get(
        "/images/{which}.png",
        summary="reference, current or photometric error image",
        response_class=PNGResponse,
        responses={**documented(404, 422, binary=True), **PNG},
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
            box = snap.feature_box if which != "current" else None
            plan = whole_planned_path(tel, snap.p_star, snap.scenario.control.law)
            img = annotate(
                img,
                box=box,
                plan=plan,
                planned=tel["cp_planned"],
                actual=tel["cp_actual"],
                p_star=snap.p_star,
            )
        return PNGResponse(png(img))

    @router.get(
        "/video.{fmt}",
        summary="the live run so far as a video: the view's panels and the camera's 3-D path",
        description="Made from the telemetry (the images rendered again at the recorded poses, as the "
        "view's replay shows them): MP4 (H.264) or GIF. 409 before the first step or while the run plays "
        f"(pause it first); 422 beyond {MAX_FRAMES} frames, naming the highest fps that fits.",
        response_class=VideoResponse,
        responses={**documented(409, 422, binary=True), **VIDEO},
    )
    def video(
        fmt: Literal["mp4", "gif"],
        fps: float = Query(VIDEO_FPS, gt=0, le=MAX_FPS, description="frames per simulated second"),
    ) -> Response:
        try:
            data = video_bytes(engine, fmt, fps)
        except TooLong as exc:
            raise HTTPException(
                422, detail=[{"loc": ["query", "fps"], "msg": str(exc), "type": "value_error"}]
            ) from None
        except ValueError as exc:
            raise HTTPException(409, detail=str(exc)) from None
        return Response(data, media_type="video/mp4" if fmt == "mp4" else "image/gif")

    return router
