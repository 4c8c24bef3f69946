"""Sub-pixel accuracy of the renderer on minified views (mip-mapped texture sampling).

Registration-free check: warp the current image back onto the reference grid with the true
correspondences (2) (:func:`true_correspondences`) and fit the translation d with
back-warped(p) ≈ ref(p + d) by linear least squares on the reference gradient.  A renderer whose
texel centres move with the mip level shifts minified views against the reference (before the fix:
0.38 px at the paper's Fig. 2 pose, 0.14–0.67 px for a plane pulled back ×1.2–×3).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

from dvs_core.camera import Camera
from dvs_core.geometry import make_pose
from dvs_core.scenarios import FIG2_INITIAL
from dvs_core.world import Renderer, make_scene, reference_pose
from dvs_core.world.groundtruth import true_correspondences

CAMERA = Camera.centred(640, 480, 500.0)  # the Fig. 2 set-up: 0.5 m object at 1 m, α = 500 px
REGION = (212, 132, 216, 216)  # x0, y0, w, h: inside the object in the reference image
FIG2 = FIG2_INITIAL.pose()  # T_c*c


def _translation_fit(a: NDArray[np.float32], b: NDArray[np.float32], sel: NDArray[np.bool_]) -> NDArray:
    """Least-squares d (2,) with b ≈ a(p + d) + c over ``sel`` (both blurred by σ = 1 px first).

    Gauss–Newton on the resampled a(p + d): the fixed point does not depend on the accuracy of the
    finite-difference gradient, only the convergence rate does.
    """
    a, b = cv2.GaussianBlur(a, (0, 0), 1.0), cv2.GaussianBlur(b, (0, 0), 1.0)
    h, w = a.shape
    gu, gv = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    d = np.zeros(2)
    for _ in range(20):
        ad = cv2.remap(a, gu + np.float32(d[0]), gv + np.float32(d[1]), cv2.INTER_CUBIC)
        gx = cv2.Sobel(ad, cv2.CV_32F, 1, 0, ksize=1) / 2
        gy = cv2.Sobel(ad, cv2.CV_32F, 0, 1, ksize=1) / 2
        J = np.stack([gx[sel], gy[sel], np.ones(int(sel.sum()))], axis=1).astype(float)
        step = np.linalg.lstsq(J, (b - ad)[sel].astype(float), rcond=None)[0][:2]
        d += step
        if np.hypot(*step) < 1e-4:
            return d
    raise AssertionError(f"translation fit did not converge (last step {step})")


def _backwarp_shift(renderer: Renderer, T_wc: NDArray, ref_offset: NDArray | None = None) -> NDArray:
    """Shift (px) of the current view warped back by the true correspondences against the reference.

    ``ref_offset`` = o resamples the reference as ref(p − o) first, which must add o to the result.
    """
    ref = renderer.render(reference_pose(), quantise=False)
    cur = renderer.render(T_wc, quantise=False)
    pix, ok = true_correspondences(ref, T_wc, renderer=renderer)
    h, w = ref.image.shape
    mx, my = (pix[:, k].reshape(h, w).astype(np.float32) for k in range(2))
    ok = ok.reshape(h, w) & (mx > 2) & (my > 2) & (mx < w - 3) & (my < h - 3)
    mx[~ok], my[~ok] = 0.0, 0.0
    back = cv2.remap(cur.image, mx, my, cv2.INTER_CUBIC)
    gu, gv = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    o = np.zeros(2, np.float32) if ref_offset is None else np.asarray(ref_offset, np.float32)
    a = cv2.remap(ref.image, gu - o[0], gv - o[1], cv2.INTER_CUBIC)
    x0, y0, rw, rh = REGION
    sel = np.zeros((h, w), np.uint8)
    sel[y0 : y0 + rh, x0 : x0 + rw] = ok[y0 : y0 + rh, x0 : x0 + rw]
    return _translation_fit(a, back, cv2.erode(sel, np.ones((9, 9), np.uint8)).astype(bool))


@pytest.fixture(scope="module")
def saddle() -> Renderer:
    return Renderer(make_scene("saddle", size=0.5, curvature=1.0), CAMERA)


def test_shift_measure_recovers_a_known_offset(saddle):
    T = reference_pose() @ FIG2
    o = np.array([0.12, -0.07])
    d = _backwarp_shift(saddle, T, o) - _backwarp_shift(saddle, T)
    print(f"known offset {o} px measured as {d} px")
    assert np.allclose(d, o, atol=0.005)


@pytest.mark.parametrize("supersample", [1, 2])
def test_no_subpixel_shift_on_the_fig2_pair(saddle, supersample):
    rd = saddle if supersample == 1 else Renderer(saddle.scene, CAMERA, supersample=supersample)
    d = _backwarp_shift(rd, reference_pose() @ FIG2)
    print(f"Fig. 2 pose, supersample {supersample}: shift {d} px, |d| = {np.hypot(*d):.4f} px")
    assert np.hypot(*d) < 0.02


def test_no_subpixel_shift_at_any_minification():
    """A fronto-parallel plane seen from 1.2–3 m (×1.2–×3 minified): mip levels 2 to ~3.6 and blends."""
    rd = Renderer(make_scene("plane", size=0.5), CAMERA)
    for back in (0.2, 0.5, 1.0, 2.0):
        d = _backwarp_shift(rd, reference_pose() @ make_pose(np.eye(3), [0.0, 0.0, -back]))
        print(f"plane minified ×{1 + back:.1f}: shift {d} px")
        assert np.hypot(*d) < 0.02
