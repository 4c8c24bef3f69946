import numpy as np
import pytest

from dvs_core import geometry as g


def rng():
    return np.random.default_rng(0)


def test_skew_vex_and_cross_product():
    a, b = rng().normal(size=(2, 3))
    assert np.allclose(g.skew(a) @ b, np.cross(a, b))
    assert np.allclose(g.vex(g.skew(a)), a)


@pytest.mark.parametrize("theta", [0.0, 1e-9, 1e-4, 0.3, 1.2, np.pi / 2, 2.0, 3.0, np.pi - 1e-5, np.pi])
def test_so3_exp_log_round_trip(theta):
    u = np.array([0.3, -0.5, 0.8])
    u /= np.linalg.norm(u)
    R = g.so3_exp(theta * u)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0)
    w = g.so3_log(R)
    if theta > np.pi - 1e-4:  # θu and −θu are the same rotation at π
        assert np.allclose(g.so3_exp(w), R, atol=1e-9)
    else:
        assert np.allclose(w, theta * u, atol=1e-7)


def test_theta_u_branches_of_eq_6():
    u = np.array([0.0, 0.6, 0.8])
    # tr(R) >= 1  <=>  θ <= 90°: arcsin branch
    th, uu = g.theta_u(g.so3_exp(0.7 * u))
    assert np.isclose(th, 0.7) and np.allclose(uu, u)
    # tr(R) < 1: π − arcsin branch
    th, uu = g.theta_u(g.so3_exp(2.5 * u))
    assert np.isclose(th, 2.5) and np.allclose(uu, u)
    # ‖r‖ = 0 at identity: u = [0,0,1]
    th, uu = g.theta_u(np.eye(3))
    assert th == 0.0 and np.allclose(uu, [0, 0, 1])
    # θ = π exactly: r = 0, θ = π
    th, _ = g.theta_u(g.so3_exp(np.pi * u))
    assert np.isclose(th, np.pi)


def test_se3_exp_log_round_trip_and_constant_twist():
    xi = np.array([0.1, -0.2, 0.3, 0.4, -0.1, 0.7])
    T = g.se3_exp(xi)
    assert np.allclose(g.se3_log(T), xi)
    # integrating a constant twist in small steps equals the closed form
    T_steps = np.eye(4)
    for _ in range(1000):
        T_steps = T_steps @ g.se3_exp(xi * 1e-3)
    assert np.allclose(T_steps, T, atol=1e-10)


def test_pose_inverse_and_relative_rt():
    T_wa = g.se3_exp([0.2, 0.1, -0.3, 0.1, 0.2, -0.3])
    T_wb = g.se3_exp([-0.1, 0.4, 0.2, -0.2, 0.1, 0.5])
    assert np.allclose(g.inv_pose(T_wa) @ T_wa, np.eye(4))
    R, t = g.relative_rt(T_wb, T_wa)
    m_a = np.array([0.3, -0.2, 1.5])
    m_w = T_wa[:3, :3] @ m_a + T_wa[:3, 3]
    m_b = g.inv_pose(T_wb)[:3, :3] @ m_w + g.inv_pose(T_wb)[:3, 3]
    assert np.allclose(R @ m_a + t, m_b)


def test_sl3_exp_has_unit_determinant_and_generators_traceless():
    for A in g.SL3_GENERATORS:
        assert np.trace(A) == 0.0
    x = rng().normal(size=8) * 2.0
    G = g.sl3_exp(x)
    assert np.isclose(np.linalg.det(G), 1.0, atol=1e-10)
    # small x: first order matches I + Σ x_k A_k
    x = rng().normal(size=8) * 1e-6
    assert np.allclose(g.sl3_exp(x), np.eye(3) + np.tensordot(x, g.SL3_GENERATORS, 1), atol=1e-11)
    # group property exp(a)exp(-a) = I
    x = rng().normal(size=8)
    assert np.allclose(g.sl3_exp(x) @ g.sl3_exp(-x), np.eye(3), atol=1e-10)


def test_sl3_normalise_rejects_singular():
    with pytest.raises(ValueError, match="singular"):
        g.sl3_normalise(np.zeros((3, 3)))


def test_sl3_exp_agrees_with_scipys_pade_expm_and_rejects_non_finite_input():
    from scipy.linalg import expm

    r = rng()
    for scale in (1e-6, 1e-2, 0.3, 1.0):
        for _ in range(50):
            x = r.normal(size=8) * scale
            ref = g.sl3_normalise(expm(np.tensordot(x, g.SL3_GENERATORS, 1)))
            assert np.abs(g.sl3_exp(x) - ref).max() <= 1e-12 * np.abs(ref).max()
    with pytest.raises(ValueError, match="finite"):
        g.sl3_exp([np.nan, 0, 0, 0, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="finite"):
        g.sl3_exp([1e6, 0, 0, 0, 1e6, 0, 0, 0])  # exp overflows
