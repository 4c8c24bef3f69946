"""The photometric floor of a run and the checks the loop makes against it (no ground truth).

With the current image I and the reference I* both noisy (σ) and a correct warp, the residual of
(32) is r = n − n* + m, m the model and interpolation error, so RMS² ≈ 2σ² + ⟨m²⟩.  At the start of a
run the object is seen from far and resampled (⟨m²⟩ largest); at the goal the current view is the
reference view and m → 0.  A correct estimate therefore never explains the image much worse than it
did at the start: over the shipped scenarios the RMS stays ≤ 1.014 × its start-of-run value.

The floor is the median RMS of the first :data:`FLOOR_FRAMES` registrations (re-measured after a live
change of the world: lighting or noise).  The limit is ``RATIO · floor + MARGIN``: the ratio leaves
room for lighting changes the photometric model absorbs imperfectly, the margin (grey levels) covers
8-bit quantisation and very low floors.  Above the limit

* at convergence (‖ε‖ below tolerance) the run is "suspect", not converged: ε ≈ 0 although the
  estimate no longer explains the image, so the camera may not be at the goal;
* for :data:`DIVERGE_STEPS` consecutive steps the registration is diverging (a slow drift of the
  estimate, seen as a rising RMS) and the robot is stopped.
"""

from __future__ import annotations

import numpy as np

FLOOR_FRAMES = 5
RATIO = 1.5
MARGIN = 1.0
DIVERGE_STEPS = 10

__all__ = ["DIVERGE_STEPS", "FLOOR_FRAMES", "MARGIN", "RATIO", "RmsWatch"]


class RmsWatch:
    """Start-of-run photometric floor, the limit above it and the count of steps over the limit."""

    def __init__(self) -> None:
        self.rebase()

    def rebase(self) -> None:
        """Measure the floor again from the next registrations (after a change of the world)."""
        self._first: list[float] = []
        self.floor: float | None = None
        self.above = 0

    @property
    def limit(self) -> float:
        """RATIO · floor + MARGIN (grey levels); infinite while the floor is being measured."""
        return np.inf if self.floor is None else RATIO * self.floor + MARGIN

    def observe(self, rms: float) -> None:
        """One successful registration's RMS (grey levels)."""
        if self.floor is None:
            self._first.append(float(rms))
            if len(self._first) == FLOOR_FRAMES:
                self.floor = float(np.median(self._first))
            return
        self.above = self.above + 1 if rms > self.limit else 0

    @property
    def diverging(self) -> bool:
        return self.above >= DIVERGE_STEPS

    def suspect(self, rms: float) -> bool:
        return rms > self.limit

    def describe(self, rms: float) -> str:
        return (
            f"registration RMS {rms:.2f} grey levels > {self.limit:.2f} "
            f"({RATIO:g} × start-of-run floor {self.floor:.2f} + {MARGIN:g})"
        )
