"""Shared fixtures: scenes and renderers are built once per session (textures take ~1 s)."""

from __future__ import annotations

import numpy as np
import pytest

from dvs_core.camera import Camera
from dvs_core.geometry import make_pose, so3_exp
from dvs_core.world import Renderer, make_scene, reference_pose


@pytest.fixture(scope="session")
def camera() -> Camera:
    return Camera.centred(320, 240, 250.0)


@pytest.fixture(scope="session")
def saddle_renderer(camera: Camera) -> Renderer:
    return Renderer(make_scene("saddle", curvature=1.5), camera)


@pytest.fixture(scope="session")
def plane_renderer(camera: Camera) -> Renderer:
    return Renderer(make_scene("plane"), camera)


@pytest.fixture(scope="session")
def T_ref() -> np.ndarray:
    return reference_pose(1.0)


@pytest.fixture(scope="session")
def T_moved(T_ref: np.ndarray) -> np.ndarray:
    """A moderate displacement: 7.5 cm, 9.9° (object stays fully in view)."""
    return T_ref @ make_pose(so3_exp(np.radians([4.0, -3.0, 8.0])), [0.05, -0.04, -0.04])
