"""``dvs bench NAME|all [options]``: run one benchmark of :mod:`dvs_core.bench` (or all of them)."""

from __future__ import annotations

import importlib
import sys

from ..bench import BENCHMARKS

LIBRARY = {name: f"dvs_core.bench.{name}" for name in BENCHMARKS}  # benchmark → its module


def run(argv: list[str], modules: dict[str, str]) -> int:
    """Run the benchmark ``argv[0]`` (or ``all``) of ``modules`` (name → a module with
    ``main(argv) -> int``) with the options that follow."""
    choices = ", ".join((*modules, "all"))
    if not argv or argv[0] in ("-h", "--help"):
        print(f"usage: dvs bench {{{choices.replace(', ', ',')}}} [options]")
        return 0
    name, rest = argv[0], argv[1:]
    if name != "all" and name not in modules:
        print(f"dvs bench: unknown benchmark {name!r}; choose from {choices}", file=sys.stderr)
        return 2
    code = 0
    for n in modules if name == "all" else (name,):
        code |= int(importlib.import_module(modules[n]).main(rest) or 0)
    return code


def main(argv: list[str]) -> int:
    return run(argv, LIBRARY)
