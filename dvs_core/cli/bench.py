"""``dvs bench NAME|all [options]``: run one benchmark of :mod:`dvs_core.bench` (or all of them)."""

from __future__ import annotations

import importlib
import sys

from ..bench import BENCHMARKS


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(f"usage: dvs bench {{{','.join((*BENCHMARKS, 'all'))}}} [options]")
        return 0
    name, rest = argv[0], argv[1:]
    names = BENCHMARKS if name == "all" else (name,)
    for n in names:
        if n not in BENCHMARKS:
            choices = ", ".join((*BENCHMARKS, "all"))
            print(f"dvs bench: unknown benchmark {n!r}; choose from {choices}", file=sys.stderr)
            return 2
    code = 0
    for n in names:
        code |= int(importlib.import_module(f"dvs_core.bench.{n}").main(rest) or 0)
    return code
