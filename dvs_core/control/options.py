"""Options of the controller (Section III), frozen and validated on construction (a bad field raises a
ValueError naming it), in the style of :mod:`dvs_core.estimation.options`.

The names of the errors and laws live here once (:data:`ErrorName`, :data:`LawName`): the scenario
models (:mod:`dvs_core.scenarios`) and, through them, the REST and GUI models take theirs from here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

from dvs_core.control.errors import CONTROL_ERRORS

__all__ = ["ControllerOptions", "ErrorName", "LawName"]

LawName = Literal["proportional", "planned"]
ErrorName = Literal["nonmetric", "modified", "plane", "pose"]


def _positive(name: str, value: float) -> float:
    v = float(value)
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return v


@dataclass(frozen=True, kw_only=True)
class ControllerOptions:
    """Settings of :class:`~dvs_core.control.Controller`.

    error:        name in CONTROL_ERRORS ("pose" is the oracle baseline reading the true pose).
    law:          "proportional" (20)–(21) with lambda_v, lambda_w (default 10 each, the λ of (28):
                  each law works with its own defaults, as in the scenarios' ControlSpec); or
                  "planned", the time-varying law (27) with the variable gain (28) (lam, gamma)
                  along the path (24)/(26);
                  for t ≥ T, ε* = 0 and it is (20) with Λ(t) of (28) still evaluated at the
                  current ‖ε_v‖ (equal to Λ(T) at t = T, and → λ I as ε_v → 0).
    waypoints:    T as a number of samples; T = waypoints · dt seconds.
    dt:           sampling period T_s [s] (one command per image).
    geodesic:     replan the rotational part by (26) (else the linear path (24) for all six).
    max_linear, max_angular: saturation of ‖v‖ [m/s] and ‖ω‖ [rad/s]; None = no limit.
    """

    error: ErrorName = "nonmetric"
    law: LawName = "proportional"
    lambda_v: float = 10.0
    lambda_w: float = 10.0
    lam: float = 10.0
    gamma: float = 10.0
    waypoints: int = 100
    dt: float = 1.0 / 30.0
    geodesic: bool = True
    max_linear: float | None = None
    max_angular: float | None = None

    def __post_init__(self) -> None:
        if self.error not in CONTROL_ERRORS:
            raise ValueError(f"error must be one of {sorted(CONTROL_ERRORS)}, got {self.error!r}")
        if self.law not in get_args(LawName):
            raise ValueError(f"law must be 'proportional' or 'planned', got {self.law!r}")
        for name in ("lambda_v", "lambda_w", "lam", "dt"):
            _positive(name, getattr(self, name))
        if not (np.isfinite(self.gamma) and self.gamma >= 0):
            raise ValueError(f"gamma must be a finite number >= 0, got {self.gamma!r}")
        if isinstance(self.waypoints, bool) or not isinstance(self.waypoints, int) or self.waypoints < 1:
            raise ValueError(f"waypoints must be an integer >= 1, got {self.waypoints!r}")
        if not isinstance(self.geodesic, bool):
            raise ValueError(f"geodesic must be a bool, got {self.geodesic!r}")
        for name in ("max_linear", "max_angular"):
            if getattr(self, name) is not None:
                _positive(name, getattr(self, name))

    @property
    def duration(self) -> float:
        """T = waypoints · T_s [s]."""
        return self.waypoints * self.dt
