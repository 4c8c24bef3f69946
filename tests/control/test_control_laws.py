"""Laws (20)–(21), (27)–(28), saturation and the planned paths (24)/(26)."""

import numpy as np
import pytest

from dvs_core.control import PlannedPath, proportional, saturate, time_varying, variable_gain

EPS = np.array([0.1, -0.2, 0.3, 0.02, -0.05, 0.4])


def test_proportional_eq20_positive_gains():
    assert np.allclose(proportional(EPS, 2.0, 0.5), np.r_[2.0 * EPS[:3], 0.5 * EPS[3:]])


def test_variable_gain_eq28():
    eps_v = np.array([0.03, 0.04, 0.0])  # ‖ε_v‖ = 0.05
    lv, lw = variable_gain(eps_v, 10.0, 10.0)
    assert lv == 10.0 and lw == pytest.approx(10.0 * np.exp(-0.5))
    assert variable_gain(np.zeros(3), 10.0, 10.0) == (10.0, 10.0)
    assert variable_gain(10 * eps_v, 10.0, 10.0)[1] < 0.1  # small rotation gain far from the goal


def test_time_varying_eq27_feeds_forward_minus_the_path_derivative():
    d = np.full(6, -0.01)  # ε* decreasing
    assert np.allclose(time_varying(EPS, d, 3.0, 1.0), proportional(EPS, 3.0, 1.0) + 0.01)
    assert np.allclose(time_varying(np.zeros(6), d, 3.0, 1.0), 0.01)  # on the path: pure feed-forward


@pytest.mark.parametrize(
    ("max_lin", "max_ang", "factor"),
    [
        (None, None, 1.0),
        (1.0, None, 1.0),
        (0.25, None, 0.25 / np.sqrt(0.14)),
        (0.25, 0.1, 0.1 / np.sqrt(0.1629)),
    ],
)
def test_saturation_scales_whole_twist(max_lin, max_ang, factor):
    out, sat = saturate(EPS, max_lin, max_ang)
    assert np.allclose(out, EPS * factor)
    assert sat == (factor < 1.0)
    if max_lin is not None:
        assert np.linalg.norm(out[:3]) <= max_lin + 1e-12
    if max_ang is not None:
        assert np.linalg.norm(out[3:]) <= max_ang + 1e-12


def test_linear_path_eq24():
    path = PlannedPath(EPS, 2.0, geodesic=False)
    now = np.ones(6)  # ignored by the linear path
    star, d = path.desired(0.0, now)
    assert np.allclose(star, EPS) and np.allclose(d, -EPS / 2.0)
    star, d = path.desired(0.5, now)
    assert np.allclose(star, 0.75 * EPS) and np.allclose(d, -EPS / 2.0)
    for t in (2.0, 3.0):  # after T: ε* = 0, no feed-forward, (27) becomes (20)
        star, d = path.desired(t, now)
        assert np.allclose(star, 0.0) and np.allclose(d, 0.0)


def test_geodesic_replanning_eq26():
    path = PlannedPath(EPS, 2.0, geodesic=True)
    now = np.array([9.0, 9.0, 9.0, 0.1, 0.2, -0.3])
    star, d = path.desired(0.5, now)
    assert np.allclose(star[:3], 0.75 * EPS[:3]) and np.allclose(star[3:], 0.75 * now[3:])
    assert np.allclose(d[:3], -EPS[:3] / 2.0) and np.allclose(d[3:], -now[3:] / 2.0)


def test_path_validation():
    with pytest.raises(ValueError, match="duration"):
        PlannedPath(EPS, 0.0)
    with pytest.raises(ValueError, match="eps0"):
        PlannedPath(np.full(6, np.nan), 1.0)
