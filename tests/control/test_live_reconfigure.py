"""Live changes are exact: a reconfigured controller / predictor equals a fresh one (to 1e-12)."""

from dataclasses import replace

import numpy as np
import pytest
from control_truth import CAMERA, K_HAT, fig2_initial_pose, pixel_of, projective_truth

from dvs_core.camera import SharedCamera
from dvs_core.control import Controller, ControllerOptions
from dvs_core.estimation.predictor import TwistPredictor
from dvs_core.geometry import make_pose, se3_exp, so3_exp

M_STAR = np.array([0.05, -0.02, 0.9])
P_STAR = pixel_of(M_STAR)
NEW_K = CAMERA.with_intrinsics(au=300.0, av=900.0, u0=CAMERA.u0 - 40.0, v0=CAMERA.v0 + 40.0)
GAINS = {"lam": 6.0, "gamma": 4.0, "lambda_v": 3.0, "lambda_w": 2.0, "max_linear": 0.3, "max_angular": 0.4}
FIELDS = ("twist", "eps", "eps_star", "eps_r", "planned_px", "actual_px")


def _estimates(n: int):
    """g_k along a made-up camera motion from the Fig. 2 start (truth for the plane of control_truth)."""
    T, out = fig2_initial_pose(), []
    step = se3_exp(np.r_[0.02, -0.03, 0.1, 0.01, -0.02, 0.03] * 0.1)
    for _ in range(n):
        g = projective_truth(T, M_STAR)
        out.append((g.G, g.e, g.rho, (g.R, g.t)))
        T = T @ step
    return out


def _close(a, b) -> None:
    for name in FIELDS:
        assert np.allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-12), name
    assert a.lambda_w == pytest.approx(b.lambda_w, abs=1e-12) and a.saturated == b.saturated


@pytest.mark.parametrize("law", ["planned", "proportional"])
@pytest.mark.parametrize("error", ["nonmetric", "plane", "modified", "pose"])
@pytest.mark.parametrize("shared", [True, False], ids=["shared", "reconfigure"])
def test_live_controller_equals_fresh_one_fed_g0(law, error, shared):
    gs = _estimates(12)
    owner = SharedCamera(K_HAT)
    live = Controller(
        owner if shared else K_HAT,
        P_STAR,
        options=ControllerOptions(law=law, error=error, waypoints=20, dt=0.01),
    )
    before = [live.command(G, e, rho, k, pose_rt=rt) for k, (G, e, rho, rt) in enumerate(gs[:8])]
    if shared:  # the run's owner of K̂ changes: the controller reads it at the next call
        owner.camera = NEW_K
        live.reconfigure(options=replace(live.options, **GAINS))
    else:
        live.reconfigure(K_hat=NEW_K, options=replace(live.options, **GAINS))
    fresh = Controller(
        NEW_K, P_STAR, options=ControllerOptions(law=law, error=error, waypoints=20, dt=0.01, **GAINS)
    )
    G0, e0, rho0, rt0 = gs[0]
    fresh.command(G0, e0, rho0, 0, pose_rt=rt0)
    for k in range(8, 12):
        G, e, rho, rt = gs[k]
        a, b = live.command(G, e, rho, k, pose_rt=rt), fresh.command(G, e, rho, k, pose_rt=rt)
        _close(a, b)
    assert np.allclose(live.K_hat, NEW_K.K, rtol=0, atol=0)
    # the change is not a no-op: the old K̂ and gains give another twist for the same estimate
    old = Controller(K_HAT, P_STAR, options=ControllerOptions(law=law, error=error, waypoints=20, dt=0.01))
    old.command(G0, e0, rho0, 0, pose_rt=rt0)
    G, e, rho, rt = gs[11]
    assert np.abs(old.command(G, e, rho, 11, pose_rt=rt).twist - b.twist).max() > 1e-3
    assert len(before) == 8


def test_bad_reconfigure_changes_nothing():
    ctl = Controller(K_HAT, P_STAR, options=ControllerOptions(law="planned"))
    with pytest.raises(ValueError, match="lam"):
        ctl.reconfigure(K_hat=NEW_K, options=replace(ctl.options, lam=-1.0))
    with pytest.raises(ValueError, match="K_hat"):
        ctl.reconfigure(K_hat=np.full((3, 3), np.nan), options=replace(ctl.options, lam=5.0))
    with pytest.raises(ValueError, match="ControllerOptions"):
        ctl.reconfigure(K_hat=NEW_K, options={"lam": 5.0})
    assert ctl.options.lam == 10.0 and np.array_equal(ctl.K_hat, K_HAT.K)
    owner = SharedCamera(K_HAT)
    with pytest.raises(ValueError, match="K_hat"):
        owner.camera = K_HAT.K  # a Camera is required
    assert owner.camera == K_HAT and owner.version == 1
    owner.camera = K_HAT.with_intrinsics()  # an equal camera is not a change
    assert owner.version == 1


def _track(pred: TwistPredictor, rng: np.random.Generator, n: int):
    """Predict/observe n frames of a made-up motion (e moves with the translation, κ ≈ 0.8)."""
    G, e = np.eye(3), np.array([1.0, -2.0, 0.5])
    for _ in range(n):
        xi = rng.normal(size=6) * 0.2
        G_p, e_p = pred.predict(G, e, xi, 0.01)
        e = e_p + 0.8 * (-pred.K @ xi[:3] * 0.01) + rng.normal(size=3) * 1e-3
        pred.observe(e)
        G = G_p
    return G, e


def test_live_predictor_equals_fresh_one():
    rng = np.random.default_rng(3)
    owner = SharedCamera(K_HAT)
    live = TwistPredictor(owner)
    G, e = _track(live, rng, 6)
    assert live.kappa is not None  # κ learnt under the old K̂
    xi = np.array([0.1, -0.05, 0.3, 0.02, -0.04, 0.06])
    stale = live.predict(G, e, xi, 0.01)
    owner.camera = NEW_K
    fresh = TwistPredictor(NEW_K)
    assert live.kappa is None  # κ was fitted in the old K̂'s gauge: restarted
    for a, b in zip(live.predict(G, e, xi, 0.01), fresh.predict(G, e, xi, 0.01), strict=True):
        assert np.allclose(a, b, rtol=0, atol=1e-12)
    assert np.abs(stale[0] - fresh.predict(G, e, xi, 0.01)[0]).max() > 1e-4  # K̂ matters
    # and both keep learning the same κ from the same observations
    for pred in (live, fresh):
        _, e_rot = pred.predict(G, e, xi, 0.01)  # no κ yet: the rotated e
        pred.observe(e_rot + 0.5 * (-NEW_K.K @ xi[:3] * 0.01))
    assert live.kappa == pytest.approx(fresh.kappa, abs=1e-12) and live.kappa == pytest.approx(0.5)


def test_rotation_prediction_uses_the_new_k():
    """For a pure rotation G ← K̂ exp(−[ω dt]×) K̂⁻¹ G: exact when K̂ = K, so after the change to the
    true K the predicted homography is the true one."""
    owner = SharedCamera(K_HAT)
    pred = TwistPredictor(owner)
    owner.camera = CAMERA
    w = np.array([0.3, -0.2, 0.5])
    G_pred, _ = pred.predict(np.eye(3), np.zeros(3), np.r_[0.0, 0.0, 0.0, w], 0.1)
    T = make_pose(so3_exp(w * 0.1), np.zeros(3))
    G_true = projective_truth(T, M_STAR).G
    assert np.allclose(G_pred, G_true, atol=1e-12)
