"""``dvs bench NAME|all [options]``: the library's benchmarks (dvs_core.cli.bench) and the
demonstrator's: ``viewers``, the server's cost per viewer (app.viewers_bench)."""

from __future__ import annotations

from dvs_core.cli.bench import LIBRARY, run

BENCHMARKS = {**LIBRARY, "viewers": "app.viewers_bench"}


def main(argv: list[str]) -> int:
    return run(argv, BENCHMARKS)
