"""Live changes of a running Simulation are exact, for every estimator and robot.

After ``update`` the next steps equal those of a simulation built with the new values from the same
state: same world, robot and registration state, a FRESH twist predictor for the new K̂ and a FRESH
controller built with the new K̂ and gains, fed the k = 0 estimate (Controller's docstring, (24)/(27)).
"""

import numpy as np
import pytest

from dvs_core.control import Controller, ControllerOptions
from dvs_core.estimation.predictor import TwistPredictor
from dvs_core.scenarios import load_scenario, small_images
from dvs_core.sim import Simulation
from dvs_core.sim.telemetry import FIELDS

SMALL = small_images(450.0, 400.0)  # the Fig. 2 view at a quarter of the pixels, its K̂ halved
NUMERIC = [n for n in FIELDS if n not in ("reg_ms", "render_ms", "loop_ms")]  # not the timings


def _rows(sim: Simulation, since: int) -> dict[str, np.ndarray]:
    a = sim.telemetry.arrays(since)
    return {n: a[n] for n in NUMERIC}


def _fresh_twin(twin: Simulation, changed_scenario, g0) -> None:
    """Make ``twin`` a simulation built with the new values from its current state."""
    twin.scenario = changed_scenario
    cam = changed_scenario.assumed.camera(changed_scenario.camera)
    twin.estimator.predictor = TwistPredictor(cam)  # a private, fresh predictor with the new K̂
    c = changed_scenario.control
    options = ControllerOptions(
        error=c.error, law=c.law, waypoints=c.waypoints, dt=changed_scenario.dt, geodesic=c.geodesic,
        lambda_v=c.lambda_v, lambda_w=c.lambda_w, lam=c.lam, gamma=c.gamma, max_linear=c.max_linear,
        max_angular=c.max_angular,
    )  # fmt: skip
    fresh = Controller(cam, twin.controller.p_star, options=options)
    G0, e0, rho0, pose0 = g0
    fresh.command(G0, e0, rho0, 0, pose_rt=pose0)
    twin.controller = fresh
    twin.watch.rebase()  # a new world (lighting, noise): its photometric floor is measured anew
    twin.trend.restart()


@pytest.mark.parametrize(
    ("scenario", "extra"),
    [
        ("paper-fig2-saddle", {}),
        ("paper-fig2-arm", {}),
        ("paper-fig3-mobile", {"camera.au": 200, "camera.av": 205, "assumed.au": 220, "assumed.av": 220}),
        ("paper-fig2-saddle", {"estimator.kind": "features"}),
    ],
    ids=["free-direct", "arm-direct", "unicycle-direct", "free-features"],
)
def test_live_update_equals_a_fresh_simulation_from_the_same_state(scenario, extra):
    sc = load_scenario(scenario).with_overrides({**SMALL, **extra})
    live, twin = Simulation(sc), Simulation(sc)
    for _ in range(6):
        live.step(), twin.step()
    assert live.phase == "running"
    before = _rows(live, 0)
    assert all(np.array_equal(before[n], _rows(twin, 0)[n], equal_nan=True) for n in NUMERIC)  # deterministic
    cam = sc.assumed
    change = {
        "assumed.au": cam.au * 0.6, "assumed.av": cam.av * 1.8, "assumed.u0": 119.5, "assumed.v0": 159.5,
        "control.lam": 7.0, "control.gamma": 3.0, "control.lambda_v": 0.5, "control.lambda_w": 0.4,
        "control.max_linear": 0.4, "control.max_angular": 0.5,
        "world.noise_sigma": 1.5, "world.lighting.gain": 0.9, "stop.tol_v": 1e-3,
    }  # fmt: skip
    new = live.update(change)
    _fresh_twin(twin, new, live.controller.g0)
    for _ in range(4):
        live.step(), twin.step()
    a, b = _rows(live, 6), _rows(twin, 6)
    for n in NUMERIC:
        assert np.allclose(a[n], b[n], rtol=0, atol=1e-12, equal_nan=True), n
    assert np.abs(a["twist"]).max() > 0  # the robot still moves
    # the one owner of K̂ was changed: the estimator's predictor and the controller read it
    assert live.estimator.predictor.K[0, 0] == pytest.approx(cam.au * 0.6)
    assert live.controller.K_hat[1, 1] == pytest.approx(cam.av * 1.8)
    assert live.assumed_camera.u0 == 119.5
