"""The REST docs read well: each error name is mapped to its equations, every settings field is
described with its equation and has the shipped default as its example (Swagger UI fills request
bodies from the examples), and ``overrides`` has a documented, valid example."""

from __future__ import annotations

import re

from app.schemas import OVERRIDES_EXAMPLE
from dvs_core.lessons import scenario_value
from dvs_core.scenarios import load_scenario


def _schemas(api) -> dict:
    return api.get("/openapi.json").json()["components"]["schemas"]


def test_error_names_are_mapped_to_the_papers_equations(api):
    doc = _schemas(api)["Method"]["properties"]["error"]["description"]
    for name, eq in (("nonmetric", "(12)"), ("modified", "(16)"), ("plane", "(9)"), ("pose", "(4)")):
        assert re.search(rf"\b{name} {re.escape(eq)}", doc), (name, doc)


def test_every_settings_field_is_described_with_an_equation_and_a_sensible_example(api):
    schemas = _schemas(api)
    defaults = load_scenario("plane")
    keys = {"gamma": "control.gamma", "pyramid_levels": "estimator.pyramid_levels", "lam": "control.lam"}
    for section in ("Gains", "Method", "Calibration", "Lighting"):
        for name, prop in schemas[section]["properties"].items():
            # its equation of the paper, or for photometric visual servoing, its paper
            assert re.search(r"\(\d{1,2}\)|Collewet & Marchand 2011", prop["description"]), (section, name)
            (example,) = prop["examples"]
            bounds = [a for a in prop["anyOf"] if a.get("type") in ("number", "integer")]
            for b in bounds:  # inside the field's own range, not at a bound
                assert b.get("minimum", -1e9) < example < b.get("maximum", 1e9), (name, example)
            if name in keys:
                assert example == scenario_value(defaults, keys[name]), name
    assert schemas["Gains"]["properties"]["gamma"]["examples"] == [10.0]  # not the bound 1000
    assert schemas["Method"]["properties"]["pyramid_levels"]["examples"] == [3]  # not the bound 1


def test_overrides_have_a_documented_valid_example(api):
    prop = _schemas(api)["RunRequest"]["properties"]["overrides"]
    assert prop["examples"] == [OVERRIDES_EXAMPLE]
    keys = re.findall(r"\b[a-z_]+\.[a-z_]+\b", prop["description"])
    assert {"control.error", "assumed.au", "stop.max_steps"} <= set(keys)
    sc = load_scenario("plane")
    for key in keys:  # every key the description names is a real scenario field
        scenario_value(sc, key)
    assert sc.with_overrides(OVERRIDES_EXAMPLE).control.error == "plane"
