"""The loop's slowest mode (control/rate.py): the analysis against the interaction measured by finite
differences, and RateBoost on kinematic loops fed the true g."""

from dataclasses import replace

import numpy as np
import pytest
from control_truth import CAMERA, fig2_initial_pose, pixel_of, projective_truth

from dvs_core.control import Controller, ControllerOptions
from dvs_core.control.errors import nonmetric_error
from dvs_core.control.rate import AGREE, MAX_BOOST, MU_REF, WINDOW, RateBoost, slowest_mode
from dvs_core.geometry import se3_exp

M_STAR = np.array([0.0, 0.0, 1.0])
DT, LAM = 0.01, 10.0


def _interaction_modes(a: float) -> np.ndarray:
    """Eigenvalues of L = −∂ε/∂ξ at the goal for α̂ = α/a, by finite differences of (12)."""
    K_hat = CAMERA.with_intrinsics(au=500.0 / a, av=500.0 / a)
    J = np.zeros((6, 6))
    for j in range(6):
        xi = np.zeros(6)
        xi[j] = 1e-6
        g = projective_truth(se3_exp(xi), M_STAR)
        J[:, j] = nonmetric_error(g.G, g.e, g.rho, pixel_of(M_STAR), K_hat.K) / 1e-6
    return np.sort(np.linalg.eigvals(-J).real)


@pytest.mark.parametrize("a", [1 / 1.8, 1.0, 1.5, 2.0])
def test_slowest_mode_is_the_coupled_translation_rotation_block(a):
    modes = _interaction_modes(a)
    assert modes[0] == pytest.approx(slowest_mode(a), rel=1e-3)
    assert modes[-1] == pytest.approx(1.0 / (2.0 * slowest_mode(a)), rel=1e-3)  # det = 1/2
    assert slowest_mode(1.0) == pytest.approx(MU_REF) and slowest_mode(2.0) == pytest.approx(0.162, abs=1e-3)


def _run(a: float, boost: bool) -> tuple[int, RateBoost]:
    """Steps of the proportional law from the Fig. 2 start to ‖ε‖ < 1e-4, with or without RateBoost."""
    K_hat = CAMERA.with_intrinsics(au=500.0 / a, av=500.0 / a)
    ctl = Controller(K_hat, pixel_of(M_STAR), options=ControllerOptions(dt=DT))
    rb = RateBoost()
    T = fig2_initial_pose()
    for k in range(2000):
        g = projective_truth(T, M_STAR)
        out = ctl.command(g.G, g.e, g.rho, k)
        if np.linalg.norm(out.eps) < 1e-4:
            return k, rb
        if boost and not out.saturated:
            b = rb.observe(out.eps, LAM * DT, 1e-3)
            if b is not None:
                ctl.reconfigure(options=replace(ctl.options, lambda_v=LAM * b, lambda_w=LAM * b))
        T = T @ se3_exp(out.twist * DT)
    raise AssertionError("no convergence in 2000 steps")


def test_rate_boost_measures_the_slow_mode_and_speeds_up_a_short_assumed_focal_length():
    slow, rb = _run(2.0, boost=True)
    assert rb.mu == pytest.approx(slowest_mode(2.0), rel=0.1)
    assert rb.factor == pytest.approx(MU_REF / rb.mu) and 1.5 < rb.factor <= MAX_BOOST
    assert f"μ = {rb.mu:.3f} < 0.293" in rb.describe() and f"already ×{rb.factor:.2f}" in rb.describe()
    unboosted, _ = _run(2.0, boost=False)
    assert slow < 0.75 * unboosted, (slow, unboosted)
    # a right K̂ (or a long assumed focal length) is not slow: the gains are left alone
    for a in (1.0, 1 / 1.8):
        steps, rb = _run(a, boost=True)
        assert rb.factor == 1.0 and steps == _run(a, boost=False)[0]
        assert "is not slow" in rb.describe() and "more gain would not help" in rb.describe()


def test_rate_boost_decides_once_and_keeps_the_fastest_mode_within_one_per_step():
    rb = RateBoost()
    # λT_s = 0.15, two modes: the fast one (μ = 1) dies out, then the slow one (μ = 0.1) is read
    decay = [np.r_[1e-2 * np.exp(-0.015 * k), 0, 0, 0, 0, 1e-2 * np.exp(-0.15 * k)] for k in range(200)]
    out = [rb.observe(e, 0.15, 1e-4) for e in decay]
    k = next(i for i, b in enumerate(out) if b is not None)
    assert 2 * WINDOW <= k < 100 and out[k + 1 :] == [None] * (199 - k)
    assert rb.mu == pytest.approx(0.1, rel=AGREE)
    assert out[k] == pytest.approx(2.0 * rb.mu / 0.15)  # b·λT_s·μ_f ≤ 1 with μ_f = 1/(2μ_s) ...
    assert out[k] < min(MAX_BOOST, MU_REF / rb.mu)  # ... binds before MU_REF / μ_s
    rb.restart()
    assert "not measured" in rb.describe()
    assert rb.observe(np.r_[1e-5, 0, 0, 0, 0, 0], 0.1, 1e-4) == 1.0  # at the tolerance: left alone
    assert "reached the noise" in rb.describe()
