"""Small pieces of the solver's inner loop that replaced numpy/scipy calls: each against its reference."""

from __future__ import annotations

import numpy as np
from threadpoolctl import threadpool_info

from dvs_core.camera import Camera
from dvs_core.estimation import DirectEstimator
from dvs_core.estimation.solver import _condition
from dvs_core.estimation.warp import project


def test_condition_number_matches_numpy_and_flags_non_finite_and_degenerate_matrices():
    rng = np.random.default_rng(3)
    for _ in range(100):
        G = rng.normal(size=(3, 3))
        assert np.isclose(_condition(G), np.linalg.cond(G), rtol=1e-10)
    assert _condition(np.diag([1e4, 1e4, 1e-8])) > 1e7
    assert np.isnan(_condition(np.array([[np.nan, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])))
    assert np.isinf(_condition(np.zeros((3, 3))))


def test_project_is_the_warp_29_and_marks_the_line_at_infinity_instead_of_raising():
    rng = np.random.default_rng(4)
    G, e = np.eye(3) + 0.1 * rng.normal(size=(3, 3)), rng.normal(size=3) * 0.01
    pn, rho = rng.uniform(-1, 1, (50, 2)), rng.normal(size=50)
    q = np.c_[pn, np.ones(50)] @ G.T + rho[:, None] * e
    p, q3 = project(G, e, pn, rho)
    assert np.allclose(p, q[:, :2] / q[:, 2:], rtol=1e-13) and np.allclose(q3, q[:, 2])
    flat = np.array([[1.0, 0, 0], [0, 1.0, 0], [1.0, 0, 0]])  # q₃ = u: zero at u = 0
    p0, q30 = project(flat, np.zeros(3), np.array([[0.0, 0.5], [0.5, 0.5]]), np.zeros(2))
    assert q30[0] == 0.0 and not np.isfinite(p0[0]).all() and np.allclose(p0[1], [1.0, 1.0])


def test_the_estimator_runs_blas_on_one_thread():
    """OpenBLAS's spinning workers would take the core of the fused pass's second thread."""
    ref = np.random.default_rng(5).uniform(0, 255, (120, 160)).astype(np.float32)
    DirectEstimator(ref, (40, 30, 80, 60), Camera.centred(160, 120, 150.0))
    blas = [lib for lib in threadpool_info() if lib["user_api"] == "blas"]
    assert blas and all(lib["num_threads"] == 1 for lib in blas)
