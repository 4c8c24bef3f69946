"""A Monte-Carlo sweep on a Dask cluster: random initial poses and K̂ errors, every control variant.

Starts a local cluster of two worker processes (pass ``--dask ADDRESS`` to `dvs sweep` to use a real
one) and prints the success table of (12) against (9), with and without path planning.

    python examples/05_dask_sweep.py [--quick]
"""

import sys

from distributed import LocalCluster

from dvs_core.scenarios import load_scenario, small_images
from dvs_core.sim.sweep import format_table, report, run_sweep

if __name__ == "__main__":
    quick = "--quick" in sys.argv
    base = load_scenario("plane").with_overrides(small_images(275.0, 260.0) if quick else {})
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        outcomes = run_sweep(base, 1 if quick else 6, seed=3, dask_address=cluster.scheduler_address,
                             variants=["nonmetric+planning", "plane"] if quick else None)
    print(format_table(report(outcomes)))
