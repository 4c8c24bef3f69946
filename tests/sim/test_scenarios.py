import numpy as np
import pytest
from pydantic import ValidationError

from dvs_core.geometry import rotation_angle_deg
from dvs_core.scenarios import FIG2_INITIAL, Scenario, list_scenarios, load_scenario, parse_assignments
from dvs_core.sim.lighting import spec_at


def test_shipped_scenarios_validate_and_include_the_papers():
    names = list_scenarios()
    for required in ("paper-fig2-saddle", "paper-fig3-mobile", "plane", "lighting-change", "color"):
        assert required in names
    for n in names:
        assert load_scenario(n).name == n


def test_fig2_initial_displacement_matches_the_paper():
    sc = load_scenario("paper-fig2-saddle")
    T = sc.initial.pose()
    assert np.linalg.norm(T[:3, 3]) * 100 == pytest.approx(66.2, abs=0.05)
    assert rotation_angle_deg(T[:3, :3]) == pytest.approx(33.7, abs=0.05)
    assert (sc.camera.au, sc.assumed.au, sc.assumed.av) == (500, 900, 800)
    assert (sc.control.waypoints, sc.control.lam, sc.control.gamma) == (100, 10, 10)
    for name in ("paper-fig2-saddle", "paper-fig2-arm"):  # the scenario files hold the one Fig. 2 pose
        assert load_scenario(name).initial == FIG2_INITIAL, name
    assert FIG2_INITIAL.translation_cm == (-20.95, 21.77, -58.94)  # the paper's numbers, once
    assert FIG2_INITIAL.rotation_deg == (12.0, -9.6, 30.0)


def test_overrides_are_validated_and_name_the_field():
    sc = load_scenario("plane")
    new = sc.with_overrides(["assumed.au=900", "control.law=proportional"])
    assert new.assumed.au == 900 and new.control.law == "proportional" and sc.assumed.au != 900
    with pytest.raises(ValueError, match=r"unknown scenario field 'control\.nope'"):
        sc.with_overrides({"control.nope": 1})
    with pytest.raises(ValidationError, match="lam"):
        sc.with_overrides({"control.lam": -1})
    # a sub-key of an absent optional section starts from that section's defaults
    spot = sc.with_overrides({"world.lighting.spot.radius": 0.2}).world.lighting.spot
    assert spot is not None and spot.radius == 0.2 and spot.strength == 0.6
    with pytest.raises(ValueError, match="key=value"):
        parse_assignments(["control.lam"])
    with pytest.raises(ValueError, match="unknown scenario"):
        load_scenario("no-such-scenario")


def test_unknown_keys_in_files_are_rejected(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("world: {shap: saddle}\n")
    with pytest.raises(ValidationError, match="shap"):
        load_scenario(p)
    p.write_text("world: [unclosed\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        load_scenario(p)


def test_lighting_schedule_blends_linearly():
    sc = Scenario.model_validate(
        {"world": {"lighting": {"gain": 1.0}, "lighting_changes": [{"at_step": 10, "ramp_steps": 10,
                                                                      "to": {"gain": 0.5, "bias": 20}}]}}
    )
    assert spec_at(sc.world, 0).gain == 1.0
    assert spec_at(sc.world, 15).gain == pytest.approx(0.75)
    assert spec_at(sc.world, 15).bias == pytest.approx(10.0)
    assert spec_at(sc.world, 25).gain == 0.5


@pytest.mark.parametrize("field", ["pyramid_levels", "surface_degree"])
def test_estimator_bounds_are_the_options_own(field):
    """One range per estimator option: the scenario (and the REST/GUI settings derived from it) accept
    exactly what EstimatorOptions accepts."""
    from app.settings import interval
    from dvs_core.estimation import EstimatorOptions
    from dvs_core.estimation.options import INT_BOUNDS

    lo, hi = INT_BOUNDS[field]
    sc = load_scenario("plane")
    for v in (lo, hi):
        assert getattr(sc.with_overrides({f"estimator.{field}": v}).estimator, field) == v
        assert getattr(EstimatorOptions(**{field: v}), field) == v
    for v in (lo - 1, hi + 1):
        with pytest.raises(ValidationError, match=field):
            sc.with_overrides({f"estimator.{field}": v})
        with pytest.raises(ValueError, match=field):
            EstimatorOptions(**{field: v})
    if field == "pyramid_levels":  # the method settings of the REST API and the GUI
        assert interval("method", field) == f"[{lo}, {hi}]"
