"""Scripted-run throughput: the same batch through one worker and through several, side by side.

    python -m app.run_rate [--runs 8] [--workers 2] [--steps 100] [--rounds 3]

Each round queues ``--runs`` identical runs of the plane task (320×240, ``--steps`` steps, results in
memory) in a fresh :class:`~app.runs.RunManager` with 1 worker, then with ``--workers``, and times the
batch from its submission to its last run's end; the workers are spawned before the clock starts (a
first run that warms them up), so the figure is the steady rate a study sees.  Reported: runs per
minute for each (median over rounds), the ratio, and the median loop time of one run (its summary's
``wall_s``): how much the runs slow each other down.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from dvs_core.scenarios import load_scenario, small_images

from .runs import RunManager


def batch_rate(workers: int, runs: int, steps: int) -> tuple[float, float]:
    """Runs per minute through ``workers`` warmed-up workers, and the median loop time of a run (s)."""
    sc = load_scenario("plane").with_overrides({**small_images(275.0, 260.0), "stop.max_steps": steps})
    manager = RunManager(max_active=workers, max_stored=None)
    manager.start()
    try:
        warm, _ = manager.submit_many([(sc, {})] * workers)  # spawns every worker
        _wait(manager, [r.id for r in warm])
        t0 = time.perf_counter()
        recs, _ = manager.submit_many([(sc, {})] * runs)
        _wait(manager, [r.id for r in recs])
        elapsed = time.perf_counter() - t0
        loop = float(np.median([(manager.get(r.id).summary or {})["wall_s"] for r in recs]))
    finally:
        manager.close(timeout=30.0)
    return runs / elapsed * 60.0, loop


def _wait(manager: RunManager, ids: list[str]) -> None:
    while any(manager.get(i).status in ("queued", "running") for i in ids):
        time.sleep(0.02)
    if bad := [i for i in ids if manager.get(i).status != "done"]:
        raise SystemExit(f"run_rate: runs {bad} did not finish: {manager.get(bad[0]).error}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=int, default=8)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--rounds", type=int, default=3)
    args = p.parse_args()
    rates: dict[int, list[tuple[float, float]]] = {1: [], args.workers: []}
    for _ in range(args.rounds):
        for n in rates:
            rates[n].append(batch_rate(n, args.runs, args.steps))
    one = float(np.median([r for r, _ in rates[1]]))
    for n, got in rates.items():
        rate, loop = float(np.median([r for r, _ in got])), float(np.median([x for _, x in got]))
        print(f"{n} worker(s): {rate:6.1f} runs/min ({rate / one:.2f}× one), a run's loop {loop:.2f} s")


if __name__ == "__main__":
    main()
