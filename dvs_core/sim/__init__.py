"""Closed-loop simulation: scenario → render → estimate → control → robot, with telemetry."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .loop import Phase, Simulation, StepInfo
from .telemetry import RunResult, Telemetry

__all__ = ["Phase", "RunResult", "Simulation", "StepInfo", "Telemetry", "run_scenario"]


if TYPE_CHECKING:
    from ..scenarios import Scenario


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
    return Simulation(sc).run(progress=progress)
