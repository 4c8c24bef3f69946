"""The paper's Fig. 2 task in five lines: a closed-loop run, its summary, its figure.

    python examples/01_fig2_in_five_lines.py [--quick]
"""

import sys

from dvs_core.scenarios import load_scenario, small_images
from dvs_core.sim import Simulation

overrides = small_images(450.0, 400.0) if "--quick" in sys.argv else {}  # 320×240, K̂ 900/800 halved
sim = Simulation(load_scenario("paper-fig2-saddle").with_overrides(overrides))
result = sim.run()  # or: while sim.active: sim.step()
print(result.summary())
result.plot("fig2.png")  # the paper-style plate: trajectory, control point, errors
