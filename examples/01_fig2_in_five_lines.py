"""The paper's Fig. 2 task in five lines: a closed-loop run, its summary, its figure.

    python examples/01_fig2_in_five_lines.py [--quick]
"""

import sys

from _small import QUICK

from dvs_core.scenarios import load_scenario
from dvs_core.sim import Simulation

overrides = QUICK if "--quick" in sys.argv else {}
sim = Simulation(load_scenario("paper-fig2-saddle").with_overrides(overrides))
result = sim.run()  # or: while sim.active: sim.step()
print(result.summary())
result.plot("fig2.png")  # the paper-style plate: trajectory, control point, errors
