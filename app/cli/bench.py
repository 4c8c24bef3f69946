"""``dvs bench NAME|all [options]``: the library's benchmarks (dvs_core.cli.bench) and the
demonstrator's: ``viewers``, the server's cost per viewer (app.viewers_bench), and ``own-runs``,
how many students' own runs it holds (app.own_runs_bench)."""

from __future__ import annotations

from dvs_core.cli.bench import LIBRARY, run

BENCHMARKS = {**LIBRARY, "viewers": "app.viewers_bench", "own-runs": "app.own_runs_bench"}


def main(argv: list[str]) -> int:
    return run(argv, BENCHMARKS)
