"""Control errors of Section III-A and the baselines of Section II-B.

All nonmetric errors take the projective set g = {G, e, ρ*} of (3) at the control point p*, plus the
ASSUMED intrinsics K̂ — never a pose or a depth.  The normalisation (11) is

    H = K̂⁻¹ G K̂,   e' = K̂⁻¹ e,   m*' = K̂⁻¹ p*.

Scale convention: G is the SL(3) representative (det G = 1) and e carries the same scale.  With the
ground truth G = s K (R + t n*ᵀ/d*) K⁻¹, e = s K t, s = det(R + t n*ᵀ/d*)^(−1/3) and K̂ = K, the
translational error (12) equals exactly

    ε_v = (s m − m*)/z* = s ε_v(18) + (s − 1) m*',   ε_v(18) = ((R − I) m* + t)/z*,

so it coincides with Lemma 3.1's (18) when s = 1 (at the equilibrium, and to first order around it);
tests/control/test_control_errors.py pins both relations.

The twist that regulates these errors is ξ = (v, ω) in the current camera frame, integrated as
T_wc ← T_wc · exp(ξ^ dt), with the POSITIVE law v = +Λ ε (Remark 3.4).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dvs_core.camera import Camera
from dvs_core.control.inputs import as_intrinsics, as_pixel, as_scalar, as_sl3, as_vector
from dvs_core.geometry import so3_log, theta_u, vex

F64 = NDArray[np.float64]

__all__ = [
    "CONTROL_ERRORS",
    "ControlErrorSpec",
    "Normalised",
    "modified_error",
    "modified_from",
    "nonmetric_error",
    "nonmetric_from",
    "normalise",
    "plane_error",
    "plane_from",
    "pose_error",
]


@dataclass(frozen=True)
class Normalised:
    """The normalised projective quantities of (11) and the parallax ρ*(p*)."""

    H: F64
    e_prime: F64
    m_star_prime: F64
    rho: float


def normalise(
    G: ArrayLike, e: ArrayLike, rho_p: float, p_star: ArrayLike, K_hat: Camera | ArrayLike
) -> Normalised:
    """Normalisation (11): H = K̂⁻¹ G K̂, e' = K̂⁻¹ e, m*' = K̂⁻¹ p* (m*' has third coordinate 1)."""
    K = as_intrinsics(K_hat)
    K_inv = np.asarray(np.linalg.inv(K), dtype=np.float64)
    return normalise_validated_k(K, K_inv, K_inv @ as_pixel(p_star), G, e, rho_p)


def normalise_validated_k(
    K: F64, K_inv: F64, m_star_prime: F64, G: ArrayLike, e: ArrayLike, rho_p: float
) -> Normalised:
    """(11) for an already validated K̂, K̂⁻¹ and m*' (the Controller's per-step path)."""
    return Normalised(
        H=K_inv @ as_sl3(G) @ K,
        e_prime=K_inv @ as_vector(e, 3, "e"),
        m_star_prime=m_star_prime,
        rho=as_scalar(rho_p, "rho_p"),
    )


def translational_error(n: Normalised) -> F64:
    """ε_v of (12): (H − I) m*' + ρ* e'  (= K̂⁻¹(G p* + ρ* e) − m*')."""
    return (n.H - np.eye(3)) @ n.m_star_prime + n.rho * n.e_prime


def projective_rotation(H: F64) -> F64:
    """ε_ω = ϑ μ of (12) from (13)–(15).

    r = ½ vex(H − Hᵀ) (13); ϑ = real(arcsin‖r‖) if tr(H) ≥ 1 else π − real(arcsin‖r‖) (14), where
    real(arcsin x) = π/2 for x > 1 (H need not be a rotation); μ = r/‖r‖, [0, 0, 1] if ‖r‖ = 0 (15).
    These are the formulas (5)–(7) applied to H, i.e. geometry.theta_u, which clips ‖r‖ at 1.
    """
    theta, mu = theta_u(H)
    return theta * mu


def nonmetric_from(n: Normalised) -> F64:
    """The proposed nonmetric control error ε = [ε_v; ε_ω] of (12)–(15)."""
    return np.concatenate([translational_error(n), projective_rotation(n.H)])


def modified_from(n: Normalised) -> F64:
    """The modified error ε' = [e'; vex(H − Hᵀ)] of Remark 3.2, (16)–(17) (ρ* and p* unused)."""
    return np.concatenate([n.e_prime, vex(n.H - n.H.T)])


def plane_from(n: Normalised) -> F64:
    """The plane-based error ε_Π = [(H − I) m*'; vex(H − Hᵀ)] of (9)–(10) (Benhimane & Malis).

    It assumes ρ* e = 0 (planar object or pure rotation, Remark 2.1), so e and ρ* are unused.
    """
    return np.concatenate([(n.H - np.eye(3)) @ n.m_star_prime, vex(n.H - n.H.T)])


def nonmetric_error(
    G: ArrayLike, e: ArrayLike, rho_p: float, p_star: ArrayLike, K_hat: Camera | ArrayLike
) -> F64:
    """(12)–(15) from g = {G, e, ρ*(p*)}, the control point p* (pixel) and K̂."""
    return nonmetric_from(normalise(G, e, rho_p, p_star, K_hat))


def modified_error(
    G: ArrayLike, e: ArrayLike, rho_p: float, p_star: ArrayLike, K_hat: Camera | ArrayLike
) -> F64:
    """(16)–(17) from g, p* and K̂ (see :func:`modified_from`)."""
    return modified_from(normalise(G, e, rho_p, p_star, K_hat))


def plane_error(
    G: ArrayLike, e: ArrayLike, rho_p: float, p_star: ArrayLike, K_hat: Camera | ArrayLike
) -> F64:
    """(9)–(10) from g, p* and K̂ (see :func:`plane_from`)."""
    return plane_from(normalise(G, e, rho_p, p_star, K_hat))


def pose_error(R: ArrayLike, t: ArrayLike) -> F64:
    """ORACLE baseline: the pose-based error ε̄ = [t; θu] of (4)–(7) from the TRUE (R, t).

    (R, t) are the paper's: m = R m* + t (geometry.relative_rt).  Not available to a real system;
    used only to compare trajectories with pose-based servoing.
    """
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) <= 0:
        raise ValueError("pose_rt[0] must be a rotation matrix (3×3, RᵀR = I, det = +1)")
    return np.concatenate([as_vector(t, 3, "pose_rt[1]"), so3_log(R)])


@dataclass(frozen=True)
class ControlErrorSpec:
    """A control error selectable by name.

    ``fn`` maps the normalised g (:class:`Normalised`) to ε, or, if ``oracle``, the TRUE (R, t) to ε.
    """

    label: str
    equations: str
    oracle: bool
    fn: Callable[..., F64]

    def evaluate(self, n: Normalised, pose_rt: tuple[ArrayLike, ArrayLike] | None = None) -> F64:
        """The error (6,) from the normalised g (11), or from ``pose_rt`` = (R, t) if oracle."""
        if not self.oracle:
            return self.fn(n)
        if pose_rt is None:
            raise ValueError(f"error {self.label!r} is an oracle: pass pose_rt=(R, t), the true pose")
        return self.fn(*pose_rt)


CONTROL_ERRORS: dict[str, ControlErrorSpec] = {
    "nonmetric": ControlErrorSpec("proposed nonmetric error", "(12)-(15)", False, nonmetric_from),
    "modified": ControlErrorSpec("modified nonmetric error", "(16)-(17)", False, modified_from),
    "plane": ControlErrorSpec("plane-based error (Benhimane & Malis)", "(9)-(10)", False, plane_from),
    "pose": ControlErrorSpec("pose-based error, ORACLE (true pose)", "(4)-(7)", True, pose_error),
}
"""Control errors selectable by name (Controller(error=...))."""
