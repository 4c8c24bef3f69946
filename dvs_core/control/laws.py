"""Control laws of Section III-B/C: proportional (20)–(21), time-varying (27) with the gain (28).

Twist convention (docs/design.md §2): ξ = (v, ω) in the current camera frame, integrated as
T_wc ← T_wc · exp(ξ^ dt).  Near the equilibrium the errors of this package then evolve as ε̇ ≈ −L ξ
with L positive definite, which is why the gain has a POSITIVE sign (Remark 3.4).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]

__all__ = ["proportional", "saturate", "time_varying", "variable_gain"]


def proportional(eps: ArrayLike, lambda_v: float, lambda_w: float) -> F64:
    """Nonmetric control law (20) v = Λ ε with Λ = diag(λ_v I, λ_ω I), λ_v, λ_ω > 0 (21)."""
    eps = np.asarray(eps, dtype=float).reshape(6)
    return np.concatenate([lambda_v * eps[:3], lambda_w * eps[3:]])


def variable_gain(eps_v: ArrayLike, lam: float, gamma: float) -> tuple[float, float]:
    """Variable gain (28): (λ_v, λ_ω) = (λ, λ exp(−γ ‖ε_v‖)); λ_ω → λ as ‖ε_v‖ → 0."""
    return lam, lam * float(np.exp(-gamma * np.linalg.norm(eps_v)))


def time_varying(eps_r: ArrayLike, deps_star_dt: ArrayLike, lambda_v: float, lambda_w: float) -> F64:
    """Time-varying nonmetric law (27) for the tracking error ε^r = ε − ε* of (22).

    v = Λ(t) ε^r − ∂ε*/∂t.  The paper prints "+ ∂ε*/∂t"; with the positive sign of Remark 3.4 the
    errors evolve as ε̇ ≈ −L v (L ≈ I near the equilibrium for K̂ = K and z* = 1), so the feed-forward
    that makes ε follow ε* is −∂ε*/∂t: it pushes the camera forward along the planned path, while
    the printed sign would brake it (tests/control/test_control_loop.py measures both).
    """
    return proportional(eps_r, lambda_v, lambda_w) - np.asarray(deps_star_dt, dtype=float).reshape(6)


def saturate(twist: ArrayLike, max_linear: float | None, max_angular: float | None) -> tuple[F64, bool]:
    """Scale the whole twist (v, ω) so that ‖v‖ ≤ max_linear [m/s] and ‖ω‖ ≤ max_angular [rad/s].

    One common factor keeps the direction of the twist.  Returns (twist, saturated).
    """
    twist = np.asarray(twist, dtype=float).reshape(6)
    factor = 1.0
    for limit, norm in ((max_linear, np.linalg.norm(twist[:3])), (max_angular, np.linalg.norm(twist[3:]))):
        if limit is not None and norm > limit:
            factor = min(factor, float(limit / norm))
    return twist * factor, factor < 1.0
