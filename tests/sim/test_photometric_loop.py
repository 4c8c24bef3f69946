"""Photometric visual servoing (Collewet & Marchand 2011) on the project's renderer: the interaction
matrix against the rendered image motion, and the closed loop on ViSP's example case
(example/direct-visual-servoing/photometricVisualServoing*.cpp)."""

from __future__ import annotations

import numpy as np
import pytest

from dvs_core.camera import Camera
from dvs_core.control.photometric import PhotometricLawName, interaction_matrix, luminance_feature
from dvs_core.geometry import inv_pose, make_pose, se3_exp, so3_exp, so3_log
from dvs_core.scenarios import Scenario, load_scenario
from dvs_core.sim import PhotometricSimulation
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
    """The shipped ``visp-photometric`` scenario (ViSP's case: K̂ = K = ViSP's camera, no noise but the
    8-bit rounding, a 60 cm plane at 1 m with black around it, dt 0.04 s, ViSP's stop rule and
    budget) from another start."""
    return load_scenario("visp-photometric").with_overrides(
        {"initial.translation_cm": translation_cm, "initial.rotation_deg": rotation_deg}
    )


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(make_scene("plane", size=0.6, texture=TEXTURE, background=False), VISP_CAMERA)


def test_visp_start_pose() -> None:
    """ViSP's start read as this project's T_c*c: the inverse rotation, and the camera 1.2 m from the
    object's centre (which the reference camera sees 1 m ahead, at (0, 0, 100) cm); the shipped
    scenario holds it, and ViSP's camera."""
    t, r = _visp_initial()
    np.testing.assert_allclose(r, [-15.0, 5.0, -20.0], atol=1e-9)
    assert np.linalg.norm(np.subtract(t, [0.0, 0.0, 100.0])) == pytest.approx(120.0)
    sc = load_scenario("visp-photometric")
    np.testing.assert_allclose(sc.initial.translation_cm, t, atol=5e-4)
    np.testing.assert_allclose(sc.initial.rotation_deg, r, atol=1e-9)
    assert sc.camera.camera() == sc.assumed.camera(sc.camera) == VISP_CAMERA
    assert (sc.method, sc.photometric.sse_threshold) == ("photometric", 1e4)
    assert (sc.stop.max_steps, sc.dt) == (400, 0.04)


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
def test_every_law_converges_from_near_the_goal(law: PhotometricLawName) -> None:
    """The sign of the laws for this project's twist (current frame, T_wc ← T_wc · exp(ξ^ dt)): from
    4.9 mm / 0.5° every law, at ViSP's gain, meets ViSP's stop rule within a few tens of steps."""
    s = _visp_scenario([0.2, -0.2, 0.4], [0.2, 0.2, 0.4])
    sim = PhotometricSimulation(s.with_overrides({"photometric.law": law, "stop.max_steps": 60}))
    run = sim.run()
    assert run.status == "converged", run.reason
    assert run.final_translation_mm < 2.0 and run.final_rotation_deg < 0.1, run.reason
    assert sim.sse[-1] < 1e-3 * sim.sse[0]


def test_visp_example_case_levenberg_marquardt() -> None:
    """ViSP's example reproduced: start cMo = (0, 0, 1.2 m, θu = 15°, −5°, 20°), Z = 1, border 10,
    λ = 30, μ = 0.01 then 0.0001 after 89 steps, L and H at the desired image, dt = 0.04 s, K̂ = K.

    ViSP's own stop rule, Σe² ≤ 10⁴ (RMS 0.39 grey over the 300 × 220 pixels), is met a few
    millimetres from the goal; continued to Σe² ≤ 100, the same run ends well below 1 mm and 0.1°."""
    s = load_scenario("visp-photometric")
    run = PhotometricSimulation(s).run()
    assert run.status == "converged", run.reason
    assert run.steps < 400
    assert run.final_translation_mm < 5.0 and run.final_rotation_deg < 0.3, run.reason
    tight = PhotometricSimulation(s.with_overrides({"photometric.sse_threshold": 100.0})).run()
    assert tight.status == "converged", tight.reason
    assert tight.final_translation_mm < 1.0 and tight.final_rotation_deg < 0.1, tight.reason


def test_the_run_stops_when_the_error_grows() -> None:
    """Gauss–Newton on the current image's matrix, at λ = 30 from ViSP's start, leaves its basin on
    this texture: the run stops with a reason (diverged or the object left the view), never at the
    budget, and the robot is stopped."""
    s = _visp_scenario(*_visp_initial())
    sim = PhotometricSimulation(s.with_overrides({"photometric.law": "gauss_newton"}))
    run = sim.run()
    assert run.status == "failed"
    assert run.reason.startswith(("diverged", "the object left the view")), run.reason
    assert len(sim.sse) == run.steps and not np.any(run.arrays["twist"][-1])


def test_view_check_stops_a_start_that_sees_too_little() -> None:
    """The simulator's view check (ground truth): at the goal all of I*'s surface is in view; from a
    start 25 cm to the side (the view is 37 cm wide at 1 m) about a third is, below
    ``stop.min_visible``, and the run stops at its first image without moving the robot."""
    assert PhotometricSimulation(_visp_scenario([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])).object_in_view() == 1.0
    sim = PhotometricSimulation(_visp_scenario([25.0, 0.0, 0.0], [0.0, 0.0, 0.0]))
    share = sim.object_in_view()
    assert 0.25 < share < 0.4, share
    run = sim.run()
    assert run.status == "failed" and run.steps == 1, run.reason
    assert run.reason.startswith("the object left the view") and not np.any(run.arrays["twist"])


def test_live_changes_reach_the_law_and_the_rest_is_refused() -> None:
    """The law's gain and K̂ change a running photometric loop (the servo rebuilds s* and L(I*) for
    the new K̂); a change of the world's shape is a new run, refused with its key."""
    sim = PhotometricSimulation(_visp_scenario([0.2, -0.2, 0.4], [0.2, 0.2, 0.4]))
    sim.step()
    before = sim.servo.desired()[1].copy()
    sim.update({"photometric.gain": 10.0, "assumed.au": 900.0})
    assert sim.servo.options.gain == 10.0
    assert not np.allclose(sim.servo.desired()[1], before)  # L(I*) under the new α̂u
    info = sim.step()
    np.testing.assert_allclose(info.twist, -10.0 * info.eps)  # ξ = −λ δ, the new λ
    with pytest.raises(ValueError, match=r"world\.shape"):
        sim.update({"world.shape": "saddle"})


def test_a_settled_step_away_from_the_goal_is_suspect() -> None:
    """The law's step also settles where the image error is one it is blind to: from this pure
    rotation of 11.6° the camera hardly moves, δ falls below the tolerances with the camera 73 mm from
    the goal, and the goal check (the image against I*, ZNCC over the feature) makes the run suspect,
    not converged."""
    from dvs_core.bench.domain import base_scenario

    start = {"initial.translation_cm": [0.0, 0.0, 0.0], "initial.rotation_deg": [2.434, -10.042, 5.31]}
    run = PhotometricSimulation(base_scenario().with_overrides({"method": "photometric", **start})).run()
    assert run.status == "suspect", run.reason
    assert "settled" in run.reason and "does not match I*" in run.reason
    assert run.final_translation_mm > 10.0  # the verdict is true: the camera is not at the goal


def test_noise_sigma_reads_white_noise_and_errs_high_on_texture() -> None:
    """Immerkær's estimate: σ of white noise on a flat image to a few per cent; on a textured image
    the texture leaks in, so it reads more than the noise added, never less."""
    from dvs_core.sim.goal import noise_sigma

    rng = np.random.default_rng(4)
    flat = 120.0 + rng.normal(0.0, 2.0, (240, 320))
    assert noise_sigma(flat) == pytest.approx(2.0, rel=0.05)
    sim = PhotometricSimulation(_visp_scenario([0.0, 0.0, 0.0], [0.0, 0.0, 0.0]))
    textured = sim.servo.desired_image + rng.normal(0.0, 2.0, sim.servo.desired_image.shape)
    assert noise_sigma(textured) > 2.0
