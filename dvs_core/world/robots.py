"""Simulated robots that carry the camera: a free flyer, a 6-DOF arm and a pan-tilt unicycle.

Every robot takes the commanded camera twist ξ = (v, ω) expressed in the **current camera frame**
(docs/design.md §2; the output of the control laws (20)/(27)), saturates it, maps it through its own
kinematics and returns the new camera pose ``T_wc`` (camera → world).  The robot sees only the
commanded twist, never images or estimates.

World convention (shared with the renderer): the world y axis points **down** like the reference
camera's, the camera looks along +z at the object near the origin, so "up" is −y and a ground plane
lies at y = +h below the camera.

Saturation always scales the whole command by one factor, so its direction is kept.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dvs_core.geometry import inv_pose, make_pose, se3_exp, se3_log, so3_exp, transform_points

F64 = NDArray[np.float64]

__all__ = [
    "ROBOTS",
    "UR5_DH",
    "UR5_Q0",
    "DHLink",
    "FreeFlyer",
    "Manipulator",
    "Mounting",
    "Robot",
    "UnicycleRobot",
    "make_robot",
]

_EY = np.array([0.0, 1.0, 0.0])
_EZ = np.array([0.0, 0.0, 1.0])


@runtime_checkable
class Robot(Protocol):
    """What the closed loop and the viewer need from a robot."""

    @property
    def T_wc(self) -> F64: ...

    def step(self, twist: ArrayLike, dt: float) -> F64: ...

    def reset(self, T_wc: ArrayLike) -> None: ...

    def state(self) -> dict[str, F64 | float]: ...

    def link_points(self) -> F64: ...


# ---------------------------------------------------------------------------------------------
# input checks shared by all robots


def _check_twist(twist: ArrayLike) -> F64:
    xi = np.asarray(twist, dtype=float)
    if xi.shape != (6,):
        raise ValueError(f"twist must be a 6-vector (v, ω), got shape {xi.shape}")
    if not np.all(np.isfinite(xi)):
        raise ValueError(f"twist must be finite, got {xi}")
    return xi


def _check_dt(dt: float) -> float:
    dt = float(dt)
    if not (np.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be a positive finite time step, got {dt}")
    return dt


def _check_pose(T: ArrayLike | None) -> F64:
    T = np.eye(4) if T is None else np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError("a pose must be a finite 4×4 matrix")
    R = T[:3, :3]
    if (
        not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0])
        or not np.allclose(R.T @ R, np.eye(3), atol=1e-6)
        or np.linalg.det(R) < 0.0
    ):
        raise ValueError("a pose must be a rigid transformation [R t; 0 1] with R a rotation")
    return T.copy()


def _check_positive(name: str, value: float) -> float:
    value = float(value)
    if not value > 0.0:  # also rejects NaN; +inf is allowed and means "no limit"
        raise ValueError(f"{name} must be positive, got {value}")
    return value


def _speed_scale(speeds: ArrayLike, limits: ArrayLike) -> float:
    """Largest s ≤ 1 with s·|speed_i| ≤ limit_i for all i (one factor keeps the direction)."""
    s = np.abs(np.asarray(speeds, dtype=float))
    lim = np.asarray(limits, dtype=float)
    over = s > lim
    return float(np.min(lim[over] / s[over])) if np.any(over) else 1.0


# ---------------------------------------------------------------------------------------------
# 1. free flyer


class FreeFlyer:
    """A holonomic camera: exact SE(3) integration ``T_wc ← T_wc · exp(ξ^ dt)`` (docs/design.md §2).

    The twist is scaled by one factor so that ‖v‖ ≤ ``v_max`` (m/s) and ‖ω‖ ≤ ``w_max`` (rad/s).
    """

    def __init__(self, T_wc: ArrayLike | None = None, *, v_max: float = 0.5, w_max: float = np.pi / 2):
        self.v_max = _check_positive("v_max", v_max)
        self.w_max = _check_positive("w_max", w_max)
        self._applied = np.zeros(6)
        self._scale = 1.0
        self.reset(T_wc)

    @property
    def T_wc(self) -> F64:
        return self._T_wc.copy()

    def reset(self, T_wc: ArrayLike | None) -> None:
        self._T_wc = _check_pose(T_wc)
        self._applied = np.zeros(6)
        self._scale = 1.0

    def step(self, twist: ArrayLike, dt: float) -> F64:
        xi, dt = _check_twist(twist), _check_dt(dt)
        self._scale = _speed_scale([np.linalg.norm(xi[:3]), np.linalg.norm(xi[3:])], [self.v_max, self.w_max])
        self._applied = self._scale * xi
        self._T_wc = self._T_wc @ se3_exp(self._applied * dt)
        return self.T_wc

    def state(self) -> dict[str, F64 | float]:
        """Applied (saturated) twist and the saturation factor in (0, 1]."""
        return {"v": self._applied[:3].copy(), "omega": self._applied[3:].copy(), "saturation": self._scale}

    def link_points(self) -> F64:
        """Only the camera centre, (1, 3)."""
        return self._T_wc[None, :3, 3].copy()


# ---------------------------------------------------------------------------------------------
# 2. manipulator


@dataclass(frozen=True)
class DHLink:
    """One revolute joint in standard (distal) Denavit–Hartenberg form, A = Rz(q) Tz(d) Tx(a) Rx(α).

    Limits: position [q_min, q_max] (rad) and speed |q̇| ≤ qd_max (rad/s).
    """

    d: float
    a: float
    alpha: float
    q_min: float
    q_max: float
    qd_max: float

    def transform(self, q: float) -> F64:
        ct, st = np.cos(q), np.sin(q)
        ca, sa = np.cos(self.alpha), np.sin(self.alpha)
        return np.array(
            [
                [ct, -st * ca, st * sa, self.a * ct],
                [st, ct * ca, -ct * sa, self.a * st],
                [0.0, sa, ca, self.d],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )


_UR5_SPEED = np.pi  # 180 °/s for every joint (UR5 CB3 technical specifications)
UR5_DH: tuple[DHLink, ...] = (
    DHLink(d=0.089159, a=0.0, alpha=np.pi / 2, q_min=-2 * np.pi, q_max=2 * np.pi, qd_max=_UR5_SPEED),
    DHLink(d=0.0, a=-0.425, alpha=0.0, q_min=-2 * np.pi, q_max=2 * np.pi, qd_max=_UR5_SPEED),
    DHLink(d=0.0, a=-0.39225, alpha=0.0, q_min=-np.pi, q_max=np.pi, qd_max=_UR5_SPEED),
    DHLink(d=0.10915, a=0.0, alpha=np.pi / 2, q_min=-2 * np.pi, q_max=2 * np.pi, qd_max=_UR5_SPEED),
    DHLink(d=0.09465, a=0.0, alpha=-np.pi / 2, q_min=-2 * np.pi, q_max=2 * np.pi, qd_max=_UR5_SPEED),
    DHLink(d=0.0823, a=0.0, alpha=0.0, q_min=-2 * np.pi, q_max=2 * np.pi, qd_max=_UR5_SPEED),
)
"""UR5 standard DH table from Universal Robots, "DH parameters for calculations of kinematics and
dynamics" (universal-robots.com support article).  Position limits ±360° (UR5 specification) except
the elbow, ±180° as in ROS-Industrial's ``ur_description`` (self-collision); speeds 180 °/s."""

UR5_Q0: F64 = np.radians([180.0, -30.0, 140.0, 70.0, -110.0, 0.0])
"""Nominal configuration: elbow folded, wrist away from alignment, σ_min(J) ≈ 0.15; the flange is
32 cm off the base axis at the base's height, tool z horizontal (20° off base +x, pointing away from
the base) and tool y along base −z, so with the default ``T_ec`` a camera with the standard
orientation (y down) gets an upright base.  Chosen so that approaching the object along the optical
axis extends the arm: the paper's Fig. 2 displacement (66 cm, 34°) keeps σ_min ≥ 0.12 on the way."""

_DEFAULT_T_EC = make_pose(t=[0.0, -0.04, 0.03])  # camera 4 cm "above" and 3 cm ahead of the flange


class Manipulator:
    """A 6-DOF arm (default UR5, :data:`UR5_DH`) with the camera rigidly on the flange (``T_ec``).

    Velocity mapping.  The camera twist ξ_c (camera frame) is moved to the tool: ω_e = R_bc ω_c and
    v_e = R_bc v_c − ω_e × (p_c − p_e) (base frame, velocity of the flange origin), then damped least
    squares with the geometric Jacobian J (base frame, flange point):
    q̇ = Jᵀ (J Jᵀ + λ² I)⁻¹ ξ_e, with the variable damping λ² = λ_max² (1 − (σ_min/ε)²) for σ_min < ε
    and 0 otherwise, so the mapping is exact away from singularities.  q̇ is scaled by one factor to
    respect the joint speed limits; within a step the camera twist is held constant in the camera
    frame and q is integrated by RK4.  Joint positions are clipped to their limits; the joints that hit
    a limit are reported by :meth:`state` (``at_limit``).

    Placement.  ``reset(T_wc)`` the first time puts the arm in the nominal configuration ``q0`` and
    places the BASE so that the camera is exactly at T_wc: T_wb = T_wc · (FK(q0) · T_ec)⁻¹ — no inverse
    kinematics.  The base is then fixed: a later reset first tries numerical IK from q0 with that
    base, and only re-places the base (as above) if IK fails or would violate a joint limit.
    """

    def __init__(
        self,
        T_wc: ArrayLike | None = None,
        *,
        links: tuple[DHLink, ...] = UR5_DH,
        q0: ArrayLike = UR5_Q0,
        T_ec: ArrayLike = _DEFAULT_T_EC,
        damping: float = 0.05,
        sigma_threshold: float = 0.05,
    ):
        self.links = tuple(links)
        self.n = len(self.links)
        self.q_min = np.array([lk.q_min for lk in self.links])
        self.q_max = np.array([lk.q_max for lk in self.links])
        self.qd_max = np.array([lk.qd_max for lk in self.links])
        self.q0 = np.asarray(q0, dtype=float).copy()
        if self.q0.shape != (self.n,) or np.any(self.q0 < self.q_min) or np.any(self.q0 > self.q_max):
            raise ValueError(f"q0 must be {self.n} joint angles inside the joint limits")
        self.T_ec = _check_pose(T_ec)
        self.damping = _check_positive("damping", damping)
        self.sigma_threshold = _check_positive("sigma_threshold", sigma_threshold)
        self.T_wb: F64 | None = None
        self.reset(T_wc)

    # kinematics ------------------------------------------------------------------------------
    def frames(self, q: ArrayLike) -> F64:
        """(n+1, 4, 4) poses of the DH frames 0..n in the base frame (frame 0 = base)."""
        out = np.empty((self.n + 1, 4, 4))
        out[0] = np.eye(4)
        for i, (link, qi) in enumerate(zip(self.links, np.asarray(q, dtype=float), strict=True)):
            out[i + 1] = out[i] @ link.transform(qi)
        return out

    def jacobian(self, q: ArrayLike) -> F64:
        """Geometric Jacobian (6×n) in the base frame at the flange origin: [v_e; ω_e] = J q̇."""
        F = self.frames(q)
        z, p = F[:-1, :3, 2], F[:-1, :3, 3]
        return np.vstack([np.cross(z, F[-1, :3, 3] - p).T, z.T])

    def _camera_in_base(self, q: ArrayLike) -> F64:
        return self.frames(q)[-1] @ self.T_ec

    def _joint_rates(self, q: F64, xi_c: F64) -> tuple[F64, float, float]:
        """q̇ for the camera twist ξ_c by damped least squares; also σ_min(J) and λ."""
        F = self.frames(q)
        R_bc = F[-1, :3, :3] @ self.T_ec[:3, :3]
        r = R_bc @ self.T_ec[:3, 3]  # p_c − p_e in the base frame
        w_e = R_bc @ xi_c[3:]
        xi_e = np.concatenate([R_bc @ xi_c[:3] - np.cross(w_e, r), w_e])
        J = self.jacobian(q)
        sigma_min = float(np.linalg.svd(J, compute_uv=False)[-1])
        ratio = sigma_min / self.sigma_threshold
        lam2 = self.damping**2 * (1.0 - ratio**2) if ratio < 1.0 else 0.0
        qd = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(6), xi_e)
        return qd, sigma_min, float(np.sqrt(lam2))

    # Robot protocol ---------------------------------------------------------------------------
    @property
    def T_wc(self) -> F64:
        assert self.T_wb is not None
        return self.T_wb @ self._camera_in_base(self.q)

    def reset(self, T_wc: ArrayLike | None) -> None:
        T_wc = _check_pose(T_wc)
        q = self._solve_ik(T_wc) if self.T_wb is not None else None
        if q is None:
            q = self.q0.copy()
            self.T_wb = T_wc @ inv_pose(self._camera_in_base(q))
        self.q = q
        self._qd = np.zeros(self.n)
        self._at_limit = np.zeros(self.n, dtype=bool)
        _, self._sigma_min, self._lambda = self._joint_rates(q, np.zeros(6))
        self._scale = 1.0

    def _solve_ik(self, T_wc: F64, iterations: int = 300, tol: float = 1e-11) -> F64 | None:
        """Newton iterations from q0 on the camera-frame pose error; None if no valid solution."""
        assert self.T_wb is not None
        T_bc_target = inv_pose(self.T_wb) @ T_wc
        q = self.q0.copy()
        for _ in range(iterations):
            err = se3_log(inv_pose(self._camera_in_base(q)) @ T_bc_target)
            if np.linalg.norm(err) < tol:
                inside = np.all(q >= self.q_min) and np.all(q <= self.q_max)
                return q if inside else None
            # damped Newton step, the pose error capped at 5 cm / 0.1 rad per iteration
            q = (
                q
                + self._joint_rates(
                    q, _speed_scale([np.linalg.norm(err[:3]), np.linalg.norm(err[3:])], [0.05, 0.1]) * err
                )[0]
            )
        return None

    def step(self, twist: ArrayLike, dt: float) -> F64:
        xi, dt = _check_twist(twist), _check_dt(dt)
        k1, self._sigma_min, self._lambda = self._joint_rates(self.q, xi)
        self._scale = _speed_scale(k1, self.qd_max)
        xi = self._scale * xi
        k1 = self._scale * k1
        k2 = self._joint_rates(self.q + 0.5 * dt * k1, xi)[0]
        k3 = self._joint_rates(self.q + 0.5 * dt * k2, xi)[0]
        k4 = self._joint_rates(self.q + dt * k3, xi)[0]
        qd = np.clip((k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0, -self.qd_max, self.qd_max)
        q_old, q_free = self.q, self.q + dt * qd
        self.q = np.clip(q_free, self.q_min, self.q_max)
        self._at_limit = self.q != q_free
        self._qd = (self.q - q_old) / dt
        return self.T_wc

    def state(self) -> dict[str, F64 | float]:
        """Joint angles ``q`` and applied rates ``qdot``, ``at_limit`` (1.0 where a position limit clipped
        the last step), ``sigma_min`` of J, the damping ``lambda`` and the speed ``saturation`` factor."""
        return {
            "q": self.q.copy(),
            "qdot": self._qd.copy(),
            "at_limit": self._at_limit.astype(float),
            "sigma_min": self._sigma_min,
            "lambda": self._lambda,
            "saturation": self._scale,
        }

    def link_points(self) -> F64:
        """(n+2, 3) world points: the DH frame origins 0..n, then the camera centre."""
        assert self.T_wb is not None
        F = self.T_wb @ self.frames(self.q)
        return np.vstack([F[:, :3, 3], self.T_wc[:3, 3]])


# ---------------------------------------------------------------------------------------------
# 3. unicycle with a pan-tilt camera


@dataclass(frozen=True)
class Mounting:
    """Where the pan-tilt camera sits on a unicycle base (the paper's Fig. 3 robot, Section V-B).

    The camera centre is on the pan and tilt axes, ``forward`` metres ahead of the wheel axle (along
    the heading), ``lateral`` metres to the right of the axle midpoint and ``height`` above the
    ground; ``axle`` is the wheel separation.  The paper assumed 8 cm, centred, axle ≈ 40 cm.
    """

    forward: float = 0.08
    lateral: float = 0.0
    height: float = 0.30
    axle: float = 0.40

    def __post_init__(self) -> None:
        if not all(np.isfinite([self.forward, self.lateral, self.height, self.axle])):
            raise ValueError("mounting values must be finite")
        _check_positive("axle", self.axle)
        _check_positive("height", self.height)
        if abs(self.forward) < 1e-3:
            raise ValueError(
                "a camera on the wheel axle (|forward| < 1 mm) is subject to the nonholonomic constraint; "
                "mount it off the axle"
            )

    @property
    def offset(self) -> F64:
        """Camera centre in the base frame (x right, y down, z forward; origin at the axle midpoint)."""
        return np.array([self.lateral, -self.height, self.forward])


def _ry(a: float) -> F64:
    return so3_exp([0.0, a, 0.0])


def _rx(a: float) -> F64:
    return so3_exp([a, 0.0, 0.0])


def _unicycle_jacobian(mount: Mounting, pan: float, tilt: float) -> F64:
    """Camera twist (camera frame, 6) per input u = (forward speed, turn rate, pan rate, tilt rate).

    Base frame b: x right, y down (world y), z forward; heading θ about y.  With R_cb = (R_y(pan)
    R_x(tilt))ᵀ and p the mounting offset: v_c = R_cb (u₁ e_z + u₂ e_y × p),
    ω_c = R_cb e_y (u₂ + u₃) + e_x u₄.
    """
    R_cb = (_ry(pan) @ _rx(tilt)).T
    J = np.zeros((6, 4))
    J[:3, 0] = R_cb @ _EZ
    J[:3, 1] = R_cb @ np.cross(_EY, mount.offset)
    J[3:, 1] = J[3:, 2] = R_cb @ _EY
    J[3, 3] = 1.0
    return J


class UnicycleRobot:
    """A differential-drive (unicycle) base with a pan-tilt camera mounted off the wheel axle.

    The paper (Section V-B, Fig. 3) mounts the camera away from the rear axle "so that the mounting
    point is not subjected to the nonholonomic constraint" (demonstration in its ref. [18]): the
    mounting point moves in any ground direction, v_M = u₁ e_z + u₂ e_y × p.

    State: base position (x, z) on the ground plane y = ``ground_y`` (world y points down, so the
    ground is below the camera), heading θ (rotation about the world y axis; θ = 0 faces world +z,
    positive θ turns right, towards +x), pan (about the base's vertical axis) and tilt (about the
    camera x axis; positive tilt looks up).  Inputs: forward speed, turn rate, pan and tilt rates.

    Controllable camera DOF (4): the two horizontal translations, the rotation about the vertical
    (world y) axis and the rotation about the camera x axis.  Not controllable: the vertical
    translation and the rotation about the horizontal axis orthogonal to camera x (the roll about the
    optical axis at zero tilt).  The commanded twist is projected in the least-squares sense,
    u = Ĵ⁺ ξ; because the reachable set is the product of a translation subspace and a rotation
    subspace, the projection does not depend on how v and ω are weighted against each other.  The
    unreachable part ‖ξ − Ĵ u‖ is reported as ``residual``.

    Calibration: the command uses the ASSUMED mounting (``assumed``, offset and axle) to compute the
    wheel speeds v ± ω L̂/2; the motion uses the TRUE one (``mount``): v = (w_l + w_r)/2,
    ω = (w_l − w_r)/L.  Inputs are scaled by one factor to respect ``wheel_speed_max`` (m/s at the rim)
    and the pan/tilt rate limits.  Over a step the base follows an exact circular arc, so it never
    moves sideways.
    """

    def __init__(
        self,
        T_wc: ArrayLike | None = None,
        *,
        mount: Mounting | None = None,
        assumed: Mounting | None = None,
        wheel_speed_max: float = 0.5,
        pan_rate_max: float = np.pi,
        tilt_rate_max: float = np.pi,
    ):
        self.mount = Mounting() if mount is None else mount
        self.assumed = self.mount if assumed is None else assumed
        self.wheel_speed_max = _check_positive("wheel_speed_max", wheel_speed_max)
        self.rate_max = np.array(
            [
                self.wheel_speed_max,
                self.wheel_speed_max,
                _check_positive("pan_rate_max", pan_rate_max),
                _check_positive("tilt_rate_max", tilt_rate_max),
            ]
        )
        self.reset(T_wc)

    @property
    def T_wb(self) -> F64:
        """Base pose: origin at the axle midpoint on the ground, axes of the heading."""
        return make_pose(_ry(self.theta), [self.x, self.ground_y, self.z])

    @property
    def T_wc(self) -> F64:
        return self.T_wb @ make_pose(_ry(self.pan) @ _rx(self.tilt), self.mount.offset)

    def reset(self, T_wc: ArrayLike | None) -> None:
        """Put the camera at T_wc with pan = 0; the ground plane is set ``mount.height`` below it.

        T_wc must have no roll (camera x axis horizontal): the robot cannot reach other orientations,
        see :meth:`nearest_reachable`.
        """
        T = _check_pose(T_wc)
        R = T[:3, :3]
        if abs(R[1, 0]) > 1e-6:
            raise ValueError(
                f"the unicycle camera cannot roll: its x axis must be horizontal (world y component "
                f"{R[1, 0]:.3g}); use nearest_reachable(T_wc)"
            )
        self.theta = float(np.arctan2(-R[2, 0], R[0, 0]))
        self.tilt = float(np.arctan2(-R[1, 2], R[1, 1]))
        self.pan = 0.0
        base = T[:3, 3] - _ry(self.theta) @ self.mount.offset
        self.x, self.ground_y, self.z = (float(c) for c in base)
        self._u = np.zeros(4)
        self._wheels = np.zeros(2)
        self._scale, self._residual = 1.0, 0.0

    def nearest_reachable(self, T_wc: ArrayLike) -> F64:
        """The pose reachable on the current ground closest to T_wc: same optical axis direction and
        position, roll removed, camera height set to the mounting height."""
        T = _check_pose(T_wc)
        z = T[:3, 2]
        x = np.cross(_EY, z)
        if np.linalg.norm(x) < 1e-9:
            raise ValueError("the optical axis is vertical: the camera heading is undefined")
        x /= np.linalg.norm(x)
        t = T[:3, 3].copy()
        t[1] = self.ground_y - self.mount.height
        return make_pose(np.column_stack([x, np.cross(z, x), z]), t)

    def step(self, twist: ArrayLike, dt: float) -> F64:
        xi, dt = _check_twist(twist), _check_dt(dt)
        J_hat = _unicycle_jacobian(self.assumed, self.pan, self.tilt)
        u = np.linalg.lstsq(J_hat, xi, rcond=None)[0]
        self._residual = float(np.linalg.norm(xi - J_hat @ u))
        half = 0.5 * self.assumed.axle * u[1]
        wheels = np.array([u[0] + half, u[0] - half])  # left, right (m/s at the rim)
        self._scale = _speed_scale(np.concatenate([wheels, u[2:]]), self.rate_max)
        self._wheels = self._scale * wheels
        v = 0.5 * (self._wheels[0] + self._wheels[1])
        w = (self._wheels[0] - self._wheels[1]) / self.mount.axle
        self._u = np.array([v, w, *(self._scale * u[2:])])
        # exact arc: chord of length v dt sinc(w dt / 2) along the mid-step heading
        mid = self.theta + 0.5 * w * dt
        chord = v * dt * np.sinc(0.5 * w * dt / np.pi)
        self.x += chord * np.sin(mid)
        self.z += chord * np.cos(mid)
        self.theta += w * dt
        self.pan += self._u[2] * dt
        self.tilt += self._u[3] * dt
        return self.T_wc

    def state(self) -> dict[str, F64 | float]:
        """Base (x, z, θ) on the ground, pan, tilt, the applied inputs (forward speed, turn rate, pan and
        tilt rates), the wheel rim speeds, the saturation factor and the unreachable twist residual."""
        return {
            "x": float(self.x),
            "z": float(self.z),
            "theta": float(self.theta),
            "pan": float(self.pan),
            "tilt": float(self.tilt),
            "forward_speed": float(self._u[0]),
            "turn_rate": float(self._u[1]),
            "pan_rate": float(self._u[2]),
            "tilt_rate": float(self._u[3]),
            "wheel_left": float(self._wheels[0]),
            "wheel_right": float(self._wheels[1]),
            "saturation": self._scale,
            "residual": self._residual,
        }

    def link_points(self) -> F64:
        """(5, 3) world points: left wheel, right wheel, axle midpoint (ground contact line), mast foot,
        camera centre."""
        half = 0.5 * self.mount.axle
        p = self.mount.offset
        local = np.array([[-half, 0, 0], [half, 0, 0], [0, 0, 0], [p[0], 0, p[2]], p], dtype=float)
        return transform_points(self.T_wb, local)


ROBOTS: dict[str, type] = {"free": FreeFlyer, "arm": Manipulator, "unicycle": UnicycleRobot}


def make_robot(name: str, T_wc: ArrayLike | None = None, **kw: object) -> Robot:
    """Build the robot ``name`` (a key of :data:`ROBOTS`) with the camera at T_wc."""
    if name not in ROBOTS:
        raise ValueError(f"unknown robot {name!r}; choose one of {sorted(ROBOTS)}")
    return ROBOTS[name](T_wc, **kw)
