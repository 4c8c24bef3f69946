"""Photometric visual servoing (Collewet & Marchand 2011) on the project's renderer: the interaction
matrix against the rendered image motion, and the closed loop on ViSP's example case
(example/direct-visual-servoing/photometricVisualServoing*.cpp)."""

from __future__ import annotations

import numpy as np
import pytest

from dvs_core.camera import Camera
from dvs_core.control.photometric import (
    PhotometricLawName,
    PhotometricOptions,
    interaction_matrix,
    luminance_feature,
)
from dvs_core.geometry import inv_pose, make_pose, se3_exp, so3_exp, so3_log
from dvs_core.scenarios import Scenario, load_scenario
from dvs_core.sim.photometric import run_photometric
from dvs_core.world.renderer import Renderer
from dvs_core.world.scene import make_scene, reference_pose

VISP_CAMERA = Camera(320, 240, 870.0, 870.0, 160.0, 120.0)
"""ViSP's example: vpCameraParameters cam(870, 870, 160, 120) and a 320×240 image."""
TEXTURE = "astronaut"
"""A photograph, as ViSP's Klimt painting: the procedural textures (marble, …) vary too fast for the
photometric law's basin at 870 px focal length."""


def _visp_initial() -> tuple[list[float], list[float]]:
    """T_c*c (cm, θu in degrees) of ViSP's start: cMo.buildFrom(0, 0, 1.2, θu = (15°, −5°, 20°)) with
    the desired cdMo a pure 1 m translation along z (vpHomogeneousMatrix's six numbers are a translation
    and a θu vector, radians): T_c*c = cdMo · cMo⁻¹."""
    cMo = make_pose(so3_exp(np.radians([15.0, -5.0, 20.0])), [0.0, 0.0, 1.2])
    T = make_pose(np.eye(3), [0.0, 0.0, 1.0]) @ inv_pose(cMo)
    return [float(c) for c in T[:3, 3] * 100.0], [float(d) for d in np.degrees(so3_log(T[:3, :3]))]


def _visp_scenario(translation_cm: list[float], rotation_deg: list[float]) -> Scenario:
    """The shipped "plane" scenario as ViSP's case: K̂ = K = ViSP's camera, no noise (the 8-bit
    rounding stays), a 60 cm plane at 1 m with black around it (ViSP's image simulator's 0), dt 0.04 s."""
    c = VISP_CAMERA
    intrinsics = {"au": c.au, "av": c.av, "u0": c.u0, "v0": c.v0}
    return load_scenario("plane").with_overrides(
        {
            "camera.width": c.width,
            "camera.height": c.height,
            **{f"camera.{k}": v for k, v in intrinsics.items()},
            **{f"assumed.{k}": v for k, v in intrinsics.items()},
            "world.texture": TEXTURE,
            "world.size": 0.6,
            "world.noise_sigma": 0.0,
            "world.background": False,
            "initial.translation_cm": translation_cm,
            "initial.rotation_deg": rotation_deg,
            "dt": 0.04,
        }
    )


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(make_scene("plane", size=0.6, texture=TEXTURE, background=False), VISP_CAMERA)


def test_visp_start_pose() -> None:
    """ViSP's start read as this project's T_c*c: the inverse rotation, and the camera 1.2 m from the
    object's centre (which the reference camera sees 1 m ahead, at (0, 0, 100) cm)."""
    t, r = _visp_initial()
    np.testing.assert_allclose(r, [-15.0, 5.0, -20.0], atol=1e-9)
    assert np.linalg.norm(np.subtract(t, [0.0, 0.0, 100.0])) == pytest.approx(120.0)


def test_interaction_matrix_predicts_the_rendered_image_motion(renderer: Renderer) -> None:
    """Each column of L_I (Z = 1 m, exact for this fronto-parallel plane at 1 m) against the central
    difference of images rendered at T_wc · exp(±ξ^) for a 1 mm / 1 mrad twist: same sign and
    direction (correlation; v_z and ω_z, which leave the principal point still, move the pixels least
    and correlate least), and a gain near 1 (ViSP's smoothed 7-tap gradient reads a textured image's
    gradient a little low)."""
    T0 = reference_pose(1.0)
    image = renderer.render(T0, quantise=False).image
    L = interaction_matrix(luminance_feature(image, VISP_CAMERA, 10), 1.0)
    for i in range(6):
        xi = np.zeros(6)
        xi[i] = 1e-3
        plus = renderer.render(T0 @ se3_exp(xi), quantise=False).image.astype(float)
        minus = renderer.render(T0 @ se3_exp(-xi), quantise=False).image.astype(float)
        observed = ((plus - minus) / 2e-3)[10:-10, 10:-10].ravel()
        predicted = L[:, i]
        corr = observed @ predicted / np.sqrt((observed @ observed) * (predicted @ predicted))
        gain = observed @ predicted / (predicted @ predicted)
        assert corr > 0.8, (i, corr)
        assert 0.8 < gain < 1.5, (i, gain)


@pytest.mark.parametrize("law", ["gauss_newton", "levenberg_marquardt", "esm"])
def test_every_law_converges_from_near_the_goal(law: PhotometricLawName, renderer: Renderer) -> None:
    """The sign of the laws for this project's twist (current frame, T_wc ← T_wc · exp(ξ^ dt)): from
    4.9 mm / 0.5° every law, at ViSP's gain, meets ViSP's stop rule within a few tens of steps."""
    s = _visp_scenario([0.2, -0.2, 0.4], [0.2, 0.2, 0.4])
    run = run_photometric(s, PhotometricOptions(law=law, max_steps=60), renderer=renderer)
    assert run.converged, run.reason
    assert run.translation_mm < 2.0 and run.rotation_deg < 0.1, (run.translation_mm, run.rotation_deg)
    assert run.sse[-1] < 1e-3 * run.sse[0]


def test_visp_example_case_levenberg_marquardt(renderer: Renderer) -> None:
    """ViSP's example reproduced: start cMo = (0, 0, 1.2 m, θu = 15°, −5°, 20°), Z = 1, border 10,
    λ = 30, μ = 0.01 then 0.0001 after 89 steps, L and H at the desired image, dt = 0.04 s, K̂ = K.

    ViSP's own stop rule, Σe² ≤ 10⁴ (RMS 0.39 grey over the 300 × 220 pixels), is met a few
    millimetres from the goal; continued to Σe² ≤ 100, the same run ends well below 1 mm and 0.1°."""
    s = _visp_scenario(*_visp_initial())
    run = run_photometric(s, PhotometricOptions(), renderer=renderer)
    assert run.converged, run.reason
    assert run.steps < 400
    assert run.translation_mm < 5.0 and run.rotation_deg < 0.3, (run.translation_mm, run.rotation_deg)
    tight = run_photometric(s, PhotometricOptions(sse_threshold=100.0), renderer=renderer)
    assert tight.converged, tight.reason
    assert tight.translation_mm < 1.0 and tight.rotation_deg < 0.1, (tight.translation_mm, tight.rotation_deg)


def test_runner_stops_when_the_error_grows(renderer: Renderer) -> None:
    """Gauss–Newton on the current image's matrix, at λ = 30 from ViSP's start, leaves its basin on
    this texture: the run stops with a reason (diverged or lost), never at the budget."""
    s = _visp_scenario(*_visp_initial())
    run = run_photometric(s, PhotometricOptions(law="gauss_newton"), renderer=renderer)
    assert not run.converged
    assert run.reason.startswith(("diverged", "lost")), run.reason
    assert len(run.sse) == run.steps + 1 and run.twists.shape == (run.steps, 6)
