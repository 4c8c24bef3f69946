"""Control point (Corollary 3.2) and its image position K̂(m*' + ε_v)."""

import numpy as np
import pytest
from control_truth import CAMERA, K_HAT, fig2_initial_pose, pixel_of, projective_truth

from dvs_core.control import choose_control_point, image_position, normalise
from dvs_core.control.errors import translational_error
from dvs_core.geometry import make_pose, so3_exp


def test_centre_without_parallax():
    mask = np.zeros((40, 60), dtype=bool)
    mask[10:21, 20:41] = True  # centroid (30, 15)
    assert np.allclose(choose_control_point(mask), [30.0, 15.0])
    assert np.allclose(choose_control_point((20, 10, 40, 20)), [30.0, 15.0])


def test_small_parallax_pulls_the_point_off_centre():
    """ρ* = (u − 36)/100: zero on the column u = 36, away from the centroid u = 30."""
    region = (20, 10, 40, 20)
    p = choose_control_point(region, lambda px: (px[:, 0] - 36.0) / 100.0)
    assert np.allclose(p, [36.0, 15.0])
    u = np.mgrid[0:40, 0:60][1]
    field = (u - 36.0) / 100.0
    assert np.allclose(choose_control_point(region, field), [36.0, 15.0])
    # a large weight on the distance brings it back to the centre
    assert np.allclose(choose_control_point(region, field, weight=100.0), [30.0, 15.0])


@pytest.mark.parametrize(
    ("region", "rho", "match"),
    [
        ((5, 5, 1, 9), None, "region"),
        ((1, 2, 3), None, "region"),
        (np.zeros((4, 4)), None, "boolean"),
        (np.zeros((4, 4), dtype=bool), None, "no pixel"),
        ((0, 0, 9, 9), np.zeros((5, 5)), "cover"),
        ((0, 0, 3, 3), lambda px: np.full(len(px), np.nan), "finite"),
    ],
)
def test_bad_template_raises(region, rho, match):
    with pytest.raises(ValueError, match=match):
        choose_control_point(region, rho)


def test_actual_position_is_the_true_projection_even_with_wrong_K_hat():
    """K̂(m*' + ε_v) ∝ G p* + ρ* e ∝ K m: the true pixel of the control point, whatever K̂."""
    m_star = CAMERA.backproject([[400.0, 180.0]], [0.8])[0]
    for T_wc in (fig2_initial_pose(), make_pose(so3_exp([0.3, 0.1, -0.2]), [0.1, 0.05, -0.2])):
        g = projective_truth(T_wc, m_star)
        n = normalise(g.G, g.e, g.rho, pixel_of(m_star), K_HAT)
        px = image_position(K_HAT, n.m_star_prime, translational_error(n))
        assert np.allclose(px, CAMERA.project(g.m)[0], atol=1e-9)
        assert np.allclose(image_position(K_HAT, n.m_star_prime, np.zeros(3)), pixel_of(m_star))


def test_behind_camera_raises():
    with pytest.raises(ValueError, match="behind"):
        image_position(K_HAT, [0.0, 0.0, 1.0], [0.0, 0.0, -1.5])
