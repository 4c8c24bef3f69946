"""Path planning of Section III-C: desired signal ε*(t) (23) and its time derivative.

Linear path (24): ε*(t) = ε*(0)(1 − t/T), with ε*(0) = ε(0).  Geodesic replanning (26) of the
rotational part: ε*_ω(t) = ε_ω(t)(1 − t/T).  For t ≥ T, ε* = 0 and ∂ε*/∂t = 0, so the law (27)
becomes (20).  T = waypoints · T_s (the paper uses T = 100 waypoints).

Derivative of (26): the desired rotation is replanned at every step from the current ε_ω(t), which
is held fixed over the step, so ∂ε*_ω/∂t = −ε_ω(t)/T (the term ε̇_ω (1 − t/T) is not fed forward:
it would make the law implicit in its own output).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]

__all__ = ["PlannedPath"]


@dataclass(frozen=True)
class PlannedPath:
    """A planned desired signal ε*(t), fixed by its start ε*(0) = ε(0) and duration T [s]."""

    eps0: F64
    duration: float
    geodesic: bool = True

    def __post_init__(self) -> None:
        if not self.duration > 0:
            raise ValueError(f"duration T must be > 0, got {self.duration}")
        eps0 = np.asarray(self.eps0, dtype=float).reshape(6)
        if not np.all(np.isfinite(eps0)):
            raise ValueError("eps0 must be finite")
        object.__setattr__(self, "eps0", eps0)

    def fraction_left(self, t: float) -> float:
        """1 − t/T clipped to [0, 1]."""
        return float(np.clip(1.0 - t / self.duration, 0.0, 1.0))

    def desired(self, t: float, eps_now: ArrayLike) -> tuple[F64, F64]:
        """(ε*(t), ∂ε*/∂t) by (24), with the rotational part replanned by (26) if ``geodesic``."""
        left = self.fraction_left(t)
        if left == 0.0:
            return np.zeros(6), np.zeros(6)
        start = self.eps0.copy()
        if self.geodesic:
            start[3:] = np.asarray(eps_now, dtype=float).reshape(6)[3:]
        return start * left, -start / self.duration
