"""Closed-loop simulation: scenario → render → estimate → control → robot, with telemetry."""

from .loop import Simulation, StepInfo
from .telemetry import RunResult, Telemetry

__all__ = ["RunResult", "Simulation", "StepInfo", "Telemetry", "run_scenario"]


def run_scenario(name_or_scenario, overrides=None, *, progress=None) -> RunResult:
    """Load (or take) a scenario, apply dotted-key overrides, run it to the end."""
    from ..scenarios import Scenario, load_scenario

    sc = name_or_scenario if isinstance(name_or_scenario, Scenario) else load_scenario(name_or_scenario)
    if overrides:
        sc = sc.with_overrides(overrides)
    return Simulation(sc).run(progress=progress)
