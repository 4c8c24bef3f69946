"""Closed loops of pure kinematics from the Fig. 2 displacement (Remark 3.4, Section III-C).

Ground-truth g = {G, e, ρ*} is recomputed from the pose at each step, the controller sees K̂ = (900, 800)
while the true camera has α = 500, and T_wc ← T_wc · exp(ξ^ dt) with dt = 1/30 s.
"""

import numpy as np
import pytest
from control_truth import CAMERA, K_HAT, Run, closed_loop, fig2_initial_pose, pixel_of, projective_truth

from dvs_core.control import Controller, ControllerOptions, PlannedPath
from dvs_core.geometry import se3_exp

POINTS = {
    "plane": CAMERA.backproject([[319.5, 239.5]], [1.0])[0],  # ρ* = 0
    "nonplanar": CAMERA.backproject([[350.0, 260.0]], [0.9])[0],  # 10 cm off the plane: ρ* ≠ 0
}
LAWS = {
    "proportional": {"law": "proportional", "lambda_v": 2.0, "lambda_w": 2.0},
    "planned": {"law": "planned", "lam": 10.0, "gamma": 10.0, "waypoints": 100},
}
DT = 1.0 / 30.0


def straight_line_deviation(run: Run, goal: np.ndarray) -> float:
    """Largest distance [px] of the actual control point from the straight image line start → p*."""
    start = run.outputs[0].actual_px
    d = (goal - start) / np.linalg.norm(goal - start)
    normal = np.array([-d[1], d[0]])
    return max(abs((o.actual_px - start) @ normal) for o in run.outputs)


@pytest.mark.parametrize("point", POINTS)
@pytest.mark.parametrize("law", LAWS)
def test_positive_sign_converges_from_fig2(law, point):
    m_star = POINTS[point]
    assert abs(projective_truth(np.eye(4), m_star).rho) > 0.05 or point == "plane"
    ctl = Controller(K_HAT, pixel_of(m_star), options=ControllerOptions(dt=DT, **LAWS[law]))
    run = closed_loop(ctl, fig2_initial_pose(), m_star, 400)
    assert len(run.outputs) == 400
    assert run.pose_error(0) == pytest.approx((0.662, np.radians(33.7)), abs=2e-3)
    assert np.linalg.norm(run.eps[-1]) < 1e-4
    trans, angle = run.pose_error(-1)
    assert trans < 1e-3 and np.degrees(angle) < 0.1  # the paper's final accuracy (Fig. 2)


@pytest.mark.parametrize("law", LAWS)
def test_negated_sign_diverges(law):
    m_star = POINTS["nonplanar"]
    ctl = Controller(K_HAT, pixel_of(m_star), options=ControllerOptions(dt=DT, **LAWS[law]))
    run = closed_loop(ctl, fig2_initial_pose(), m_star, 120, sign=-1.0)
    trans0, angle0 = run.pose_error(0)
    trans, angle = run.pose_error(-1)
    assert trans > 2 * trans0 and angle > 2 * angle0
    assert np.linalg.norm(run.eps[-1]) > 3 * np.linalg.norm(run.eps[0])


@pytest.mark.parametrize("point", POINTS)
def test_planned_law_follows_the_straight_image_line(point):
    """Tracking error and line deviation in pixels, against a ~130 px displacement of p* in the image."""
    m_star = POINTS[point]
    goal = pixel_of(m_star)
    ctl = Controller(K_HAT, goal, options=ControllerOptions(dt=DT, **LAWS["planned"]))
    run = closed_loop(ctl, fig2_initial_pose(), m_star, 300)
    travel = np.linalg.norm(run.outputs[0].actual_px - goal)
    tracking = max(np.linalg.norm(o.actual_px - o.planned_px) for o in run.outputs)
    assert travel > 120
    assert tracking < 8.0  # measured 7.0 px (plane) / 5.9 px (nonplanar)
    assert straight_line_deviation(run, goal) < 6.5  # measured 5.7 / 5.0 px
    assert np.linalg.norm(run.eps[-1]) < 1e-4
    assert np.linalg.norm(run.outputs[100].eps) < 0.05  # near the goal at t = T
    proportional = closed_loop(
        Controller(K_HAT, goal, options=ControllerOptions(dt=DT, **LAWS["proportional"])),
        fig2_initial_pose(),
        m_star,
        150,
    )
    assert straight_line_deviation(proportional, goal) > 3 * straight_line_deviation(run, goal)  # 25–27 px


def test_feed_forward_sign_printed_in_27_tracks_worse():
    """v = Λ ε^r − ∂ε*/∂t (ours) versus the printed v = Λ ε^r + ∂ε*/∂t: the latter lags the plan."""
    m_star = POINTS["nonplanar"]
    goal = pixel_of(m_star)
    ctl = Controller(K_HAT, goal, options=ControllerOptions(dt=DT, **LAWS["planned"]))
    ours = closed_loop(ctl, fig2_initial_pose(), m_star, 300)
    ctl.reset()
    T, outputs = fig2_initial_pose(), []
    for k in range(300):
        g = projective_truth(T, m_star)
        out = ctl.command(g.G, g.e, g.rho, k)
        if k == 0:
            path = PlannedPath(out.eps, ctl.options.duration, ctl.options.geodesic)
        deps = path.desired(k * DT, out.eps)[1]
        outputs.append(out)
        T = T @ se3_exp((out.twist + 2.0 * deps) * DT)  # flips the feed-forward sign
    printed = Run(outputs, [])
    dev = [max(np.linalg.norm(o.actual_px - o.planned_px) for o in r.outputs) for r in (ours, printed)]
    assert dev[1] > 2.0 * dev[0]  # measured 5.9 px vs 16.7 px


@pytest.mark.parametrize("error", ["modified", "plane", "pose"])
def test_comparison_errors_also_converge(error):
    m_star = POINTS["nonplanar"]
    ctl = Controller(
        K_HAT, pixel_of(m_star), options=ControllerOptions(error=error, dt=DT, **LAWS["planned"])
    )
    run = closed_loop(ctl, fig2_initial_pose(), m_star, 300)
    trans, angle = run.pose_error(-1)
    assert trans < 1e-4 and angle < 1e-4


def test_saturated_loop_respects_limits_and_converges():
    m_star = POINTS["nonplanar"]
    ctl = Controller(
        K_HAT,
        pixel_of(m_star),
        options=ControllerOptions(dt=DT, max_linear=0.1, max_angular=0.2, **LAWS["planned"]),
    )
    run = closed_loop(ctl, fig2_initial_pose(), m_star, 600)
    twists = np.array([o.twist for o in run.outputs])
    assert np.linalg.norm(twists[:, :3], axis=1).max() <= 0.1 + 1e-12
    assert np.linalg.norm(twists[:, 3:], axis=1).max() <= 0.2 + 1e-12
    assert run.outputs[0].saturated and not run.outputs[-1].saturated
    assert np.linalg.norm(run.eps[-1]) < 1e-4


def test_each_law_converges_with_its_default_gains():
    """``law="proportional"`` alone (λ_v = λ_ω = 10, the λ of (28)) reaches the paper's accuracy from
    the Fig. 2 start in the scenarios' 600 steps of 0.01 s, as the planned law does; λ = 1, the old
    default, leaves the camera centimetres away."""
    m_star = POINTS["nonplanar"]
    for law in ("proportional", "planned"):
        ctl = Controller(K_HAT, pixel_of(m_star), options=ControllerOptions(law=law, dt=0.01))
        run = closed_loop(ctl, fig2_initial_pose(), m_star, 600)
        trans, angle = run.pose_error(-1)
        assert trans < 1e-3 and np.degrees(angle) < 0.1, (law, trans, angle)
    old = ControllerOptions(law="proportional", dt=0.01, lambda_v=1.0, lambda_w=1.0)
    slow = Controller(K_HAT, pixel_of(m_star), options=old)
    assert closed_loop(slow, fig2_initial_pose(), m_star, 600).pose_error(-1)[0] > 0.01
