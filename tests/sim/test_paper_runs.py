"""The paper's two experiments, run for real (renderer + estimator + controller + robot)."""

import pytest

from dvs_core.sim import run_scenario


@pytest.mark.slow
def test_paper_fig2_saddle_reaches_the_papers_accuracy():
    # Fig. 2: saddle unknown to the method, K̂ = 900/800 for α = 500, 66.2 cm / 33.7° away, planning
    res = run_scenario("paper-fig2-saddle")
    s = res.summary()
    assert res.status == "converged", s
    assert s["initial_translation_mm"] > 660 and s["initial_rotation_deg"] > 33.7
    # the paper: < 1 mm and < 0.1°; ours is several times better (README: measured figures)
    assert s["final_translation_mm"] < 0.3 and s["final_rotation_deg"] < 0.01, s
    # the control point ends on its reference position (blue path reaches p*)
    cp = res.arrays["cp_true"][-1]
    assert abs(cp[0] - res.control_point[0]) < 0.1 and abs(cp[1] - res.control_point[1]) < 0.1


@pytest.mark.slow
def test_paper_fig3_mobile_reaches_its_stopping_rule():
    # Fig. 3: unicycle with off-axle pan-tilt camera, mounting 8 cm assumed vs 10 cm true, K̂ = 440
    res = run_scenario("paper-fig3-mobile")
    s = res.summary()
    assert res.status == "converged" and s["final_eps_v"] < 0.01, s
    # the paper measured 9.68 grey levels of RMS error on real images at this stopping rule
    assert s["final_rms_grey"] < 9.68, s
    assert s["final_translation_mm"] < 0.1 * s["initial_translation_mm"], s
