"""A scenario of your own: a YAML text validated like the shipped ones, then a headless run.

    python examples/03_custom_scenario.py [--quick]
"""

import sys
import tempfile
from pathlib import Path

import yaml

from dvs_core.scenarios import load_scenario, small_images
from dvs_core.sim import Simulation

base = load_scenario("plane").model_dump(mode="json")
base.update(name="my-tilted-plane", description="A plane seen from a tilted, shifted start.")
base["initial"] = {"translation_cm": [8.0, -5.0, -20.0], "rotation_deg": [6.0, -4.0, 15.0]}
base["assumed"].update(au=650.0, av=540.0)  # K̂ off by +30 % and +8 %

with tempfile.TemporaryDirectory() as tmp:
    path = Path(tmp) / "my-tilted-plane.yaml"
    path.write_text(yaml.safe_dump(base, sort_keys=False))
    scenario = load_scenario(path)  # validated: a bad field raises a ValueError naming it
if "--quick" in sys.argv:
    scenario = scenario.with_overrides(small_images(325.0, 270.0))
result = Simulation(scenario).run()
print(result.summary())
