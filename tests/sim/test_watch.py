"""The photometric floor (sim/watch.py): suspect convergence, slow divergence, lighting recovery."""

import numpy as np
import pytest

from dvs_core.control import converged
from dvs_core.scenarios import load_scenario, small_images
from dvs_core.sim import Simulation
from dvs_core.sim.watch import (
    DIVERGE_STEPS,
    FLOOR_FRAMES,
    GROWTH,
    MARGIN,
    RATIO,
    SETTLE,
    SIGNIFICANCE,
    WINDOW,
    ErrorTrend,
    RmsWatch,
    SettledError,
    step_noise,
)

SMALL = small_images(450.0, 400.0)  # Fig. 2's K̂ (900/800) halved


def test_floor_limit_and_divergence_count():
    w = RmsWatch()
    for r in (3.0, 2.0, 9.0, 2.5, 2.2):  # the median of the first FLOOR_FRAMES
        assert w.floor is None and w.limit == np.inf and not w.suspect(100.0)
        w.observe(r)
    assert FLOOR_FRAMES == 5 and w.floor == 2.5 and w.limit == pytest.approx(RATIO * 2.5 + MARGIN)
    assert not w.suspect(w.limit - 1e-9) and w.suspect(w.limit + 1e-9)
    for _ in range(DIVERGE_STEPS - 1):
        w.observe(10.0)
    assert not w.diverging
    w.observe(1.0)  # one good step resets the count: a single bad frame never stops a run
    for _ in range(DIVERGE_STEPS):
        w.observe(10.0)
    assert w.diverging and "floor 2.50" in w.describe(10.0)
    w.rebase()
    assert w.floor is None and not w.diverging


def test_error_that_grows_under_the_law_is_a_reason_to_stop():
    rng = np.random.default_rng(0)
    tr = ErrorTrend()
    decay = [np.r_[0.1, 0, 0, 0, 0.05, 0] * 0.97**k for k in range(100)]
    assert all(tr.observe(e, 1e-4, 1e-4) is None for e in decay)  # (20): ε decays
    # noise of ε_ω near the goal (a factor 30 from step to step) is not growth: the median ignores it
    noisy = [np.r_[0, 0, 0, 0, 3e-4 * rng.uniform(0.03, 1.0), 0] for _ in range(40)]
    tr = ErrorTrend()
    assert all(tr.observe(e, 5e-5, 1e-5) is None for e in decay[:60] + noisy)
    tr = ErrorTrend()
    grow = [np.r_[0.02, 0, 0, 0, 0.01, 0] * 1.02**k for k in range(60)]  # a steady runaway
    reasons = [tr.observe(e, 1e-4, 1e-4) for e in grow]
    first = next(k for k, r in enumerate(reasons) if r is not None)
    assert WINDOW <= first < 60 and "its minimum" in reasons[first]
    assert f"last {WINDOW} steps" in reasons[first]
    assert GROWTH == 2.0
    # translation and rotation are coupled: correcting ε_ω raises ε_v for a while (×25 here), the
    # whole ε decays — not a reason to stop (the parts alone stopped converging runs)
    coupled = [np.r_[5e-4 * (1 - 0.95**k) + 2e-5, 0, 0, 0, 1e-3 * 0.95**k, 0] for k in range(80)]
    tr = ErrorTrend()
    assert all(tr.observe(e, 5e-5, 1e-4) is None for e in coupled)
    tr = ErrorTrend()
    reasons = [tr.observe(e, 1e-4, 1e-4) for e in grow]
    tr.restart()  # a live change of K̂ or the gains moves ε by itself
    assert tr.observe(grow[-1], 1e-4, 1e-4) is None


def test_step_noise_reads_the_noise_of_a_value_and_not_its_trend():
    rng = np.random.default_rng(1)
    decay = list(0.1 * 0.97 ** np.arange(WINDOW))
    assert step_noise(decay) < 0.01 * decay[-1]  # a smooth decay's differences are nearly equal
    assert step_noise(list(1.0 + 0.2 * rng.normal(size=2000))) == pytest.approx(0.2, rel=0.1)
    assert step_noise(list(np.array(decay) + 1e-3 * rng.normal(size=WINDOW))) == pytest.approx(1e-3, rel=0.5)


def _alarms(runs: int, rng: np.random.Generator) -> int:
    """Runs ErrorTrend stops among ε decaying 3 %/step to a noise of 3·10⁻⁴ whose level then doubles."""
    level = 3e-4 * np.exp(np.linspace(0.0, np.log(2.0), 400))
    stopped = 0
    for _ in range(runs):
        tr = ErrorTrend()
        for k, s in enumerate(level):
            e = np.r_[rng.normal(0, s / 3, 3), rng.normal(0, s, 3)] + (0.03 * 0.97**k if k < 200 else 0.0)
            if tr.observe(e, 5e-5, 1e-4) is not None:
                stopped += 1
                break
    return stopped


def test_a_median_raised_by_a_louder_noise_is_not_a_runaway(monkeypatch):
    """Near the goal a louder noise doubles the windowed median of ‖ε‖ above 10× the tolerance: the rule
    without the significance test stopped such runs, the rise is not significant against the noise."""
    with_test = _alarms(100, np.random.default_rng(3))
    monkeypatch.setattr("dvs_core.sim.watch.SIGNIFICANCE", 0.0)
    without = _alarms(100, np.random.default_rng(3))
    assert with_test <= 2 and without >= 5, (with_test, without)
    monkeypatch.undo()
    # a smooth growth of the same size is a reason to stop
    smooth = [np.r_[s * 1.6, 0, 0, 0, 0, 0] for s in np.r_[np.full(60, 4e-4), 4e-4 * 1.03 ** np.arange(60)]]
    tr = ErrorTrend()
    reasons = [tr.observe(e, 5e-5, 1e-4) for e in smooth]
    assert SIGNIFICANCE == 3.0 and "step-to-step noise" in next(r for r in reasons if r)


def test_convergence_reads_the_mean_error_not_one_lucky_sample():
    """ε biased 10⁻⁴ away from 0 with a noise of 6·10⁻⁵ per component: single samples dip under
    the tolerance 5·10⁻⁵ now and then, the mean of the last SETTLE never does; without the bias the
    mean converges although most single samples are above the tolerance."""
    rng = np.random.default_rng(0)
    tol_v, tol_w = 5e-5, 1e-4
    for bias, settles in ((1e-4, False), (0.0, True)):
        noise = [np.r_[rng.normal(0, 6e-5, 3), rng.normal(0, 1e-5, 3)] for _ in range(400)]
        eps = [np.r_[bias, 0, 0, 0, 0, 0] + n for n in noise]
        st = SettledError()
        means = [st.observe(e) for e in eps]
        single = sum(converged(e, tol_v, tol_w) for e in eps[SETTLE:])
        settled = sum(converged(m, tol_v, tol_w) for m in means[SETTLE:])
        if settles:
            assert single < 0.2 * len(eps) and settled > 0.8 * len(eps)
        else:
            assert single > 0 and settled == 0, (single, settled)
    st.restart()
    assert np.array_equal(st.observe(np.ones(6)), np.ones(6))  # a fresh history: the mean of one


def _plane(**extra):
    return Simulation(load_scenario("plane").with_overrides({**SMALL, **extra}))


def test_rms_far_above_the_floor_is_a_slow_divergence_that_stops_the_robot():
    sim = _plane(**{"stop.max_steps": 60})
    for _ in range(FLOOR_FRAMES + 1):
        sim.step()
    sim.watch.floor = 0.3  # as if the run had started at the noise floor: today's RMS is far above it
    while sim.active:
        sim.step()
    res = sim.result()
    assert res.status == "failed" and "diverging" in res.reason and "floor 0.30" in res.reason, res.reason
    assert res.steps == FLOOR_FRAMES + 1 + DIVERGE_STEPS
    assert not np.any(res.arrays["twist"][-1])


def test_convergence_far_above_the_floor_is_suspect_not_success():
    sim = _plane(**{"stop.max_steps": 60})
    for _ in range(FLOOR_FRAMES + 1):
        sim.step()
    sim.watch.floor = 0.3
    sim.update({"stop.tol_v": 1.0, "stop.tol_w": 1.0})  # ε is already "small enough"
    sim.step()
    res = sim.result()
    assert res.status == "suspect" and not res.converged, res.reason
    assert "start-of-run floor 0.30" in res.reason and "may not be at the goal" in res.reason


def test_a_strong_spot_under_gain_bias_widens_to_the_surface_model_and_goes_on():
    sc = load_scenario("paper-fig2-saddle").with_overrides({**SMALL, "stop.max_steps": 20})
    sim = Simulation(sc)
    assert sim.scenario.estimator.photometric == "gain_bias"
    for _ in range(6):
        sim.step()
    sim.update({"world.lighting.spot.strength": 1.5})  # the gain/bias model cannot absorb it
    eps = [sim.last.eps]
    while sim.active:
        sim.step()
        eps.append(sim.last.eps)
    assert sim.phase == "budget", sim.reason  # not "registration diverged"
    assert sim.scenario.estimator.photometric == "surface" and sim.scenario.estimator.surface_degree == 4
    assert len(sim.notes) == 1 and "step 6" in sim.notes[0] and "widened" in sim.notes[0]
    steps = np.abs(np.diff(np.array(eps), axis=0)).max()
    assert steps < 0.03  # continued from the tracked estimate: no jump to another ρ*/G split
    assert "widened" in sim.result().summary()["notes"][0]
