"""Ground truth for the control tests (never used by the library): docs/design.md §3.

G = s K (R + t n*ᵀ/d*) K⁻¹ with s = det(R + t n*ᵀ/d*)^(−1/3) (so det G = 1), e = s K t,
ρ*(p*) = (d* − n*ᵀ m*)/(d* z*), the paper's (R, t) = relative_rt(T_wc, T_wc*): m = R m* + t.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dvs_core.camera import Camera
from dvs_core.control import Controller, ControlOutput
from dvs_core.geometry import relative_rt, se3_exp, so3_log
from dvs_core.scenarios import FIG2_INITIAL

F64 = NDArray[np.float64]

CAMERA = Camera.centred(640, 480, 500.0)
"""True camera of the Fig. 2 set-up (α = 500 px)."""
K_HAT = CAMERA.with_intrinsics(au=900.0, av=800.0)
"""The coarse calibration of Fig. 2 (α̂u = 900, α̂v = 800)."""
PLANE_N = np.array([0.0, 0.0, 1.0])
PLANE_D = 1.0
"""Dominant plane n*ᵀ m* = d* of the reference frame: 1 m in front of c*."""


def fig2_initial_pose() -> F64:
    """T_wc(0) = T_c*c of the paper's Fig. 2 (world = reference camera frame)."""
    return FIG2_INITIAL.pose()


@dataclass(frozen=True)
class Truth:
    G: F64
    e: F64
    rho: float
    scale: float
    R: F64
    t: F64
    m: F64


def projective_truth(T_wc: F64, m_star: F64, T_wc_ref: F64 | None = None, K: F64 | None = None) -> Truth:
    """g = {G, e, ρ*(p*)} of the point m* (reference frame) seen from T_wc, for the plane (n*, d*)."""
    K = CAMERA.K if K is None else K
    R, t = relative_rt(T_wc, np.eye(4) if T_wc_ref is None else T_wc_ref)
    H_euclid = R + np.outer(t, PLANE_N) / PLANE_D
    s = float(np.linalg.det(H_euclid)) ** (-1.0 / 3.0)
    G = s * K @ H_euclid @ np.linalg.inv(K)
    rho = (PLANE_D - PLANE_N @ m_star) / (PLANE_D * m_star[2])
    return Truth(G=G, e=s * K @ t, rho=float(rho), scale=s, R=R, t=t, m=R @ m_star + t)


def pixel_of(m_star: F64) -> F64:
    return CAMERA.project(m_star)[0]


@dataclass(frozen=True)
class Run:
    outputs: list[ControlOutput]
    poses: list[F64]

    @property
    def eps(self) -> F64:
        return np.array([o.eps for o in self.outputs])

    def pose_error(self, k: int) -> tuple[float, float]:
        """(‖t‖ [m], θ [rad]) of the camera relative to the reference at step k."""
        T = self.poses[k]
        return float(np.linalg.norm(T[:3, 3])), float(np.linalg.norm(so3_log(T[:3, :3])))


def closed_loop(ctl: Controller, T_wc0: F64, m_star: F64, steps: int, sign: float = 1.0) -> Run:
    """Pure kinematics: g from the pose, ξ = sign · command, T_wc ← T_wc · exp(ξ^ dt).

    Stops early if the control point gets within 5 cm of the camera plane (z ≤ 0.05 m).
    """
    T = T_wc0.copy()
    outputs, poses = [], [T.copy()]
    for k in range(steps):
        g = projective_truth(T, m_star)
        if g.m[2] <= 0.05:
            break
        out = ctl.command(g.G, g.e, g.rho, k, pose_rt=(g.R, g.t))
        outputs.append(out)
        T = T @ se3_exp(sign * out.twist * ctl.options.dt)
        poses.append(T.copy())
    return Run(outputs, poses)
