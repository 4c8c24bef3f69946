"""ORB / SIFT + RANSAC initialisation (features.py) on textures warped by a known homography."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from dvs_core.estimation.features import ReferenceFeatures
from dvs_core.world.textures import load_texture

REGION = (200, 120, 240, 240)


def _reference(texture: str = "astronaut") -> np.ndarray:
    rgb = cv2.resize(load_texture(texture), (640, 480), interpolation=cv2.INTER_AREA)
    return rgb.astype(np.float32) @ np.float32([0.299, 0.587, 0.114])


def _mask() -> np.ndarray:
    x0, y0, w, h = REGION
    m = np.zeros((480, 640), dtype=bool)
    m[y0 : y0 + h, x0 : x0 + w] = True
    return m


def _similarity(scale: float, degrees: float, shift: tuple[float, float]) -> np.ndarray:
    c = np.array([320.0, 240.0])
    a = np.radians(degrees)
    A = scale * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    H = np.eye(3)
    H[:2, :2], H[:2, 2] = A, c - A @ c + shift
    return H


def _corner_errors(H_est: np.ndarray, H_true: np.ndarray) -> np.ndarray:
    x0, y0, w, h = REGION
    corners = np.array([[x0, y0, 1], [x0 + w, y0, 1], [x0, y0 + h, 1], [x0 + w, y0 + h, 1]], float)
    est, true = corners @ H_est.T, corners @ H_true.T
    return np.linalg.norm(est[:, :2] / est[:, 2:] - true[:, :2] / true[:, 2:], axis=1)


@pytest.mark.parametrize("detector", ["orb", "sift"])
def test_reference_keypoints_lie_in_the_template(detector):
    kp = ReferenceFeatures(_reference(), _mask()).keypoints(detector)
    x0, y0, w, h = REGION
    p = kp.points
    assert len(p) >= 100 and len(kp.descriptors) == len(p)
    assert np.all(
        (p[:, 0] >= x0 - 0.5) & (p[:, 0] <= x0 + w - 0.5) & (p[:, 1] >= y0 - 0.5) & (p[:, 1] <= y0 + h - 0.5)
    )


def test_a_large_homography_is_recovered_to_a_pixel_by_orb_alone():
    """30° rotation, scale 0.7 and a shift (a Fig. 2-sized change): from ORB's matches alone (SIFT is
    not run), the template corners within 3 px, inside the basin of the direct refinement that follows
    (its coarsest level's pixel is 4 px).  ORB's keypoints have no sub-pixel refinement: its corners
    are 0.2–2.5 px off here, SIFT's within 1 px."""
    ref = _reference()
    H_true = _similarity(0.7, 30.0, (25.0, -15.0))
    H_true[2, :2] = [2e-4, -1e-4]
    cur = cv2.warpPerspective(ref, H_true, (640, 480), flags=cv2.INTER_LINEAR)
    fm = ReferenceFeatures(ref, _mask()).match(cur)
    assert fm is not None and fm.H is not None
    err = _corner_errors(fm.H, H_true)
    print(f"{fm.detector}: {fm.H_inliers.sum()} of {len(fm.ref)} matches inliers, corners {err.round(3)} px")
    assert fm.detector == "orb"
    assert fm.H_inliers.sum() >= ReferenceFeatures.MIN_INLIERS and err.max() < 3.0
    assert fm.prefers_plane  # a homography explains an image warped by one


def test_sift_takes_over_where_orb_finds_too_few_inliers():
    """Gravel seen 3.3 times smaller: beyond the scale range of ORB's pyramid (1.2⁷ ≈ 3.6, minus its
    border), ORB's homography has fewer than MIN_INLIERS inliers; SIFT's recovers the corners to 1 px."""
    ref = _reference("gravel")
    H_true = _similarity(0.3, 30.0, (0.0, 0.0))
    cur = cv2.warpPerspective(ref, H_true, (640, 480), flags=cv2.INTER_AREA)
    feats = ReferenceFeatures(ref, _mask())
    fm = feats.match(cur)
    assert fm is not None and fm.H is not None
    err = _corner_errors(fm.H, H_true)
    print(f"{fm.detector}: {fm.H_inliers.sum()} H inliers, corner errors {np.round(err, 3)} px")
    assert fm.detector == "sift" and fm.H_inliers.sum() >= ReferenceFeatures.MIN_INLIERS
    assert err.max() < 1.0
