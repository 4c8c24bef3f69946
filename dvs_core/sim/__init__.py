"""Closed-loop simulation: scenario → render → estimate → control → robot, with telemetry."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .loop import ClosedLoop, Phase, Simulation, StepInfo
from .photometric import PhotometricSimulation
from .telemetry import RunResult, Telemetry

__all__ = [
    "ClosedLoop",
    "Phase",
    "PhotometricSimulation",
    "RunResult",
    "Simulation",
    "StepInfo",
    "Telemetry",
    "make_simulation",
    "run_scenario",
]


if TYPE_CHECKING:
    from ..scenarios import Scenario


def make_simulation(scenario: Scenario) -> ClosedLoop:
    """The closed loop of ``scenario.method``: direct visual servoing (:class:`Simulation`) or the
    photometric baseline (:class:`PhotometricSimulation`)."""
    if scenario.method == "photometric":
        return PhotometricSimulation(scenario)
    return Simulation(scenario)


def run_scenario(
    name_or_scenario: str | Path | Scenario,
    overrides: dict[str, Any] | list[str] | None = None,
    *,
    progress: Callable[[int, StepInfo], None] | None = None,
) -> RunResult:
    """Load (or take) a scenario, apply dotted-key overrides, run it to the end."""
    from ..scenarios import Scenario, load_scenario

    sc = name_or_scenario if isinstance(name_or_scenario, Scenario) else load_scenario(name_or_scenario)
    if overrides:
        sc = sc.with_overrides(overrides)
    return make_simulation(sc).run(progress=progress)
