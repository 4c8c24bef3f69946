"""Lie-group geometry used throughout dvs: SO(3), SE(3) and SL(3).

Conventions (docs/design.md §2, pinned by tests/test_geometry.py):

* ``skew``/``vex`` are the operators of the paper's (1).
* A pose is a 4×4 homogeneous matrix.  ``T_wc`` is the pose of camera c in the world w: it maps
  camera coordinates to world coordinates.
* The paper's (R, t) map reference-camera coordinates to current-camera coordinates,
  m = R m* + t, i.e. ``[R|t] = T_cw · T_wc*`` (see :func:`relative_rt`).
* A camera twist ξ = (v, ω) is expressed in the current camera frame and integrated as
  ``T_wc ← T_wc · exp(ξ^ dt)`` (:func:`se3_exp`).
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]

__all__ = [
    "SL3_GENERATORS",
    "inv_pose",
    "make_pose",
    "relative_rt",
    "rotation_angle_deg",
    "se3_exp",
    "se3_log",
    "skew",
    "sl3_exp",
    "sl3_normalise",
    "so3_exp",
    "so3_log",
    "theta_u",
    "vex",
]


def skew(w: ArrayLike) -> F64:
    """Skew-symmetric matrix [w]× of the paper's (1)."""
    w1, w2, w3 = np.asarray(w, dtype=float).reshape(3)
    return np.array([[0.0, -w3, w2], [w3, 0.0, -w1], [-w2, w1, 0.0]])


def vex(W: ArrayLike) -> F64:
    """Inverse of :func:`skew`, (1): the vector of a skew-symmetric matrix."""
    W = np.asarray(W, dtype=float)
    return np.array([W[2, 1], W[0, 2], W[1, 0]])


def so3_exp(w: ArrayLike) -> F64:
    """Rotation R = exp([w]×) for the rotation vector w = θu (Rodrigues' formula)."""
    w = np.asarray(w, dtype=float).reshape(3)
    theta = float(np.linalg.norm(w))
    W = skew(w)
    if theta < 1e-8:
        return np.eye(3) + W + 0.5 * W @ W
    a = np.sin(theta) / theta
    b = (1.0 - np.cos(theta)) / theta**2
    return np.eye(3) + a * W + b * (W @ W)


def theta_u(R: ArrayLike) -> tuple[float, F64]:
    """Angle θ and unit axis u of R exactly as the paper's (5)–(7).

    r = ½ vex(R − Rᵀ) (5); θ = arcsin‖r‖ if tr(R) ≥ 1, else π − arcsin‖r‖ (6); u = r/‖r‖ (7),
    with u = [0, 0, 1] when ‖r‖ = 0.  Near θ = π the axis from (7) is ill-conditioned; see
    :func:`so3_log` for the robust rotation vector.
    """
    R = np.asarray(R, dtype=float)
    r = 0.5 * vex(R - R.T)
    nr = float(np.linalg.norm(r))
    s = np.arcsin(min(nr, 1.0))
    theta = float(s if np.trace(R) >= 1.0 else np.pi - s)
    u = r / nr if nr > 0.0 else np.array([0.0, 0.0, 1.0])
    return theta, u


def so3_log(R: ArrayLike) -> F64:
    """Rotation vector θu of R, the angle taken from (5)–(6).

    The axis is (7) except when sin θ is small and θ near π, where it is read from the symmetric
    part (sym(R) − cos θ I)/(1 − cos θ) = u uᵀ (sign fixed by r), so the log stays accurate up to θ = π.
    """
    R = np.asarray(R, dtype=float)
    theta, u = theta_u(R)
    if theta > np.pi / 2 and np.sin(theta) < 1e-3:
        c = np.cos(theta)
        B = (0.5 * (R + R.T) - c * np.eye(3)) / (1.0 - c)  # = u uᵀ
        k = int(np.argmax(np.diag(B)))
        u = B[:, k] / np.sqrt(max(B[k, k], 1e-300))
        r = 0.5 * vex(R - R.T)
        if float(u @ r) < 0.0:
            u = -u
        u = u / np.linalg.norm(u)
    return theta * u


def rotation_angle_deg(R: ArrayLike) -> float:
    """Rotation angle of R in degrees (numerically safe for all angles)."""
    R = np.asarray(R, dtype=float)
    c = np.clip(0.5 * (np.trace(R) - 1.0), -1.0, 1.0)
    s = np.linalg.norm(0.5 * vex(R - R.T))
    return float(np.degrees(np.arctan2(s, c)))


def make_pose(R: ArrayLike | None = None, t: ArrayLike | None = None) -> F64:
    """4×4 pose from a rotation matrix and a translation."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = np.asarray(R, dtype=float)
    if t is not None:
        T[:3, 3] = np.asarray(t, dtype=float).reshape(3)
    return T


def transform_points(T: ArrayLike, points: ArrayLike) -> F64:
    """(N, 3) ``points`` mapped by the pose T: R p + t for each."""
    T = np.asarray(T, dtype=float)
    return np.asarray(points, dtype=float) @ T[:3, :3].T + T[:3, 3]


def inv_pose(T: ArrayLike) -> F64:
    """Inverse of a rigid transformation."""
    T = np.asarray(T, dtype=float)
    R = T[:3, :3]
    return make_pose(R.T, -R.T @ T[:3, 3])


def _so3_left_jacobian(w: F64) -> F64:
    theta = float(np.linalg.norm(w))
    W = skew(w)
    if theta < 1e-6:
        return np.eye(3) + 0.5 * W + W @ W / 6.0
    return (
        np.eye(3)
        + (1.0 - np.cos(theta)) / theta**2 * W
        + (theta - np.sin(theta)) / theta**3 * (W @ W)
    )


def se3_exp(xi: ArrayLike) -> F64:
    """exp(ξ^) for the twist ξ = (v, ω) (translation first), exact for constant twists."""
    xi = np.asarray(xi, dtype=float).reshape(6)
    v, w = xi[:3], xi[3:]
    return make_pose(so3_exp(w), _so3_left_jacobian(w) @ v)


def se3_log(T: ArrayLike) -> F64:
    """Twist ξ = (v, ω) with exp(ξ^) = T."""
    T = np.asarray(T, dtype=float)
    w = so3_log(T[:3, :3])
    v = np.linalg.solve(_so3_left_jacobian(w), T[:3, 3])
    return np.concatenate([v, w])


def relative_rt(T_wc: ArrayLike, T_wc_ref: ArrayLike) -> tuple[F64, F64]:
    """The paper's (R, t): m = R m* + t with m* in the reference frame c*, m in the current c.

    [R|t] = T_cw · T_wc*.
    """
    T = inv_pose(T_wc) @ np.asarray(T_wc_ref, dtype=float)
    return T[:3, :3].copy(), T[:3, 3].copy()


def _sl3_generators() -> F64:
    E = np.zeros((8, 3, 3))
    E[0, 0, 2] = 1.0  # A1: x translation
    E[1, 1, 2] = 1.0  # A2: y translation
    E[2, 0, 1] = 1.0  # A3: shear
    E[3, 1, 0] = 1.0  # A4: shear
    E[4, 0, 0], E[4, 1, 1] = 1.0, -1.0  # A5: aspect
    E[5, 1, 1], E[5, 2, 2] = -1.0, 1.0  # A6: scale
    E[6, 2, 0] = 1.0  # A7: projective
    E[7, 2, 1] = 1.0  # A8: projective
    E.setflags(write=False)
    return E


SL3_GENERATORS: F64 = _sl3_generators()
"""The 8 traceless generators A_k of sl(3) used by the ESM update G ← G · exp(Σ x_k A_k)."""


def sl3_exp(x: ArrayLike) -> F64:
    """exp(Σ x_k A_k) ∈ SL(3) for x ∈ R⁸ (scaling and squaring, then normalised to det = 1)."""
    G = _sl3_exp(np.asarray(x, dtype=float).reshape(8), SL3_GENERATORS)
    if not np.isfinite(G[0, 0]):
        raise ValueError("sl3_exp needs finite coordinates of moderate size")
    return G


@numba.njit(cache=True)
def _sl3_exp(x: F64, gens: F64) -> F64:  # pragma: no cover - jitted
    """exp(A), A = Σ x_k gens_k traceless, scaled to det = 1 (det exp(A) = e^tr A = 1 up to rounding);
    NaN when x is not finite or so large that exp(A) overflows.

    Scaling and squaring: B = A/2^s with ‖B‖₁ ≤ ½, the Taylor series of exp(B) to degree 16 (remainder
    below ½¹⁷/17! ≈ 2e-20), squared s times.  Agrees with scipy's Padé ``expm`` to 1e-13 (relative) for
    |x_k| ≤ 1, at 5 µs a call from Python instead of 40 µs: it is in the inner loop of every ESM
    iteration.
    """
    A = np.zeros((3, 3))
    for k in range(8):
        A += x[k] * gens[k]
    norm = 0.0
    for j in range(3):
        norm = max(norm, abs(A[0, j]) + abs(A[1, j]) + abs(A[2, j]))
    if not np.isfinite(norm):
        return np.full((3, 3), np.nan)
    s = 0
    while norm > 0.5:
        norm *= 0.5
        s += 1
    B = A / 2.0**s
    E = np.eye(3)
    for k in range(16, 0, -1):  # Horner: E ← I + B·E/k
        E = _mul3(B, E) / k
        E[0, 0] += 1.0
        E[1, 1] += 1.0
        E[2, 2] += 1.0
    for _ in range(s):
        E = _mul3(E, E)
    d = (
        E[0, 0] * (E[1, 1] * E[2, 2] - E[1, 2] * E[2, 1])
        - E[0, 1] * (E[1, 0] * E[2, 2] - E[1, 2] * E[2, 0])
        + E[0, 2] * (E[1, 0] * E[2, 1] - E[1, 1] * E[2, 0])
    )
    if not (np.isfinite(d) and d > 0.0):  # overflow of a huge x
        return np.full((3, 3), np.nan)
    return E / np.cbrt(d)


@numba.njit(cache=True)
def _mul3(P: F64, Q: F64) -> F64:  # pragma: no cover - jitted
    R = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            R[i, j] = P[i, 0] * Q[0, j] + P[i, 1] * Q[1, j] + P[i, 2] * Q[2, j]
    return R


def sl3_normalise(G: ArrayLike) -> F64:
    """Scale a non-singular 3×3 matrix to det = 1 (the SL(3) representative, sign kept)."""
    G = np.asarray(G, dtype=float)
    d = float(np.linalg.det(G))
    if not np.isfinite(d) or d == 0.0:
        raise ValueError("matrix is singular; it has no SL(3) representative")
    return G / np.cbrt(d)
