"""Settings sections over the Scenario, and the cv2 overlays (no servers)."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from app.settings import CALIBRATION, GAINS, LIGHTING, METHOD, describe
from dvs_core.scenarios import load_scenario
from dvs_core.sim.overlay import BLUE, GREEN, YELLOW, annotate, error_rgb, shrink, to_rgb8


@pytest.fixture(scope="module")
def plane():
    return load_scenario("plane")


def test_sections_read_the_scenario(plane):
    g = GAINS.read(plane)
    assert (g.lambda_v, g.lam, g.gamma) == (plane.control.lambda_v, plane.control.lam, plane.control.gamma)
    c = CALIBRATION.read(plane)  # plane.yaml sets au=550, av=520 and no principal point: image centre
    assert (c.au, c.av, c.u0, c.v0) == (550.0, 520.0, 319.5, 239.5)
    assert METHOD.read(plane).law == "planned" and not METHOD.live and GAINS.live


def test_partial_update_gives_only_the_changed_keys(plane):
    upd = GAINS.model(lam=4.0)
    assert GAINS.overrides(plane, upd) == {"control.lam": 4.0}
    assert plane.with_overrides(GAINS.overrides(plane, upd)).control.lam == 4.0
    assert CALIBRATION.overrides(plane, CALIBRATION.model(u0=300.0)) == {"assumed.u0": 300.0}


def test_spot_is_written_whole_and_can_be_switched_off(plane):
    assert plane.world.lighting.spot is None
    ov = LIGHTING.overrides(plane, LIGHTING.model(spot_radius=0.2))  # spot settings do not switch it on
    assert ov == {"world.lighting.spot": None}
    ov = LIGHTING.overrides(plane, LIGHTING.model(spot=True, spot_radius=0.2))
    lit = plane.with_overrides(ov)
    assert lit.world.lighting.spot.radius == 0.2 and lit.world.lighting.spot.strength == 0.6
    again = LIGHTING.overrides(lit, LIGHTING.model(spot_strength=1.5))
    assert lit.with_overrides(again).world.lighting.spot.radius == 0.2  # kept
    assert lit.with_overrides(LIGHTING.overrides(lit, LIGHTING.model(spot=False))).world.lighting.spot is None


def test_bad_values_name_the_field():
    with pytest.raises(ValidationError) as e:
        GAINS.model(lambda_w=0)
    assert describe(e.value).startswith("lambda_w: Input should be greater than 0")
    with pytest.raises(ValidationError):
        LIGHTING.model(color_gain=(1.0, -0.1, 1.0))
    with pytest.raises(ValidationError):
        METHOD.model(law="bang-bang")
    assert describe(ValueError("plain")) == "plain"


@pytest.mark.parametrize(
    ("section", "field", "key", "edge", "over"),
    [
        (CALIBRATION, "u0", "assumed.u0", 4096.0, 4096.5),
        (LIGHTING, "color_gain", "world.lighting.color_gain", [5, 5, 5], [5, 5, 5.01]),
        (LIGHTING, "spot_position", "world.lighting.spot.position", [100, 0, 0], [100.5, 0, 0]),
        (GAINS, "lam", "control.lam", 100.0, 100.5),
    ],
)
def test_each_section_accepts_exactly_what_the_scenario_accepts(plane, section, field, key, edge, over):
    """A value the scenario takes reads back through the section (no 500 on GET), and one it refuses
    the section refuses too (the same ranges); NaN and ±inf are refused by both."""
    assert section.read(plane.with_overrides({key: edge}))  # (a spot key places a default spot)
    for bad in (over, float("nan"), float("inf")):
        value = [bad, 0, 0] if isinstance(edge, list) and not isinstance(bad, list) else bad
        with pytest.raises(ValidationError):
            section.model(**{field: value})
        with pytest.raises(ValueError):
            plane.with_overrides({key: value})


def test_error_image_is_mid_grey_at_zero_and_black_outside():
    e = np.array([[0.0, 10.0], [-10.0, np.nan]], dtype=np.float32)
    g = error_rgb(e)[:, :, 0]
    assert g.tolist() == [[128, 148], [108, 0]]


def test_to_rgb8_rejects_bad_shapes():
    assert to_rgb8(np.full((2, 3), 300.0)).shape == (2, 3, 3)
    assert to_rgb8(np.full((2, 3), 300.0)).max() == 255
    with pytest.raises(ValueError, match="expected an"):
        to_rgb8(np.zeros((2, 3, 4)))


def test_annotate_draws_box_and_both_paths_in_their_colours():
    img = np.zeros((100, 200, 3), np.uint8)
    planned = np.array([[20.0, 50.0], [180.0, 50.0]])
    actual = np.array([[20.0, 80.0], [100.0, 80.0], [np.nan, np.nan]])  # NaN rows are skipped
    out = annotate(img, box=(5, 5, 50, 20), planned=planned, actual=actual)
    assert img.max() == 0  # the input is not modified
    assert (out[50, 60:140] == GREEN).all(axis=1).mean() > 0.9
    assert (out[80, 40:90] == BLUE).all(axis=1).mean() > 0.9
    assert (out[5, 10:50] == YELLOW).all(axis=1).mean() > 0.9
    half, s = shrink(img, 100)
    assert half.shape == (50, 100, 3) and s == 0.5
    small = annotate(half, planned=planned, scale=s)
    assert (small[25, 30:70] == GREEN).all(axis=1).mean() > 0.9
