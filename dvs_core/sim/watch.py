"""Checks the loop makes on itself without ground truth: the photometric floor, the error trend and
the settled error the convergence test reads.

With the current image I and the reference I* both noisy (σ) and a correct warp, the residual of
(32) is r = n − n* + m, m the model and interpolation error, so RMS² ≈ 2σ² + ⟨m²⟩.  At the start of a
run the object is seen from far and resampled (⟨m²⟩ largest); at the goal the current view is the
reference view and m → 0.  A correct estimate therefore never explains the image much worse than it
did at the start: over the shipped scenarios the RMS stays close to its start-of-run value.

The floor is the median RMS of the first :data:`FLOOR_FRAMES` registrations (re-measured after a live
change of the world: lighting or noise).  The limit is ``RATIO · floor + MARGIN``: the ratio leaves
room for lighting changes the photometric model absorbs imperfectly, the margin (grey levels) covers
8-bit quantisation and very low floors.  Above the limit

* at convergence (‖ε‖ below tolerance) the run is "suspect", not converged: ε ≈ 0 although the
  estimate no longer explains the image, so the camera may not be at the goal;
* for :data:`DIVERGE_STEPS` consecutive steps the registration is diverging (a slow drift of the
  estimate, seen as a rising RMS) and the robot is stopped.

``ErrorTrend``: once the law is the regulation (20) (t ≥ T for the planned law (27), at once for the
proportional one), ε decays near a correct estimate.  If the median of ‖ε‖ over the last
:data:`WINDOW` steps grows to :data:`GROWTH` times its minimum since then (and is 10× above its
tolerance) while the robot obeys the law, the estimate is inconsistent with the motion (a wrong ρ*/G
split) and the robot is stopped.  The norm is that of the whole ε = (ε_v, ε_ω): in the linearised
loop ε_{k+1} = (I − λT_s L) ε_k it never grows (the largest ‖(I − λT_s L)^k‖₂ is 0.94–0.99 for α̂
from α/2 to 1.8 α, with the gain boost of control/rate.py), while one part alone can: from a state
with ε_v = 0, ‖ε_v‖ rises to 0.9 ‖ε_ω‖ as the rotation is corrected (translation and rotation are
coupled, control/rate.py), e.g. after a change of the estimate's model moved ε.
The median ignores the step-to-step noise of ε_ω near the goal.  On the shipped scenarios the median
does not grow; on runaways it grows several-fold while their RMS rises only a little.

Near the noise floor a doubling of the median is not evidence by itself: the minimum of many windowed
medians is the luckiest window, and the median of a noise-dominated ‖ε‖ scales with the noise.  The rise
must therefore also be significant against the noise of ‖ε‖ itself: med − min > :data:`SIGNIFICANCE` · σ,
σ the robust step-to-step noise of the window, 1.4826 · MAD(Δ‖ε‖)/√2 (the first differences of a smooth
decay are nearly equal and add nothing; those of white noise of σ have a spread of σ√2).  The median of a
noise-dominated ‖ε‖ is about 2.6 σ of that noise, so a noise level that grows fails this test unless it
grows a lot, while a runaway's median grows smoothly over a small σ.  In simulation (ε decaying to a
noise whose level then grows two- or threefold, and runaways under the same noise) it removes most
false alarms and stops the runaways at the same step; it only ever removes alarms of the rule without
it.  (The norm of the component-wise median ε, which averages the noise out, was tried as the level
instead: on random starts it stopped runs that converge.)

``SettledError``: the per-step noise of ε near the goal at 320×240 exceeds the stop tolerances of the
Fig. 2 scenarios (10⁻⁴), so a single ε below them is a lucky sample as often as the goal: on a random
start a run stopped as "converged" over 1 mm away, where ‖ε_v‖ had hovered above the tolerance and
dipped below it for one step.  The convergence test (the tolerances of ``stop.*``) asks that ε
AND the mean of ε over the last :data:`SETTLE` commands be within them: the mean's noise is √SETTLE
smaller, and a decaying ε (≈ 3 %/step) costs about SETTLE/2 steps of lag.  The mean alone is not
enough: where the estimate is biased (ε ≈ 0 with the camera millimetres away, a wrong ρ*/G split) its
noise averages out and it declared such runs converged, which the single ε had not; with both, a run
is declared converged only where the previous rule (ε alone) would have declared it too.
"""

from __future__ import annotations

import numpy as np

FLOOR_FRAMES = 5
RATIO = 1.5
MARGIN = 1.0
DIVERGE_STEPS = 10
GROWTH = 2.0
WINDOW = 20
SIGNIFICANCE = 3.0
SETTLE = 10

__all__ = [
    "DIVERGE_STEPS",
    "FLOOR_FRAMES",
    "GROWTH",
    "MARGIN",
    "RATIO",
    "SETTLE",
    "SIGNIFICANCE",
    "WINDOW",
    "ErrorTrend",
    "RmsWatch",
    "SettledError",
    "step_noise",
]


def step_noise(values: list[float]) -> float:
    """Robust σ of one value's noise from the first differences: 1.4826 · MAD(Δ) / √2."""
    d = np.diff(np.asarray(values, dtype=float))
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(2.0))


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


class ErrorTrend:
    """Minimum of the windowed medians of ‖ε‖ since the regulation began (or the last live change)."""

    def __init__(self) -> None:
        self.restart()

    def restart(self) -> None:
        """Forget the history (a live change of K̂ or the gains, or a change of model, moves ε by itself)."""
        self._recent: list[float] = []
        self.minimum = np.inf

    def observe(self, eps: np.ndarray, tol_v: float, tol_w: float) -> str | None:
        """One step's ε under (20); returns the reason to stop if it grew (see the module docstring)."""
        self._recent = [*self._recent[-(WINDOW - 1) :], float(np.linalg.norm(eps))]
        if len(self._recent) < WINDOW:
            return None
        med = float(np.median(self._recent))
        self.minimum = min(self.minimum, med)
        noise = step_noise(self._recent)
        grown = med > GROWTH * self.minimum and med - self.minimum > SIGNIFICANCE * noise
        if not (grown and med > 10.0 * float(np.hypot(tol_v, tol_w))):
            return None
        return (
            f"the control error grows under the law: the median ‖ε‖ of the last {WINDOW} steps is "
            f"{med:.4g}, {med / self.minimum:.1f} × its minimum {self.minimum:.4g} since the "
            f"regulation began, {(med - self.minimum) / max(noise, 1e-300):.0f} × its step-to-step noise "
            "(the law makes it decay near a correct estimate): the estimate is inconsistent with the "
            "motion, the robot is stopped"
        )


class SettledError:
    """The mean of ε over the last :data:`SETTLE` commands, which the convergence test reads (module
    docstring)."""

    def __init__(self) -> None:
        self.restart()

    def restart(self) -> None:
        """Forget the history (a live change of K̂ or of the photometric model moves ε by itself)."""
        self._recent: list[np.ndarray] = []

    def observe(self, eps: np.ndarray) -> np.ndarray:
        """One command's ε; returns the mean of the last SETTLE (fewer at the start of a run)."""
        self._recent = [*self._recent[-(SETTLE - 1) :], np.asarray(eps, dtype=float)]
        return np.mean(self._recent, axis=0)
