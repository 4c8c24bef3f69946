"""Benchmark scripts printing medians side by side with a named peer (``dvs bench NAME``,
:mod:`dvs_core.cli.bench`).

Each benchmark is a module ``dvs_core.bench.NAME`` with ``main(argv) -> int``.
"""

from __future__ import annotations

import os

BENCHMARKS = ("render", "registration", "generalisation", "loop", "association", "features")


def machine_line() -> str:
    """One line naming the machine the figures come from (the core count matters: 2 here)."""
    import platform

    import numpy as np

    return (
        f"machine: {os.cpu_count()} cores, {platform.machine()}, Python {platform.python_version()}, "
        f"numpy {np.__version__}"
    )
