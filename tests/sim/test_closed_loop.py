"""Real closed-loop runs: real renderer, real estimator, real controller, real robot."""

import json

import cv2
import numpy as np
import pytest

from dvs_core.scenarios import load_scenario, small_images
from dvs_core.sim import Simulation

SMALL = small_images(275.0, 260.0)  # 320×240 keeps these runs short; K̂ is still wrong by 10 % / 4 %


@pytest.fixture(scope="module")
def plane_run():
    sc = load_scenario("plane").with_overrides({**SMALL, "stop.max_steps": 400})
    sim = Simulation(sc)
    return sim, sim.run()


def test_plane_run_converges_to_sub_millimetre(plane_run):
    _, res = plane_run
    s = res.summary()
    assert res.status == "converged", s
    assert s["final_translation_mm"] < 0.5 and s["final_rotation_deg"] < 0.05, s
    a = res.arrays
    # the translation error decreases overall and the control point ends where it started in I*
    assert a["t_err_norm"][-1] < 0.01 * a["t_err_norm"][0]
    assert np.linalg.norm(a["cp_actual"][-1] - np.asarray(res.control_point)) < 0.05
    # the photometric floor (sim/watch.py): measured on the first 5 frames, never exceeded by 10 %
    floor = a["rms_floor"][-1]
    assert np.all(np.isnan(a["rms_floor"][:4])) and floor > 0 and s["rms_floor_grey"] == floor
    assert a["rms"].max() < 1.1 * floor


def test_result_saves_telemetry_and_figures(plane_run, tmp_path):
    _, res = plane_run
    out = res.save(tmp_path / "run")
    files = ("telemetry.csv", "telemetry.npz", "summary.json", "scenario.json", "figure.png", "errors.png")
    for name in files:
        assert (out / name).stat().st_size > 0, name
    assert json.loads((out / "summary.json").read_text())["status"] == "converged"
    rows = (out / "telemetry.csv").read_text().strip().splitlines()
    assert len(rows) == res.steps + 1
    fig = cv2.imread(str(out / "figure.png"))
    assert fig.shape[0] > 400 and fig.std() > 20  # a real picture, not a blank canvas
    assert np.load(out / "telemetry.npz")["eps"].shape == (res.steps, 6)


def test_live_gain_change_and_non_live_key_refused():
    sc = load_scenario("plane").with_overrides({**SMALL, "stop.max_steps": 5})
    sim = Simulation(sc)
    sim.step()
    sim.update({"control.lam": 3.0, "assumed.au": 300.0})
    assert sim.controller.options.lam == 3.0
    assert sim.assumed_camera.au == 300.0
    with pytest.raises(ValueError, match=r"world\.shape"):
        sim.update({"world.shape": "saddle"})
    with pytest.raises(ValueError, match="lam"):
        sim.update({"control.lam": -2})
    assert sim.controller.options.lam == 3.0  # a bad value changed nothing
    while sim.active:
        sim.step()
    assert sim.phase == "budget" and "budget" in sim.reason
    assert not np.any(sim.result().arrays["twist"][-1])  # the robot is stopped at the end


def test_object_leaving_the_view_stops_the_robot_with_a_reason():
    # turned 45° away (the half field of view is 33°): the object is out of the image
    sc = load_scenario("plane").with_overrides(
        {**SMALL, "initial.translation_cm": [0.0, 0.0, 0.0], "initial.rotation_deg": [0.0, 45.0, 0.0],
         "stop.max_steps": 20}
    )
    res = Simulation(sc).run()
    assert res.status == "failed", res.summary()
    assert "view" in res.reason or "registration" in res.reason
    assert not np.any(res.arrays["twist"][-1])


def test_saddle_run_with_a_short_assumed_focal_length_boosts_its_gains():
    """A saddle start 5 cm / 3° away with α̂ = α/2 (the loop's slowest mode 0.16 instead of 0.29,
    control/rate.py): the loop measures it, raises the gains once and reaches the paper's accuracy."""
    sc = load_scenario("paper-fig2-saddle").with_overrides(
        {
            **SMALL,
            "assumed.au": 125,
            "assumed.av": 125,
            "estimator.parallax": "on",
            "control.law": "proportional",
            "initial.translation_cm": [3.0, -3.0, -2.5],
            "initial.rotation_deg": [-2.0, 2.0, 1.0],
            "stop.max_steps": 400,
        }
    )
    sim = Simulation(sc)
    res = sim.run()
    s = res.summary()
    assert res.status == "converged", s
    assert s["final_translation_mm"] < 1.0 and s["final_rotation_deg"] < 0.1, s
    notes = " | ".join(sim.notes)
    assert "gains ×" in notes, notes
    assert 1.5 < sim.boost.factor <= 2.0 and sim.boost.mu < 0.2, (sim.boost.factor, sim.boost.mu)


START_77_OF_SEED_5 = {  # α̂v = 0.65 α, principal point 19 px off
    "assumed.au": 252.3,
    "assumed.av": 161.7,
    "assumed.u0": 154.8,
    "assumed.v0": 100.9,
    "world.seed": 4,
    "initial.translation_cm": [19.3, -24.1, -27.8],
    "initial.rotation_deg": [-3.8, -12.2, 17.8],
}
START_15_OF_SEED_7 = {  # α̂ = 1.8 α / 1.3 α, its initial split of ρ* and G off by 0.3 in ε_ω
    "assumed.au": 446.7,
    "assumed.av": 323.9,
    "assumed.u0": 166.1,
    "assumed.v0": 126.6,
    "world.seed": 4,
    "initial.translation_cm": [20.8, 4.8, -32.1],
    "initial.rotation_deg": [-1.3, -22.6, 3.4],
}


@pytest.mark.parametrize("start", [START_77_OF_SEED_5, START_15_OF_SEED_7], ids=["near-goal", "wrong-prior"])
def test_a_parallax_refit_is_kept_only_when_the_data_call_for_it(start):
    """Two random starts of ``dvs sweep --random-starts`` (seeds 5 and 7) that the rule for keeping a
    refit of ρ* while tracking decides.  Start 77: a refit at step ~167, where e is small and ρ* barely
    observable, lowered the RMS by 0.001 grey and was kept; it moved the plane of G, ε_ω of (15) read
    0.0015 where the true one was 0.008, and the loop settled 20 mm and 1.2° from the goal with ε ≈ 0.
    Start 15: the initialisation's split of ρ* and G was off (ε_ω 0.68 against 0.40 true) and its prior,
    gathered at a large baseline, was confident; keeping refits only when they lowered the posterior
    cost left ε_ω wandering by 0.002 near the goal until the trend test stopped the run at 0.2 mm.
    A refit is kept when it lowers the posterior cost or when Schwarz's test finds its gain significant."""
    res = Simulation(load_scenario("paper-fig2-saddle").with_overrides({**SMALL, **start})).run()
    s = res.summary()
    assert res.status == "converged", s
    assert s["final_translation_mm"] < 1.0 and s["final_rotation_deg"] < 0.1, s
