"""``POST /runs/batch``: many scripted runs queued in one request, all or none.

Either a list (``{"runs": [{"scenario": ..., "overrides": {...}}, ...]}``) or a sweep of one scenario:
``grid`` gives each key a list of values and every combination is run; ``random`` gives each key a
uniform range and ``n`` samples are drawn (from ``seed``, so the same request makes the same runs) for
each grid point.  Like ``dvs sweep``, a study is a scenario and a sampling of its overrides; unlike it,
the runs are stored one by one and can be read, filtered and exported while the rest are queued.
"""

# no `from __future__ import annotations`: pydantic reads these annotations

import itertools
import math
from dataclasses import dataclass
from typing import Annotated, Any, Self

import numpy as np
from pydantic import BaseModel, Field, model_validator

from .schemas import STRICT, OverrideKey, Overrides, RunRequest, ScenarioName

MAX_BATCH = 1000  # runs per request (the queue holds several batches)


class Uniform(BaseModel):
    """A range sampled uniformly: floats in [low, high), or (``integer``) integers in [low, high]."""

    model_config = STRICT
    low: float
    high: float
    integer: bool = False

    @model_validator(mode="after")
    def _ordered(self) -> Self:
        if not self.low <= self.high:
            raise ValueError(f"low ({self.low}) must not exceed high ({self.high})")
        if self.integer and not (self.low.is_integer() and self.high.is_integer()):
            raise ValueError(f"an integer range needs whole bounds, not {self.low}..{self.high}")
        return self


class Sweep(BaseModel):
    """One scenario, run for every combination of ``grid`` and ``n`` random samples of ``random``."""

    model_config = STRICT
    scenario: ScenarioName = "plane"
    overrides: Overrides = {}  # applied to every run
    grid: Annotated[
        dict[OverrideKey, Annotated[list[Any], Field(min_length=1, max_length=MAX_BATCH)]],
        Field(max_length=8, examples=[{"control.lam": [0.05, 0.1, 0.2]}]),
    ] = {}
    random: Annotated[
        dict[OverrideKey, Uniform],
        Field(max_length=16, examples=[{"assumed.au": {"low": 400, "high": 800}}]),
    ] = {}
    n: int = Field(1, ge=1, le=MAX_BATCH, description="random samples per grid point")
    seed: int = Field(0, ge=0, le=2**32 - 1, description="of the random samples")

    @model_validator(mode="after")
    def _coherent(self) -> Self:
        if self.n > 1 and not self.random:
            raise ValueError("n > 1 repeats the same run (runs are deterministic); give random ranges")
        for a, b in (("overrides", "grid"), ("overrides", "random"), ("grid", "random")):
            if both := sorted(set(getattr(self, a)) & set(getattr(self, b))):
                raise ValueError(f"{', '.join(both)} given in both {a} and {b}")
        return self


class BatchRequest(BaseModel):
    """Exactly one of ``runs`` (a list) and ``sweep``."""

    model_config = STRICT
    runs: Annotated[list[RunRequest], Field(min_length=1, max_length=MAX_BATCH)] | None = None
    sweep: Sweep | None = None

    @model_validator(mode="after")
    def _one(self) -> Self:
        if (self.runs is None) == (self.sweep is None):
            raise ValueError("give exactly one of runs (a list) and sweep")
        return self


class BatchTooLarge(ValueError):
    """The sweep makes more runs than a batch may hold."""

    field = "sweep"


@dataclass(frozen=True)
class Planned:
    """One run of a batch, before its scenario is built; ``loc``: where its problems are in the body."""

    scenario: str
    overrides: dict[str, Any]
    loc: tuple[str | int, ...]


def expand(req: BatchRequest) -> list[Planned]:
    """The runs ``req`` asks for, in order (a sweep: the grid's combinations in the order given, the
    random samples within each)."""
    if req.runs is not None:
        return [Planned(r.scenario, r.overrides, ("runs", i, "overrides")) for i, r in enumerate(req.runs)]
    sw = req.sweep
    assert sw is not None  # BatchRequest._one
    total = math.prod(len(v) for v in sw.grid.values()) * sw.n
    if total > MAX_BATCH:
        raise BatchTooLarge(f"the sweep makes {total} runs; a batch holds at most {MAX_BATCH}")
    rng = np.random.default_rng(sw.seed)
    keys = list(sw.grid)
    out = []
    for combo in itertools.product(*sw.grid.values()):
        for _ in range(sw.n):
            sample = {key: _draw(rng, r) for key, r in sw.random.items()}
            out.append(
                Planned(
                    sw.scenario, {**sw.overrides, **dict(zip(keys, combo, strict=True)), **sample}, ("sweep",)
                )
            )
    return out


def _draw(rng: np.random.Generator, r: Uniform) -> float | int:
    if r.integer:
        return int(rng.integers(int(r.low), int(r.high), endpoint=True))
    return float(rng.uniform(r.low, r.high))
