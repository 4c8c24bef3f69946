"""The fused ESM pass: its Gauss–Newton gradient b = JᵀWr against finite differences of the cost (32).

Near the alignment the ESM Jacobian ½(∇I* + S•∇I_w)·M equals the exact one to first order, so b per
pixel must match the numerical gradient of the cost for every column: the 8 SL(3) generators, e, the
tangent coordinates of c and the photometric h (grey gain surface and colour channel mixing).
"""

from __future__ import annotations

import numpy as np
import pytest
from scenes import K_HAT

from dvs_core import parallel
from dvs_core.estimation import DirectEstimator, EstimatorOptions, solver
from dvs_core.estimation.solver import evaluate
from dvs_core.estimation.warp import GeoState, tangent_basis
from dvs_core.geometry import sl3_exp

SHAPE = (240, 320)
REGION = (90, 60, 140, 120)


def _pattern(x: np.ndarray, y: np.ndarray, phase: float) -> np.ndarray:
    """Smooth texture (wavelengths ≥ 40 px): Sobel and bilinear sampling are accurate on it."""
    return 128 + 40 * np.sin(x / 7.0 + phase) * np.cos(y / 9.0) + 30 * np.sin((x + 2 * y) / 13.0 - phase)


def _images(color: bool, shift: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    y, x = np.mgrid[0 : SHAPE[0], 0 : SHAPE[1]].astype(float)
    phases = (0.0, 1.0, 2.0) if color else (0.0,)
    ref = np.stack([_pattern(x, y, p) for p in phases], axis=2)
    cur = np.stack([_pattern(x - shift[0], y - shift[1], p) for p in phases], axis=2)
    cur = 0.9 * cur + 12.0  # a photometric change for (30)
    if not color:
        return ref[..., 0].astype(np.float32), cur[..., 0].astype(np.float32)
    return ref.astype(np.float32), cur.astype(np.float32)


@pytest.mark.parametrize("color", [False, True])
def test_fused_gradient_matches_finite_differences_of_the_cost(color):
    shift = (0.6, -0.4)
    ref, cur = _images(color, shift)
    opts = EstimatorOptions(parallax="on", photometric="surface", color=color, pyramid_levels=1)
    est = DirectEstimator(ref, REGION, K_HAT, options=opts)
    t = est.template
    pb = est._problem(est._pyramid(cur, 1), 0, None)
    nb = t.rho_basis.size
    rng = np.random.default_rng(0)
    c = rng.normal(size=nb)
    c /= np.linalg.norm(c)
    G = np.array([[1.0, 0.0, shift[0] / t.scale], [0.0, 1.0, shift[1] / t.scale], [0.0, 0.0, 1.0]])
    geo = GeoState(G @ sl3_exp(rng.normal(size=8) * 2e-4), np.array([1e-3, -1e-3, 5e-4]), c, True, True)
    C = t.channels
    theta = est.model.identity()
    theta[: C * C] = (np.eye(C) / 0.9 + rng.normal(size=(C, C)) * 1e-3).ravel()
    theta[-C:] = -12.0 / 0.9 + 0.2
    ev = evaluate(pb, geo, theta)
    b = ev.b / ev.n_visible
    ng = geo.n_params

    def cost(dx: np.ndarray) -> float:
        return evaluate(pb, geo.updated(dx[:ng]), theta + dx[ng:]).cost

    h = 1e-5
    eye = np.eye(len(b))
    fd = np.array([(cost(h * eye[k]) - cost(-h * eye[k])) / (2 * h) for k in range(len(b))])
    scale = np.abs(fd).max()
    print("b", np.round(b, 3), "\nfd", np.round(fd, 3))
    assert len(b) == 8 + 3 + (nb - 1) + est.model.n_params
    assert np.abs(b - fd).max() < 0.05 * scale


def test_tangent_basis_is_orthonormal_and_orthogonal_to_c():
    c = np.random.default_rng(1).normal(size=7)
    c /= np.linalg.norm(c)
    T = tangent_basis(c)
    assert T.shape == (7, 6)
    np.testing.assert_allclose(T.T @ T, np.eye(6), atol=1e-12)
    np.testing.assert_allclose(c @ T, 0.0, atol=1e-12)


def test_tracking_from_the_converged_estimate_stops_at_once_and_keeps_the_estimate():
    ref, cur = _images(False, (0.6, -0.4))
    est = DirectEstimator(ref, REGION, K_HAT, options=EstimatorOptions(parallax="off"))
    r0 = est.initialise(cur)
    p = np.array([[100.0, 70.0], [220.0, 170.0]])
    np.testing.assert_allclose(r0.warp(p), p + np.array([0.6, -0.4]), atol=0.02)
    r = est.track(cur)
    assert r.ok and r.converged and r.iterations <= 2
    assert np.abs(r.warp(p) - r0.warp(p)).max() < 0.01


def test_the_pass_split_over_two_threads_equals_the_one_thread_pass(helper_thread, monkeypatch):
    """The fused pass in parts taken by two threads (dvs_core.parallel) gives the one-call pass: the same
    residuals and samples bit for bit, the same sums to float32 rounding."""
    ref, cur = _images(True, (0.6, -0.4))
    opts = EstimatorOptions(parallax="on", photometric="surface", color=True, pyramid_levels=1)
    est = DirectEstimator(ref, REGION, K_HAT, options=opts)
    pb = est._problem(est._pyramid(cur, 1), 0, None)
    c = np.zeros(est.template.rho_basis.size)
    geo = GeoState(np.eye(3), np.array([1e-3, -1e-3, 5e-4]), c, True, True)
    theta = est.model.identity()
    assert parallel.two_cores() and len(pb.level.pn) // solver._SPLIT_MIN >= solver._PARTS
    split = evaluate(pb, geo, theta)
    monkeypatch.setattr(parallel, "_POOL", None)
    whole = evaluate(pb, geo, theta)
    assert np.array_equal(split.r, whole.r, equal_nan=True)
    assert np.array_equal(split.warped, whole.warped, equal_nan=True)
    assert np.array_equal(split.visible, whole.visible) and split.n_visible == whole.n_visible
    np.testing.assert_allclose(split.H, whole.H, rtol=1e-5, atol=1e-6 * np.abs(whole.H).max())
    np.testing.assert_allclose(split.b, whole.b, rtol=1e-5, atol=1e-6 * np.abs(whole.b).max())
    assert split.cost == pytest.approx(whole.cost, rel=1e-6)
