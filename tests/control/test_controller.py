"""Controller: options validation, call protocol, outputs (ControlOutput fields)."""

import numpy as np
import pytest
from control_truth import K_HAT, fig2_initial_pose, pixel_of, projective_truth

from dvs_core.control import Controller, ControllerOptions, converged, nonmetric_error

M_STAR = np.array([0.05, -0.02, 0.9])
P_STAR = pixel_of(M_STAR)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("error", "ibvs"),
        ("law", "pid"),
        ("lambda_v", 0.0),
        ("lambda_w", -1.0),
        ("lam", np.nan),
        ("gamma", -0.1),
        ("waypoints", 0),
        ("waypoints", 2.5),
        ("dt", 0.0),
        ("geodesic", "yes"),
        ("max_linear", 0.0),
        ("max_angular", -2.0),
    ],
)
def test_bad_options_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        ControllerOptions(**{field: value})


def test_keyword_only_and_bad_point():
    with pytest.raises(TypeError):
        Controller(K_HAT, P_STAR, ControllerOptions())
    with pytest.raises(TypeError):
        ControllerOptions("nonmetric")
    with pytest.raises(ValueError, match="ControllerOptions"):
        Controller(K_HAT, P_STAR, options={"law": "planned"})
    with pytest.raises(ValueError, match="p_star"):
        Controller(K_HAT, [np.nan, 1.0])


def test_first_call_must_be_k0_and_reset():
    g = projective_truth(fig2_initial_pose(), M_STAR)
    ctl = Controller(K_HAT, P_STAR, options=ControllerOptions(law="planned"))
    with pytest.raises(ValueError, match="k=0"):
        ctl.command(g.G, g.e, g.rho, 3)
    ctl.command(g.G, g.e, g.rho, 0)
    ctl.command(g.G, g.e, g.rho, 3)
    ctl.reset()
    with pytest.raises(ValueError, match="k=0"):
        ctl.command(g.G, g.e, g.rho, 1)
    with pytest.raises(ValueError, match="k must be"):
        ctl.command(g.G, g.e, g.rho, -1)


def test_proportional_output():
    g = projective_truth(fig2_initial_pose(), M_STAR)
    ctl = Controller(K_HAT, P_STAR, options=ControllerOptions(lambda_v=2.0, lambda_w=0.5))
    out = ctl.command(g.G, g.e, g.rho, 0)
    eps = nonmetric_error(g.G, g.e, g.rho, P_STAR, K_HAT)
    assert np.allclose(out.eps, eps) and np.allclose(out.eps_r, eps) and np.allclose(out.eps_star, 0.0)
    assert np.allclose(out.twist, np.r_[2.0 * eps[:3], 0.5 * eps[3:]])
    assert out.lambda_w == 0.5 and not out.saturated
    assert np.allclose(out.planned_px, P_STAR)  # no planning: the goal itself


def test_planned_output_over_time():
    g = projective_truth(fig2_initial_pose(), M_STAR)
    ctl = Controller(
        K_HAT, P_STAR, options=ControllerOptions(law="planned", lam=10.0, gamma=10.0, waypoints=10, dt=0.1)
    )
    out0 = ctl.command(g.G, g.e, g.rho, 0)
    assert np.allclose(out0.eps_star, out0.eps) and np.allclose(out0.eps_r, 0.0)
    assert np.allclose(out0.planned_px, out0.actual_px)
    assert out0.lambda_w == pytest.approx(10.0 * np.exp(-10.0 * np.linalg.norm(out0.eps[:3])))
    # t = T/2 with the same measurement: half of ε(0) planned, tracking error = ε/2
    out5 = ctl.command(g.G, g.e, g.rho, 5)
    assert np.allclose(out5.eps_star, 0.5 * out0.eps) and np.allclose(out5.eps_r, 0.5 * out0.eps)
    start, goal = out0.actual_px, P_STAR
    a, b = out5.planned_px - start, goal - start
    cross = a[0] * b[1] - a[1] * b[0]
    assert abs(cross) < 1e-9 * np.linalg.norm(goal - start) ** 2  # on the straight image line
    # t ≥ T: ε* = 0, planned pixel = p*, the law is (20) with the gain (28)
    out12 = ctl.command(g.G, g.e, g.rho, 12)
    assert np.allclose(out12.eps_star, 0.0) and np.allclose(out12.planned_px, P_STAR)
    assert np.allclose(out12.twist, np.r_[10.0 * out0.eps[:3], out0.lambda_w * out0.eps[3:]])


def test_oracle_needs_pose_and_uses_it():
    g = projective_truth(fig2_initial_pose(), M_STAR)
    ctl = Controller(K_HAT, P_STAR, options=ControllerOptions(error="pose"))
    with pytest.raises(ValueError, match="oracle"):
        ctl.command(g.G, g.e, g.rho, 0)
    out = ctl.command(g.G, g.e, g.rho, 0, pose_rt=(g.R, g.t))
    assert np.allclose(out.eps[:3], g.t)


def test_saturation_flag_and_limits():
    g = projective_truth(fig2_initial_pose(), M_STAR)
    ctl = Controller(
        K_HAT, P_STAR, options=ControllerOptions(lambda_v=5.0, lambda_w=5.0, max_linear=0.1, max_angular=0.2)
    )
    out = ctl.command(g.G, g.e, g.rho, 0)
    assert out.saturated
    assert np.linalg.norm(out.twist[:3]) <= 0.1 + 1e-12 and np.linalg.norm(out.twist[3:]) <= 0.2 + 1e-12
    raw = np.r_[5.0 * out.eps[:3], 5.0 * out.eps[3:]]
    assert np.allclose(np.cross(out.twist[:3], raw[:3]), 0.0) and out.twist @ raw > 0


def test_converged():
    assert converged([0.001, 0, 0, 0, 0, 0.0001], 0.01, 0.001)
    assert not converged([0.02, 0, 0, 0, 0, 0.0], 0.01, 0.001)
    assert not converged([0.0, 0, 0, 0, 0.01, 0.0], 0.01, 0.001)
