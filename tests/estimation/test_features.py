"""SIFT + RANSAC initialisation (features.py) on a photograph warped by a known homography."""

from __future__ import annotations

import cv2
import numpy as np

from dvs_core.estimation.features import ReferenceFeatures
from dvs_core.world.textures import load_texture

REGION = (200, 120, 240, 240)


def _reference() -> np.ndarray:
    rgb = cv2.resize(load_texture("astronaut"), (640, 480), interpolation=cv2.INTER_AREA)
    return rgb.astype(np.float32) @ np.float32([0.299, 0.587, 0.114])


def _mask() -> np.ndarray:
    x0, y0, w, h = REGION
    m = np.zeros((480, 640), dtype=bool)
    m[y0 : y0 + h, x0 : x0 + w] = True
    return m


def test_reference_keypoints_lie_in_the_template():
    feats = ReferenceFeatures(_reference(), _mask())
    x0, y0, w, h = REGION
    p = feats.points
    assert len(p) >= 100 and len(feats.descriptors) == len(p)
    assert np.all(
        (p[:, 0] >= x0 - 0.5) & (p[:, 0] <= x0 + w - 0.5) & (p[:, 1] >= y0 - 0.5) & (p[:, 1] <= y0 + h - 0.5)
    )


def test_a_large_homography_is_recovered_to_a_pixel():
    """30° rotation, scale 0.7 and a shift (a Fig. 2-sized change): the template corners within 1 px."""
    ref = _reference()
    c = np.array([320.0, 240.0])
    a = np.radians(30.0)
    A = 0.7 * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    H_true = np.eye(3)
    H_true[:2, :2], H_true[:2, 2] = A, c - A @ c + [25.0, -15.0]
    H_true[2, :2] = [2e-4, -1e-4]
    cur = cv2.warpPerspective(ref, H_true, (640, 480), flags=cv2.INTER_LINEAR)
    fm = ReferenceFeatures(ref, _mask()).match(cur)
    assert fm is not None and fm.H is not None
    x0, y0, w, h = REGION
    corners = np.array([[x0, y0, 1], [x0 + w, y0, 1], [x0, y0 + h, 1], [x0 + w, y0 + h, 1]], float)
    est, true = corners @ fm.H.T, corners @ H_true.T
    err = np.linalg.norm(est[:, :2] / est[:, 2:] - true[:, :2] / true[:, 2:], axis=1)
    print(f"{len(fm.ref)} matches, {fm.H_inliers.sum()} H inliers, corner errors {np.round(err, 3)} px")
    assert fm.H_inliers.sum() >= 50 and err.max() < 1.0
    assert fm.prefers_plane  # a homography explains an image warped by one
