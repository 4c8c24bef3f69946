"""ORB's ratio-test matching (hamming.py) against OpenCV's brute-force matcher on real descriptors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from dvs_core.estimation.hamming import ratio_matches
from dvs_core.world.textures import load_texture


def _opencv(query: np.ndarray, train: np.ndarray, ratio: float) -> tuple[np.ndarray, np.ndarray]:
    pairs = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(query, train, k=2)
    good = [m[0] for m in pairs if len(m) == 2 and m[0].distance < ratio * m[1].distance]
    return np.array([m.queryIdx for m in good]), np.array([m.trainIdx for m in good])


def test_the_matches_are_those_of_opencvs_brute_force_matcher():
    """The astronaut photograph and a rotated, scaled view of it (1 500 and 2 000 ORB descriptors,
    many at equal distances): the same queries pass the ratio test with the same train index, in the
    same order; duplicated train rows (ties of the nearest) fail it in both."""
    img = cv2.cvtColor(cv2.resize(load_texture("astronaut"), (640, 480)), cv2.COLOR_RGB2GRAY)
    A = cv2.getRotationMatrix2D((320, 240), 25.0, 0.8)
    orb = cv2.ORB.create(nfeatures=2000)
    _, query = orb.detectAndCompute(img[100:400, 150:450], None)
    _, train = orb.detectAndCompute(cv2.warpAffine(img, A, (640, 480)), None)
    train = np.concatenate([train, train[:200]])  # exact ties for the queries whose nearest is there
    for ratio in (0.75, 0.9):
        q, t = ratio_matches(query, train, ratio)
        q_cv, t_cv = _opencv(query, train, ratio)
        print(f"ratio {ratio}: {len(q)} of {len(query)} queries matched")
        assert len(q) > 100
        np.testing.assert_array_equal(q, q_cv)
        np.testing.assert_array_equal(t, t_cv)


def test_bad_descriptors_are_refused():
    a = np.zeros((5, 32), np.uint8)
    with pytest.raises(ValueError, match="multiple of 8"):
        ratio_matches(a[:, :12], a[:, :12], 0.75)
    with pytest.raises(ValueError, match="two train"):
        ratio_matches(a, a[:1], 0.75)
