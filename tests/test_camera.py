import numpy as np
import pytest

from dvs_core.camera import Camera


def test_project_backproject_round_trip():
    cam = Camera(width=640, height=480, au=500, av=520, u0=319.5, v0=239.5, skew=1.5)
    pts = np.array([[0.1, -0.2, 1.0], [-0.3, 0.25, 2.0]])
    px = cam.project(pts)
    assert np.allclose(cam.backproject(px, pts[:, 2]), pts)
    assert np.allclose(cam.K @ np.append(pts[0] / pts[0, 2], 0)[:3], np.append(px[0], 1.0))


def test_centred_and_scaled_cameras():
    cam = Camera.centred(640, 480, 500)
    assert (cam.u0, cam.v0) == (319.5, 239.5)
    half = cam.scaled(0.5)
    assert (half.width, half.height, half.au, half.u0) == (320, 240, 250, 159.5)


def test_bad_intrinsics_raise():
    with pytest.raises(ValueError, match="focal"):
        Camera(width=10, height=10, au=-1, av=1, u0=0, v0=0)
    with pytest.raises(ValueError, match="size"):
        Camera(width=0, height=10, au=1, av=1, u0=0, v0=0)
