"""The loop's slowest mode, measured from the decay of ε, and the gain boost it calls for.

Near the goal the law (20) ξ = Λ ε gives ε̇ ≈ −L Λ ε, L = ∂ε/∂ξ the interaction of the error (12).
With A = K̂⁻¹K ≈ diag(a, a, 1) (a = α/α̂) and the control point near the optical axis, translation
along x and rotation about y (likewise y and x) couple: ε_v,x = a (v_x + ω_y),
ε_ω,y = c ω_y + (a/2) v_x with c = (a + 1/a)/2, since H = A (R + t n*ᵀ/d*) A⁻¹ (11).  The block
[[a, a], [a/2, c]] has determinant 1/2 for every a and trace a + c, so its slowest mode is

    μ_s = (a + c − √((a + c)² − 2)) / 2:   0.37 at α̂ = 1.8 α,   1 − 1/√2 = 0.29 at K̂ = K,   0.16 at α̂ = α/2,

and its fastest μ_f = 1/(2 μ_s).  A loop whose assumed focal length is half the true one therefore
converges 1.8 times slower than one with K̂ = K; about 600 steps of 0.01 s at λ = 10 on Fig. 2-sized
starts.  The gain cannot be scaled from K̂ alone: μ_s depends on K̂ relative to the TRUE K, which the
method does not know.  It can be measured: once the faster modes have died out, ‖ε‖ decays as
exp(−λ μ_s T_s k).  :class:`RateBoost` reads the per-step rate r of ‖ε‖ over two consecutive windows
of :data:`WINDOW` steps of the unsaturated regulation (20); when they agree within :data:`AGREE` the
decay is a single exponential, μ_s = r / (λ T_s), and the gains are scaled once by

    b = clip(μ_ref / μ_s,  1,  min(MAX_BOOST, 2 μ_s / (λ T_s))),   μ_ref = 1 − 1/√2,

the rate of a loop whose K̂ is right; the second bound keeps the fastest mode μ_f = 1/(2 μ_s) within
one per step (λ b μ_f T_s ≤ 1: no overshoot).  A loop that is not slower than μ_ref, or whose ε reaches
the noise near its tolerance first, is left alone.
"""

from __future__ import annotations

import numpy as np

WINDOW = 20
AGREE = 0.1
MU_REF = 1.0 - 1.0 / np.sqrt(2.0)
MAX_BOOST = 2.0

__all__ = ["AGREE", "MAX_BOOST", "MU_REF", "WINDOW", "RateBoost", "slowest_mode"]


def slowest_mode(a: float) -> float:
    """μ_s of the coupled translation/rotation block for a = α/α̂ (module docstring)."""
    s = a + (a + 1.0 / a) / 2.0
    return float((s - np.sqrt(s * s - 2.0)) / 2.0)


class RateBoost:
    """Measures the slowest mode once per run (or per live change) and returns the gain factor."""

    def __init__(self) -> None:
        self.restart()

    def restart(self) -> None:
        """Forget the measurement (a live change of K̂ or the gains changes the rate)."""
        self._norms: list[float] = []
        self.factor: float | None = None
        self.mu: float = float("nan")

    def observe(self, eps: np.ndarray, gain_dt: float, floor: float) -> float | None:
        """One unsaturated step of the regulation (20) with gain λ·T_s = ``gain_dt``.

        Returns the factor b when it has just been decided, else None.  ``floor``: the norm below which
        ε is near its tolerance (noise), where no rate is measured (the run is then left alone).
        """
        if self.factor is not None:
            return None
        self._norms.append(float(np.linalg.norm(eps)))
        n = self._norms
        if n[-1] <= floor:
            self.factor = 1.0
            return self.factor
        if len(n) < 2 * WINDOW + 1:
            return None
        before = np.log(n[-2 * WINDOW - 1] / n[-WINDOW - 1]) / WINDOW
        rate = float(np.log(n[-WINDOW - 1] / n[-1])) / WINDOW
        if rate > 0.0 and abs(before - rate) > AGREE * rate:
            return None  # several modes still decay
        self.mu = rate / gain_dt
        if rate <= 0.0 or self.mu >= MU_REF:
            self.factor = 1.0
        else:
            self.factor = float(np.clip(MU_REF / self.mu, 1.0, min(MAX_BOOST, 2.0 * self.mu / gain_dt)))
        return self.factor

    def describe(self) -> str:
        """What the measurement says about a run that ends slow (the step budget's reason)."""
        if self.factor is None:
            return "the loop's slowest mode was not measured (ε never decayed as one exponential)"
        if self.factor > 1.0:
            return (
                f"the loop's slowest mode was slow (μ = {self.mu:.3f} < {MU_REF:.3f}: the assumed focal "
                f"length is probably too short) and its gains are already ×{self.factor:.2f}"
            )
        if np.isfinite(self.mu) and self.mu >= MU_REF:
            return (
                f"the loop's slowest mode is not slow (μ = {self.mu:.3f} ≥ {MU_REF:.3f}): more gain would "
                "not help, the estimated ε is what decays slowly"
            )
        if np.isfinite(self.mu):
            return f"ε did not decay under the regulation (μ = {self.mu:.3f})"
        return "ε reached the noise near its tolerance before a rate could be measured"
