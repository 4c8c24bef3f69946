"""Tracking (issue 11): planar to parallax as the parallax becomes observable; the planar predictor."""

from __future__ import annotations

import numpy as np
import pytest
from pairs import K_HAT, REGION, TRUE_CAMERA, Pair, renderer

from dvs_core.estimation import DirectEstimator, EstimatorOptions
from dvs_core.geometry import se3_exp
from dvs_core.world.scene import reference_pose


@pytest.mark.parametrize("parallax", ["auto", "on"])
def test_tracking_from_the_reference_takes_up_the_parallax_as_the_baseline_grows(parallax):
    """Initialised at the reference (no parallax visible), the tracker stayed planar for good (auto) or
    kept the ρ* of the reference (on): 0.024 px rising to 0.27 px over 30 frames."""
    rd = renderer("saddle")
    ref = rd.render(reference_pose())
    est = DirectEstimator(ref.image, REGION, K_HAT, options=EstimatorOptions(parallax=parallax))
    assert est.initialise(ref.image).ok
    twist, dt, T = np.array([0.06, -0.04, 0.05, 0.02, 0.03, -0.02]), 0.1, reference_pose()
    errors, planar = [], []
    for _ in range(8):
        T = T @ se3_exp(twist * dt)
        cur = rd.render(T)
        r = est.track(cur.image, twist=twist, dt=dt)
        assert r.ok
        errors.append(Pair(ref, cur, "saddle").error(r))
        planar.append(r.planar)
    print(f"parallax={parallax}: planar {planar}, errors {np.round(errors, 3)}")
    assert not planar[-1] and max(errors[2:]) <= 0.03 and max(errors) <= 0.1  # planar lock-in: 0.64 px


def test_planar_tracking_predicts_the_translation_through_the_plane():
    """A camera circling the plane (translation and rotation cancel in the image): the rotation-only
    prediction was worse than none; with the learnt plane vector the predicted start is 3x closer."""
    rd = renderer("plane")
    ref = rd.render(reference_pose())
    twist, dt = np.array([0.3, 0.0, 0.0, 0.0, -0.3, 0.0]), 0.1
    starts = {}
    for use in (True, False):
        est = DirectEstimator(ref.image, REGION, TRUE_CAMERA, options=EstimatorOptions(parallax="off"))
        T = reference_pose() @ se3_exp(twist * dt)
        assert est.initialise(rd.render(T).image).ok
        costs = []
        for _ in range(6):
            T = T @ se3_exp(twist * dt)
            cur = rd.render(T)
            r = est.track(cur.image, twist=twist if use else None, dt=dt if use else None)
            assert r.ok and r.planar and Pair(ref, cur, "plane").error(r) < 0.02
            costs.append(r.cost_history[0])  # cost (32) at the predicted start
        starts[use] = costs
    print("starting costs with / without the twist:", np.round(starts[True], 1), np.round(starts[False], 1))
    assert max(starts[True][2:]) < np.median(starts[False][2:]) / 3
    assert starts[True][0] <= starts[False][0] * 1.01  # no translation prediction before b is learnt
