"""The photometric servoing law's parts (Collewet & Marchand 2011) on synthetic images: options, the
gradient filter, the interaction matrix and the laws' algebra. The closed loop on rendered images is
in tests/sim/test_photometric.py."""

from __future__ import annotations

import numpy as np
import pytest

from dvs_core.camera import Camera, SharedCamera
from dvs_core.control.photometric import (
    PhotometricOptions,
    PhotometricServo,
    interaction_matrix,
    luminance_feature,
    photometric_stop,
)

CAM = Camera(320, 240, 870.0, 870.0, 160.0, 120.0)


def _ramp(a: float, b: float, cam: Camera = CAM) -> np.ndarray:
    v, u = np.mgrid[0 : cam.height, 0 : cam.width].astype(float)
    return 100.0 + a * u + b * v


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("law", "newton"),
        ("interaction", "both"),
        ("gain", 0.0),
        ("gain", float("nan")),
        ("depth", -1.0),
        ("sse_threshold", 0.0),
        ("mu", -0.1),
        ("mu_final", float("inf")),
        ("mu_steps", -1),
        ("border", 2),
        ("border", 3.5),
        ("max_steps", 0),
        ("max_steps", True),
    ],
)
def test_options_name_the_bad_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        PhotometricOptions(**{field: value})  # type: ignore[arg-type]


def test_defaults_are_visps_example() -> None:
    o = PhotometricOptions()
    assert (o.law, o.matrix, o.gain, o.depth, o.border, o.sse_threshold) == (
        "levenberg_marquardt", "desired", 30.0, 1.0, 10, 1e4,
    )  # fmt: skip
    assert o.damping(0) == o.damping(88) == 0.01 and o.damping(89) == 1e-4
    assert PhotometricOptions(law="gauss_newton").matrix == "current"
    assert PhotometricOptions(law="esm").matrix == "mean"


def test_gradient_of_a_ramp_is_exact_in_normalised_units() -> None:
    """ViSP's filter has unit gain on a linear ramp; K̂'s focal lengths (and skew) convert px to
    normalised units."""
    f = luminance_feature(_ramp(0.7, -0.4), CAM, 10)
    assert f.intensity.size == 300 * 220
    np.testing.assert_allclose(f.gx, 870.0 * 0.7, rtol=1e-12)
    np.testing.assert_allclose(f.gy, 870.0 * -0.4, rtol=1e-12)
    np.testing.assert_allclose(f.x.reshape(220, 300)[0, :2], [(10 - 160) / 870, (11 - 160) / 870])
    skewed = Camera(320, 240, 870.0, 860.0, 160.0, 120.0, skew=5.0)
    g = luminance_feature(_ramp(0.7, -0.4), skewed, 10)
    np.testing.assert_allclose(g.gy, 5.0 * 0.7 + 860.0 * -0.4, rtol=1e-12)
    u, v = skewed.au * g.x + skewed.skew * g.y + skewed.u0, skewed.av * g.y + skewed.v0
    vv, uu = np.mgrid[10:230, 10:310]
    np.testing.assert_allclose(u, uu.ravel(), atol=1e-9)
    np.testing.assert_allclose(v, vv.ravel(), atol=1e-9)


def test_interaction_matrix_is_minus_gradient_times_point_rows() -> None:
    rng = np.random.default_rng(0)
    f = luminance_feature(rng.uniform(0, 255, (240, 320)), CAM, 10)
    Z = 1.3
    L = interaction_matrix(f, Z)
    for i in rng.integers(0, f.x.size, 20):
        x, y = f.x[i], f.y[i]
        Lx = np.array([-1 / Z, 0, x / Z, x * y, -(1 + x * x), y])
        Ly = np.array([0, -1 / Z, y / Z, 1 + y * y, -x * y, -x])
        np.testing.assert_allclose(L[i], -(f.gx[i] * Lx + f.gy[i] * Ly), rtol=1e-12, atol=1e-9)


def test_feature_refuses_bad_images() -> None:
    with pytest.raises(ValueError, match="grey"):
        luminance_feature(np.zeros((240, 320, 3)), CAM, 10)
    with pytest.raises(ValueError, match="size"):
        luminance_feature(np.zeros((100, 320)), CAM, 10)
    with pytest.raises(ValueError, match="border"):
        luminance_feature(np.zeros((240, 320)), CAM, 120)


def test_laws_solve_the_linearised_error() -> None:
    """With e = L ξ₀ exactly (L the desired matrix), Gauss–Newton on that matrix returns −λ ξ₀, and the
    damped law differs from it by the damping only."""
    rng = np.random.default_rng(1)
    desired = rng.uniform(0, 255, (240, 320))
    servo = PhotometricServo(
        CAM, desired, PhotometricOptions(law="gauss_newton", interaction="desired", gain=2.0)
    )
    L_star = servo.desired()[1]
    xi0 = np.array([0.01, -0.02, 0.005, 0.002, -0.001, 0.003])
    current = desired.copy()
    current[10:-10, 10:-10] += (L_star @ xi0).reshape(220, 300)
    xi, sse = servo.twist(current, 0)
    np.testing.assert_allclose(xi, -2.0 * xi0, rtol=1e-9, atol=1e-12)
    assert sse == pytest.approx(float(np.sum((L_star @ xi0) ** 2)))
    lm = PhotometricServo(
        CAM, desired, PhotometricOptions(law="levenberg_marquardt", gain=2.0, mu=0.0, mu_steps=1)
    )
    np.testing.assert_allclose(lm.twist(current, 0)[0], -2.0 * xi0, rtol=1e-9, atol=1e-12)
    damped = PhotometricServo(CAM, desired, PhotometricOptions(gain=2.0)).twist(current, 0)[0]
    H = L_star.T @ L_star
    expected = -2.0 * np.linalg.solve(H + 0.01 * np.diag(np.diag(H)), H @ xi0)
    np.testing.assert_allclose(damped, expected, rtol=1e-9, atol=1e-12)


def test_servo_reads_the_shared_intrinsics_at_call_time() -> None:
    desired = _ramp(0.5, 0.2)
    shared = SharedCamera(CAM)
    servo = PhotometricServo(shared, desired, PhotometricOptions(law="gauss_newton", interaction="desired"))
    before = servo.desired()[1].copy()
    shared.camera = Camera(320, 240, 800.0, 800.0, 160.0, 120.0)
    after = servo.desired()[1]
    assert not np.allclose(before, after)
    np.testing.assert_allclose(after, interaction_matrix(luminance_feature(desired, shared.camera, 10), 1.0))


def test_stop_rule() -> None:
    """ViSP's rule: stop once Σe² ≤ 10⁴ (the threshold itself included), or at the budget."""
    o = PhotometricOptions(max_steps=5)
    assert str(photometric_stop(1e4, 0, o)).startswith("converged")
    assert photometric_stop(1.1e4, 4, o) is None
    assert str(photometric_stop(1.1e4, 5, o)).startswith("budget")
