"""The goal verified in the image (sim/goal.py): at the equilibrium the ring around the template must
match the reference image I*, which a look-alike of the template does not."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dvs_core.geometry import make_pose, so3_exp
from dvs_core.scenarios import load_scenario, small_images
from dvs_core.sim import Simulation
from dvs_core.sim.goal import MIN_ZNCC, check_goal, ring_mask


@pytest.fixture(scope="module")
def converged() -> Simulation:
    """The plane at the tests' small size, run to its end (converged)."""
    sim = Simulation(load_scenario("plane").with_overrides(small_images(275.0, 260.0)))
    assert sim.run().status == "converged"
    return sim


def test_at_the_goal_the_ring_agrees_also_under_a_lighting_change(converged: Simulation):
    sim = converged
    floor = sim.watch.floor
    assert floor is not None
    goal = sim.goal_check()
    assert goal.agrees is True and goal.zncc > 0.9, goal
    brighter = 1.3 * sim.current_frame.image + 12.0  # a global gain and bias: ZNCC is blind to them
    assert check_goal(brighter, sim.reference_frame.image, sim.template_box, floor).zncc == pytest.approx(
        goal.zncc, abs=1e-9
    )


def test_a_look_alike_of_the_template_is_not_the_goal(converged: Simulation):
    """The template's pixels exactly as in I*, the rest of the image seen from 8 cm and 10° away: the
    template alone would call this the goal."""
    sim = converged
    T_far = sim.T_wc_ref @ make_pose(so3_exp(np.radians([0.0, 0.0, 10.0])), [0.08, -0.05, 0.0])
    far = sim.renderer.render(T_far).image.copy()
    x0, y0, w, h = sim.template_box
    far[y0 : y0 + h, x0 : x0 + w] = sim.reference_frame.image[y0 : y0 + h, x0 : x0 + w]
    sim.current_frame = replace(sim.current_frame, image=far)
    goal = sim.goal_check()
    assert goal.agrees is False and goal.zncc < MIN_ZNCC, goal
    assert "does not match the reference image I*" in goal.describe()


def test_a_ring_without_texture_cannot_tell():
    reference = np.full((120, 160), 128.0) + np.random.default_rng(0).normal(0.0, 1.0, (120, 160))
    current = np.full((120, 160), 90.0) + np.random.default_rng(1).normal(0.0, 1.0, (120, 160))
    box = (60, 40, 40, 40)
    ring = ring_mask(reference.shape, box)
    assert ring.sum() == (80 * 80 - 40 * 40) and not ring[40:80, 60:100].any()
    goal = check_goal(current, reference, box, rms_floor=np.sqrt(2.0))
    assert goal.agrees is None and goal.texture == pytest.approx(1.0, abs=0.1)
