import cv2
import numpy as np
import pytest

from dvs_core.geometry import make_pose, relative_rt, so3_exp
from dvs_core.world.groundtruth import (
    dominant_plane,
    pose_error,
    true_correspondences,
    true_parallax,
    true_projective,
)


def _warp_rms(renderer, T_ref, T_cur, noise_sigma=0.0, T_assumed=None):
    """RMS grey-level difference between the reference and the current image warped back to it.

    The warp uses the true correspondences of ``T_assumed`` (default: the true current pose).
    """
    rng = np.random.default_rng(0)
    ref = renderer.render(T_ref, quantise=False, noise_sigma=noise_sigma, rng=rng)
    cur = renderer.render(T_cur, quantise=False, noise_sigma=noise_sigma, rng=rng)
    px, valid = true_correspondences(ref, T_cur if T_assumed is None else T_assumed, renderer=renderer)
    cam = ref.camera
    maps = np.nan_to_num(px, nan=-100.0).astype(np.float32).reshape(cam.height, cam.width, 2)
    warped = cv2.remap(cur.image, maps[..., 0], maps[..., 1], cv2.INTER_LINEAR)
    inside = (valid & cam.in_image(np.nan_to_num(px, nan=-1e9), margin=1.0)).reshape(cam.height, cam.width)
    core = cv2.erode(ref.mask.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)  # off the silhouette
    sel = inside & core
    assert sel.sum() > 10000
    return float(np.sqrt(np.mean((warped - ref.image)[sel] ** 2)))


@pytest.mark.parametrize("which", ["saddle_renderer", "plane_renderer"])
def test_warping_with_true_correspondences_matches_the_reference(request, which, T_ref, T_moved):
    renderer = request.getfixturevalue(which)
    # interpolation floor: the same view shifted by half a pixel in u and v, warped back bilinearly
    floor = _warp_rms(renderer, T_ref, T_ref @ make_pose(None, [0.002, 0.002, 0.0]))
    rms = _warp_rms(renderer, T_ref, T_moved)
    sigma = 2.0
    rms_noisy = _warp_rms(renderer, T_ref, T_moved, noise_sigma=sigma)
    expected_noisy = np.sqrt(rms**2 + 2 * sigma**2)  # ref noise + (bilinearly averaged) current noise
    print(f"{which}: warp RMS {rms:.2f} (half-pixel interpolation floor {floor:.2f}); "
          f"with σ = {sigma}: {rms_noisy:.2f} (≤ {expected_noisy:.2f})")
    assert rms < 1.2 * floor + 0.3
    assert rms < 4.5
    assert rms < rms_noisy <= expected_noisy


def test_a_wrong_pose_does_not_warp_onto_the_reference(saddle_renderer, T_ref, T_moved):
    good = _warp_rms(saddle_renderer, T_ref, T_moved)
    off = T_moved @ make_pose(None, [0.004, 0.0, 0.0])  # 1 px off
    wrong = _warp_rms(saddle_renderer, T_ref, T_moved, T_assumed=off)
    print(f"warp RMS with the true pose {good:.2f}, with a pose 4 mm (1 px) off {wrong:.2f}")
    assert wrong > 2.0 * good


@pytest.mark.parametrize("which", ["saddle_renderer", "plane_renderer"])
def test_projective_parameters_reproduce_the_correspondences(request, which, T_ref, T_moved):
    renderer = request.getfixturevalue(which)
    ref = renderer.render(T_ref)
    px, valid = true_correspondences(ref, T_moved)
    n, d = dominant_plane(ref, ref.mask)
    R, t = relative_rt(T_moved, T_ref)
    G, e = true_projective(ref.camera, R, t, n, d)
    assert np.isclose(np.linalg.det(G), 1.0)
    sel = np.flatnonzero(valid & ref.mask.ravel())
    p_ref = ref.camera.pixel_grid()[sel]
    rho = true_parallax(ref.camera, p_ref, ref.depth.ravel()[sel], n, d)
    q = np.c_[p_ref, np.ones(len(sel))] @ G.T + rho[:, None] * e  # p ∝ G p* + ρ* e  (29)
    err = np.abs(q[:, :2] / q[:, 2:] - px[sel]).max()
    print(f"{which}: max |p(G, e, ρ*) − p_true| = {err:.2e} px, max |ρ*| = {np.abs(rho).max():.2e}")
    assert err < 1e-6
    if which == "plane_renderer":
        assert np.abs(rho).max() < 1e-9  # a planar object has no parallax
    else:
        assert np.abs(rho).max() > 1e-3


def test_dominant_plane_of_the_reference_plane(plane_renderer, T_ref, T_moved):
    n, d = dominant_plane(plane_renderer.render(T_ref), plane_renderer.render(T_ref).mask)
    assert np.allclose(n, [0, 0, 1], atol=1e-9) and np.isclose(d, 1.0)
    moved = plane_renderer.render(T_moved)
    n2, d2 = dominant_plane(moved, moved.mask)
    R_cw = T_moved[:3, :3].T  # the world plane z = 0 (normal +z) seen from the moved camera
    assert np.allclose(n2, R_cw @ [0, 0, 1], atol=1e-9)
    assert np.isclose(d2, -(R_cw @ [0, 0, 1]) @ (R_cw @ T_moved[:3, 3]))
    with pytest.raises(ValueError, match="fewer than 3"):
        dominant_plane(moved, np.zeros_like(moved.mask))


def test_occluded_points_are_invalid(saddle_renderer, T_ref):
    ref = saddle_renderer.render(T_ref)
    T_side = T_ref @ make_pose(so3_exp([0.0, np.radians(-25.0), 0.0]), [0.45, 0.0, 0.05])
    _, plain = true_correspondences(ref, T_side)
    _, checked = true_correspondences(ref, T_side, renderer=saddle_renderer)
    hidden = plain & ~checked
    on_object = (hidden & ref.mask.ravel()).sum()
    print(f"occluded reference pixels: {hidden.sum()} ({on_object} on the object)")
    assert hidden.sum() > 500
    assert on_object < 0.05 * hidden.sum()  # mostly background hidden behind the saddle


def test_pose_error():
    T0 = make_pose(so3_exp([0.1, 0.2, 0.3]), [1.0, 2.0, 3.0])
    T1 = T0 @ make_pose(so3_exp([0.0, 0.0, np.radians(10.0)]), [0.03, 0.0, 0.04])
    dt, dr = pose_error(T1, T0)
    assert np.isclose(dt, 0.05) and np.isclose(dr, 10.0)
    assert pose_error(T0, T0) == (0.0, 0.0)


def test_ground_truth_bad_inputs(saddle_renderer, T_ref):
    cam = saddle_renderer.camera
    with pytest.raises(ValueError, match="non-zero"):
        true_projective(cam, np.eye(3), np.zeros(3), [0, 0, 1], 0.0)
    with pytest.raises(ValueError, match="positive"):
        true_parallax(cam, [[1.0, 2.0]], [np.inf], [0, 0, 1], 1.0)
