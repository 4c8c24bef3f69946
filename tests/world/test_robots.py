"""Robots carrying the camera: twist following, saturation, limits, placement, calibration errors."""

from __future__ import annotations

import numpy as np
import pytest

from dvs_core.geometry import inv_pose, make_pose, se3_exp, se3_log, so3_exp
from dvs_core.scenarios import FIG2_INITIAL
from dvs_core.world.robots import (
    ROBOTS,
    UR5_DH,
    DHLink,
    FreeFlyer,
    Manipulator,
    Mounting,
    Robot,
    UnicycleRobot,
    _unicycle_jacobian,
    make_robot,
)

T_REF = make_pose(t=[0.0, 0.0, -1.0])  # reference camera 1 m in front of the object, looking along +z
# the paper's Fig. 2 initial pose, T_c*c (docs/design.md §2)
T_INIT = T_REF @ FIG2_INITIAL.pose()


def _rng() -> np.random.Generator:
    return np.random.default_rng(7)


def _random_pose(rng: np.random.Generator, t_scale: float = 0.5, angle: float = 1.0) -> np.ndarray:
    return make_pose(so3_exp(rng.uniform(-angle, angle, 3)), rng.uniform(-t_scale, t_scale, 3))


def _body_twist(T0: np.ndarray, T1: np.ndarray, dt: float) -> np.ndarray:
    """Constant camera-frame twist that takes T0 to T1 in dt."""
    return se3_log(inv_pose(T0) @ T1) / dt


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


# --------------------------------------------------------------------------------- free flyer


def test_free_flyer_constant_twist_matches_closed_form() -> None:
    rng = _rng()
    T0 = _random_pose(rng)
    xi = np.array([0.10, -0.05, 0.20, 0.3, -0.2, 0.4])  # v and ω not parallel: a genuine screw
    robot = FreeFlyer(T0)
    for _ in range(90):
        robot.step(xi, 1 / 30)
    np.testing.assert_allclose(robot.T_wc, T0 @ se3_exp(3.0 * xi), atol=1e-12)
    assert robot.state()["saturation"] == 1.0


def test_free_flyer_saturation_scales_the_whole_twist() -> None:
    robot = FreeFlyer(np.eye(4), v_max=0.2, w_max=0.5)
    xi = np.array([0.3, 0.0, 0.4, 0.0, 0.5, 0.0])  # ‖v‖ = 0.5 → factor 0.4 (‖ω‖ 0.2 is fine after)
    T1 = robot.step(xi, 0.1)
    s = robot.state()
    assert s["saturation"] == pytest.approx(0.4)
    np.testing.assert_allclose(np.linalg.norm(s["v"]), 0.2)
    np.testing.assert_allclose(T1, se3_exp(0.4 * xi * 0.1), atol=1e-14)
    xi_w = np.array([0.0, 0.0, 0.0, 0.0, 2.0, 0.0])
    robot.step(xi_w, 0.1)
    assert robot.state()["saturation"] == pytest.approx(0.25)


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_bad_input_raises(name: str) -> None:
    robot = make_robot(name, T_REF)
    for twist in ([0.0] * 5, [np.nan, 0, 0, 0, 0, 0], np.zeros((2, 3))):
        with pytest.raises(ValueError, match="twist"):
            robot.step(twist, 0.1)
    for dt in (0.0, -1.0, np.inf, np.nan):
        with pytest.raises(ValueError, match="dt"):
            robot.step(np.zeros(6), dt)
    bad = T_REF.copy()
    bad[:3, :3] *= 2.0
    with pytest.raises(ValueError, match="rigid"):
        robot.reset(bad)
    with pytest.raises(ValueError, match="unknown robot"):
        make_robot("hexapod", T_REF)


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_make_robot_places_the_camera(name: str) -> None:
    # yaw then tilt, no roll about the optical axis: reachable by every robot
    T = make_pose(so3_exp([0.0, 0.4, 0.0]) @ so3_exp([0.1, 0.0, 0.0]), [0.1, -0.2, -0.9])
    robot = make_robot(name, T)
    assert isinstance(robot, Robot)
    np.testing.assert_allclose(robot.T_wc, T, atol=1e-12)
    pts = robot.link_points()
    assert pts.ndim == 2 and pts.shape[1] == 3
    np.testing.assert_allclose(pts[-1], T[:3, 3], atol=1e-12)  # the chain ends at the camera


# --------------------------------------------------------------------------------- manipulator


def test_arm_geometric_jacobian_matches_finite_differences() -> None:
    arm = Manipulator(T_REF)
    q = arm.q0 + _rng().uniform(-0.3, 0.3, 6)
    J = arm.jacobian(q)
    T = arm.frames(q)[-1]
    h = 1e-7
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        Tp = arm.frames(q + dq)[-1]
        np.testing.assert_allclose((Tp[:3, 3] - T[:3, 3]) / h, J[:3, i], atol=1e-6)
        np.testing.assert_allclose(se3_log(Tp @ inv_pose(T))[3:] / h, J[3:, i], atol=1e-6)


def test_arm_reset_places_base_from_nominal_configuration() -> None:
    rng = _rng()
    for _ in range(5):
        T = _random_pose(rng)
        arm = Manipulator(T)
        np.testing.assert_allclose(arm.T_wc, T, atol=1e-12)
        np.testing.assert_array_equal(arm.q, arm.q0)
        np.testing.assert_allclose(arm.T_wb, T @ inv_pose(arm.frames(arm.q0)[-1] @ arm.T_ec), atol=1e-12)
    # the nominal configuration is well conditioned and, for a y-down camera, the base is upright
    arm = Manipulator(T_REF)
    assert arm.state()["sigma_min"] > 0.14
    np.testing.assert_allclose(arm.T_wb[:3, 2], [0.0, -1.0, 0.0], atol=1e-12)  # base z = world up


def test_arm_reset_nearby_keeps_base_and_solves_ik() -> None:
    arm = Manipulator(T_REF)
    T_wb = arm.T_wb.copy()
    target = T_REF @ make_pose(so3_exp([0.05, -0.1, 0.2]), [0.05, -0.08, 0.1])
    arm.reset(target)
    np.testing.assert_array_equal(arm.T_wb, T_wb)
    np.testing.assert_allclose(arm.T_wc, target, atol=1e-10)
    assert np.any(np.abs(arm.q - arm.q0) > 0.01)
    far = make_pose(t=[5.0, 0.0, 0.0])  # out of reach: the base moves
    arm.reset(far)
    assert not np.allclose(arm.T_wb, T_wb)
    np.testing.assert_allclose(arm.T_wc, far, atol=1e-12)


def test_arm_follows_camera_twist_within_one_percent() -> None:
    rng = _rng()
    dt = 1 / 30
    worst = 0.0
    for _ in range(10):
        arm = Manipulator(T_REF)
        arm.reset(T_REF @ _random_pose(rng, t_scale=0.1, angle=0.2))  # IK from q0, base fixed
        xi = np.concatenate([rng.normal(size=3) * 0.05, rng.normal(size=3) * 0.2])
        T0 = arm.T_wc
        T1 = arm.step(xi, dt)
        s = arm.state()
        assert s["sigma_min"] > arm.sigma_threshold and s["saturation"] == 1.0
        worst = max(worst, _rel(_body_twist(T0, T1, dt), xi))
    assert worst < 0.01, worst
    assert worst < 1e-4  # RK4 with the twist held in the camera frame: in practice far better than 1 %


def test_arm_joint_speed_limits_keep_direction() -> None:
    arm = Manipulator(T_REF)
    xi = np.array([0.0, 0.0, 3.0, 0.0, 2.0, 0.0])  # far beyond 180 °/s joint speeds
    T0 = arm.T_wc
    T1 = arm.step(xi, 0.01)
    s = arm.state()
    assert s["saturation"] < 0.5
    assert np.all(np.abs(s["qdot"]) <= arm.qd_max + 1e-12)
    achieved = _body_twist(T0, T1, 0.01)
    cos = achieved @ xi / (np.linalg.norm(achieved) * np.linalg.norm(xi))
    assert cos > 0.999


def test_arm_joint_position_limits_are_respected_and_reported() -> None:
    arm = Manipulator(T_REF)
    lim = 0.1
    links = list(UR5_DH)
    q0 = arm.q0
    links[2] = DHLink(
        d=links[2].d, a=links[2].a, alpha=links[2].alpha, q_min=q0[2] - lim, q_max=q0[2] + lim, qd_max=np.pi
    )
    arm = Manipulator(T_REF, links=tuple(links))
    # the camera twist that pure elbow motion would produce at q0: DLS drives (mostly) the elbow
    F = arm.frames(q0)
    J = arm.jacobian(q0)[:, 2]
    R_bc = F[-1, :3, :3] @ arm.T_ec[:3, :3]
    r = R_bc @ arm.T_ec[:3, 3]
    xi = 0.5 * np.concatenate([R_bc.T @ (J[:3] + np.cross(J[3:], r)), R_bc.T @ J[3:]])
    hit = False
    for _ in range(30):
        arm.step(xi, 0.05)
        assert np.all(arm.q >= arm.q_min) and np.all(arm.q <= arm.q_max)
        hit |= bool(arm.state()["at_limit"][2])
    assert hit
    assert arm.q[2] == pytest.approx(q0[2] + lim)


def test_arm_servoes_through_the_fig2_displacement_without_singularity() -> None:
    """A proportional pose loop from the paper's Fig. 2 initial pose reaches the reference."""
    arm = Manipulator(T_INIT)
    sigma = []
    for _ in range(150):
        xi = se3_log(inv_pose(arm.T_wc) @ T_REF)
        xi *= min(1.0, 0.2 / np.linalg.norm(xi[:3]), 0.5 / np.linalg.norm(xi[3:]))
        arm.step(xi, 0.05)
        sigma.append(arm.state()["sigma_min"])
    assert np.linalg.norm(se3_log(inv_pose(arm.T_wc) @ T_REF)) < 2e-3
    assert min(sigma) > 0.1


# --------------------------------------------------------------------------------- unicycle


def _unicycle(**kw: object) -> UnicycleRobot:
    robot = UnicycleRobot(T_REF, **kw)
    robot.pan, robot.tilt = 0.4, -0.25  # a generic pan-tilt configuration
    return robot


def _camera_twist(robot: UnicycleRobot, xi: np.ndarray, dt: float = 1e-5) -> np.ndarray:
    T0 = robot.T_wc
    return _body_twist(T0, robot.step(xi, dt), dt)


def test_unicycle_world_convention_and_reset() -> None:
    robot = UnicycleRobot(T_REF)
    assert robot.ground_y == pytest.approx(T_REF[1, 3] + robot.mount.height)  # ground below (y down)
    T = make_pose(so3_exp([0.0, 0.7, 0.0]) @ so3_exp([0.3, 0.0, 0.0]), [0.2, -0.1, -0.8])
    robot.reset(T)
    np.testing.assert_allclose(robot.T_wc, T, atol=1e-12)
    assert (robot.theta, robot.tilt, robot.pan) == pytest.approx((0.7, 0.3, 0.0))
    rolled = T @ make_pose(so3_exp([0.0, 0.0, 0.2]))
    with pytest.raises(ValueError, match="roll"):
        robot.reset(rolled)
    near = robot.nearest_reachable(rolled @ make_pose(t=[0.0, 0.1, 0.0]))
    np.testing.assert_allclose(near[:3, 2], rolled[:3, 2], atol=1e-12)  # same optical axis
    np.testing.assert_allclose(near[1, 3], T[1, 3], atol=1e-12)  # same camera height
    robot.reset(near)
    np.testing.assert_allclose(robot.T_wc, near, atol=1e-12)
    with pytest.raises(ValueError, match="nonholonomic"):
        Mounting(forward=0.0)


def test_unicycle_follows_twists_in_its_controllable_subspace() -> None:
    rng = _rng()
    for _ in range(10):
        robot = _unicycle()
        # a camera twist the robot can produce: horizontal translation, yaw about world y, tilt
        v = robot.T_wc[:3, :3].T @ np.array([rng.normal(), 0.0, rng.normal()]) * 0.05
        w = robot.T_wc[:3, :3].T @ np.array([0.0, rng.normal(), 0.0]) * 0.3 + [0.3 * rng.normal(), 0, 0]
        xi = np.concatenate([v, w])
        achieved = _camera_twist(robot, xi)
        assert robot.state()["residual"] < 1e-12 and robot.state()["saturation"] == 1.0
        assert _rel(achieved, xi) < 1e-4


def test_unicycle_projects_other_twists_in_least_squares() -> None:
    robot = _unicycle()
    up = np.array([0.0, -0.1, 0.0])  # world vertical translation: not controllable
    xi = np.concatenate([robot.T_wc[:3, :3].T @ up, [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(_camera_twist(robot, xi), 0.0, atol=1e-9)
    assert robot.state()["residual"] == pytest.approx(0.1)
    rng = _rng()
    for _ in range(5):
        robot = _unicycle()
        xi = rng.normal(size=6) * 0.05
        R = robot.T_wc[:3, :3]
        g = R.T @ np.array([0.0, 1.0, 0.0])  # world vertical in the camera frame
        h = np.cross(g, [1.0, 0.0, 0.0])
        h /= np.linalg.norm(h)  # the uncontrollable rotation axis
        projected = np.concatenate([xi[:3] - (xi[:3] @ g) * g, xi[3:] - (xi[3:] @ h) * h])
        assert _rel(_camera_twist(robot, xi), projected) < 1e-4
        assert robot.state()["saturation"] == 1.0


def test_unicycle_mounting_error_is_measurable() -> None:
    """Assumed 8 cm / 40 cm; the truth 12 cm / 44 cm: lateral camera speed × d L̂ / (d̂ L) = 1.364."""
    xi = np.array([0.1, 0.0, 0.05, 0.0, 0.0, 0.0])  # sideways and forward, at zero pan/tilt
    exact = UnicycleRobot(T_REF)
    assert _rel(_camera_twist(exact, xi), xi) < 1e-4
    true = Mounting(forward=0.12, axle=0.44)
    robot = UnicycleRobot(T_REF, mount=true, assumed=Mounting())
    achieved = _camera_twist(robot, xi)
    ratio = (0.12 * 0.40) / (0.08 * 0.44)
    assert achieved[0] / xi[0] == pytest.approx(ratio, rel=1e-3)
    assert achieved[2] == pytest.approx(xi[2], rel=1e-3)  # forward speed unaffected
    # the yaw rate errs too: ω = u₂ L̂/L while pan compensates u₂ -> residual yaw u₂ (L̂/L − 1)
    u2 = xi[0] / 0.08
    assert achieved[4] == pytest.approx(u2 * (0.40 / 0.44 - 1.0), rel=1e-3)
    assert _rel(achieved, xi) > 0.3  # a 36 % speed error plus a spurious 0.09 rad/s yaw


def test_unicycle_wheels_never_slip_sideways() -> None:
    rng = _rng()
    robot = _unicycle()
    camera_sideways = 0.0
    for _ in range(200):
        x, z, theta = robot.x, robot.z, robot.theta
        T0 = robot.T_wc
        robot.step(rng.normal(size=6) * [0.2, 0.2, 0.2, 0.5, 0.5, 0.5], 0.05)
        mid = 0.5 * (theta + robot.theta)
        lateral = np.array([np.cos(mid), -np.sin(mid)])  # base x axis (right) in world (x, z)
        assert abs(lateral @ [robot.x - x, robot.z - z]) < 1e-14
        camera_sideways = max(camera_sideways, abs(lateral @ (robot.T_wc - T0)[[0, 2], 3]))
    assert camera_sideways > 1e-3  # ... while the off-axle camera does move sideways


def test_unicycle_step_is_an_exact_arc() -> None:
    """With pan and tilt rates zero the inputs stay constant: one step equals fifty small ones."""
    a, b = _unicycle(), _unicycle()
    xi = _unicycle_jacobian(a.assumed, a.pan, a.tilt) @ [0.3, 0.8, 0.0, 0.0]
    a.step(xi, 0.5)
    for _ in range(50):
        b.step(xi, 0.01)
    np.testing.assert_allclose(a.T_wc, b.T_wc, atol=1e-12)
    assert a.theta == pytest.approx(0.4)


def test_unicycle_wheel_speed_limit_keeps_direction() -> None:
    robot = _unicycle(wheel_speed_max=0.2)
    R = robot.T_wc[:3, :3]
    xi = np.concatenate([R.T @ [0.5, 0.0, 0.3], R.T @ [0.0, 0.2, 0.0]])  # reachable, too fast
    achieved = _camera_twist(robot, xi)
    s = robot.state()
    assert max(abs(s["wheel_left"]), abs(s["wheel_right"])) == pytest.approx(0.2)
    assert s["saturation"] < 0.5
    np.testing.assert_allclose(achieved, s["saturation"] * xi, rtol=1e-4, atol=1e-9)
