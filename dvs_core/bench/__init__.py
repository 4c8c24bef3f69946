"""``dvs bench NAME``: benchmark scripts printing medians side by side with a named peer.

Each benchmark is a module ``dvs_core.bench.NAME`` with ``main(argv) -> int``.
"""

from __future__ import annotations

import importlib
import os
import sys

BENCHMARKS = ("render", "registration", "generalisation", "loop", "association", "features")


def machine_line() -> str:
    """One line naming the machine the figures come from (the core count matters: 2 here)."""
    import platform

    import numpy as np

    return (
        f"machine: {os.cpu_count()} cores, {platform.machine()}, Python {platform.python_version()}, "
        f"numpy {np.__version__}"
    )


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
