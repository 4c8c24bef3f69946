"""The live run's settings over REST (tag "settings"): one GET/PUT pair per section of
:data:`app.settings.SECTIONS` (/gains, /calibration, /lighting live; /method resets) and the scenario.

    GET/PUT /gains /calibration /lighting /method    omitted fields unchanged
    GET/PUT /scenario                               select a shipped scenario (a reset), with overrides

A change is an engine command (app.engine): refused at once with a 422 naming the field and its
``allowed`` range, else queued.
"""

# no `from __future__ import annotations`: FastAPI reads the generated section models' annotations

from typing import Any

from fastapi import APIRouter
from pydantic import BaseModel, Field

from dvs_core.scenarios import Scenario, list_scenarios

from .engine import Engine
from .schemas import CHANGE, READ, STRICT, Overrides, ScenarioName, engine_command
from .settings import SECTIONS, Section

TAG = "settings"


class ScenarioChoice(BaseModel):
    """Select a shipped scenario (a reset), with optional dotted-key overrides."""

    model_config = STRICT
    name: ScenarioName
    overrides: Overrides = {}


class ScenarioInfo(BaseModel):
    name: str
    available: list[str]
    scenario: dict[str, Any] = Field(description="the full live scenario, including live changes")


def _scenario_info(sc: Scenario) -> ScenarioInfo:
    return ScenarioInfo(name=sc.name, available=list_scenarios(), scenario=sc.model_dump(mode="json"))


def _add_section(router: APIRouter, engine: Engine, section: Section) -> None:
    """GET and PUT /{section.name}, typed by the section's generated model."""
    model = section.model
    effect = "applied to the running loop" if section.live else "starts a new run (reset)"

    async def get_section():
        return section.read(engine.snapshot.scenario)

    async def put_section(update):
        ov = section.overrides(engine.snapshot.scenario, update)
        snap = await engine_command(engine, "update", ov, ["body"]) if ov else engine.snapshot
        return section.read(snap.scenario)

    get_section.__annotations__ = {"return": model}
    put_section.__annotations__ = {"update": model, "return": model}
    path = f"/{section.name}"
    router.get(path, summary=f"{section.name} (live values)", responses=READ)(get_section)
    router.put(path, summary=f"change {section.name}: {effect}; omitted fields unchanged", responses=CHANGE)(
        put_section
    )


def settings_router(engine: Engine) -> APIRouter:
    """GET/PUT of every settings section and of /scenario over the live ``engine``."""
    router = APIRouter(tags=[TAG])
    for section in SECTIONS.values():
        _add_section(router, engine, section)

    @router.get("/scenario", summary="the live scenario and the list of scenarios", responses=READ)
    async def get_scenario() -> ScenarioInfo:
        return _scenario_info(engine.snapshot.scenario)

    @router.put("/scenario", summary="select a shipped scenario (reset)", responses=CHANGE)
    async def put_scenario(choice: ScenarioChoice) -> ScenarioInfo:
        snap = await engine_command(engine, "select", (choice.name, choice.overrides), ["body", "overrides"])
        return _scenario_info(snap.scenario)

    return router
