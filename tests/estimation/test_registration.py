"""Must-show registrations on ray-cast pairs; error = RMS over the template of |r.warp(p*) − true p|."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import (
    K_HAT,
    T_WC_REF,
    Lighting,
    Scene,
    displaced,
    reference,
    render,
    template_pixels,
    true_warp,
    warp_error,
)

from dvs_core.estimation import DirectEstimator, EstimatorOptions
from dvs_core.scenarios import FIG2_INITIAL

REGION = (200, 120, 240, 240)
PLANE = Scene(k=0.0, size=0.5)
SADDLE = Scene(k=1.0, size=0.5)


def _register(scene, T_wc, light=Lighting(), region=REGION, cur=None, **opts):
    ref = reference(scene)
    cur = render(scene, T_wc, light) if cur is None else cur
    est = DirectEstimator(ref, region, K_HAT, options=EstimatorOptions(**opts))
    r = est.initialise(cur)
    return r, warp_error(r, scene, T_wc, region)


def _homography_residual(scene, T_wc, region=REGION) -> float:
    """Max distance of the true correspondences to their best homography: the parallax to explain."""
    import cv2

    p = template_pixels(region)[::5]
    q, ok = true_warp(scene, T_wc, p)
    H, _ = cv2.findHomography(p[ok], q[ok], 0)
    ph = np.c_[p[ok], np.ones(ok.sum())] @ H.T
    return float(np.max(np.linalg.norm(ph[:, :2] / ph[:, 2:] - q[ok], axis=1)))


def test_plane_small_motion_is_registered_to_two_hundredths_of_a_pixel_and_detected_planar():
    T = displaced([1.5, -1.0, -2.0], [1.0, -1.5, 2.0])
    r, err = _register(PLANE, T)
    print(f"plane: error {err:.4f} px, {r.iterations} iterations, rms {r.rms:.2f}")
    assert r.ok and r.converged
    assert r.planar and np.all(r.e == 0)
    assert err <= 0.02
    assert abs(np.linalg.det(r.G) - 1.0) < 1e-9


def test_saddle_parallax_model_beats_the_planar_model():
    T = displaced([14.0, -10.0, -4.0], [2.0, 3.0, 4.0])
    parallax = _homography_residual(SADDLE, T)
    r_par, err_par = _register(SADDLE, T, parallax="on", parallax_degree=4)
    _, err_pl = _register(SADDLE, T, parallax="off")
    print(f"saddle: parallax {parallax:.1f} px; error with parallax {err_par:.4f} px, planar {err_pl:.4f} px")
    assert parallax >= 3.0
    assert r_par.ok and not r_par.planar
    assert err_par <= 0.1
    assert err_pl > 5 * err_par


def test_auto_mode_detects_the_saddle():
    T = displaced([14.0, -10.0, -4.0], [2.0, 3.0, 4.0])
    r, err = _register(SADDLE, T, parallax="auto", parallax_degree=4)
    assert not r.planar and err <= 0.1


@pytest.mark.parametrize("color", [False, True])
def test_lighting_gain_bias_and_spot(color):
    scene = Scene(k=1.0, size=0.5, color=color)
    mix = np.array([[0.9, 0.15, 0.0], [0.05, 0.8, 0.1], [0.0, 0.2, 0.7]]) if color else None
    light = Lighting(gain=0.6, bias=25.0, spot=(0.05, -0.05, 0.12, 0.4), mix=mix)
    T = displaced([3.0, -2.0, -3.0], [1.0, 2.0, 3.0])
    r, err = _register(scene, T, light, parallax="on", parallax_degree=4, photometric="surface", color=color)
    print(f"lighting color={color}: error {err:.4f} px (gain surface), gain {r.photometric['gain']}")
    assert r.ok and err <= 0.1
    if not color:  # the spot needs the gain surface: a global gain leaves a larger residual
        r0, err0 = _register(scene, T, light, parallax="on", parallax_degree=4, photometric="gain_bias")
        print(f"  global gain only: error {err0:.4f} px, rms {r0.rms:.2f} vs {r.rms:.2f}")
        assert r.rms < r0.rms


def test_paper_fig2_initial_pair_converges():
    T = T_WC_REF @ FIG2_INITIAL.pose()
    r, err = _register(SADDLE, T, parallax="auto", parallax_degree=4)
    print(f"Fig. 2 pair: error {err:.4f} px, {r.iterations} iterations, {r.ms:.0f} ms")
    assert r.ok and r.converged and not r.planar
    assert err <= 0.1


def test_occlusion_of_a_fifth_of_the_template_with_robust_weights():
    T = displaced([3.0, -2.0, -3.0], [1.0, 2.0, 3.0])
    cur = render(SADDLE, T)
    p = template_pixels(REGION)
    q, ok = true_warp(SADDLE, T, p)
    x0, y0 = np.percentile(q[ok], 55, axis=0)
    cur[int(y0) : int(y0) + 110, int(x0) : int(x0) + 110] = 200.0  # ~20 % of the template area
    occluded = np.mean(
        (q[:, 0] >= int(x0)) & (q[:, 1] >= int(y0)) & (q[:, 0] < int(x0) + 110) & (q[:, 1] < int(y0) + 110)
    )
    r, err = _register(
        SADDLE, T, cur=cur, parallax="on", parallax_degree=4, robust=True, robust_kernel="tukey"
    )
    _, err_ls = _register(SADDLE, T, cur=cur, parallax="on", parallax_degree=4)
    print(f"occlusion {100 * occluded:.0f} %: error robust {err:.4f} px, least squares {err_ls:.4f} px")
    assert occluded >= 0.18
    assert err <= 0.2
    # the self-check may decline to vouch for the parallax it extrapolates under the occluder (test 4:
    # here 1.9 px of bend against 1.0 + 0.9 px allowed, a borderline case), never for another reason
    assert r.ok or (r.failure or "").startswith("unverified: where the template has no texture or is hidden")
    assert err < err_ls
