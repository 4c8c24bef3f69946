"""Benchmark scripts printing medians side by side with a named peer (``dvs bench NAME``,
:mod:`dvs_core.cli.bench`).

Each benchmark is a module ``dvs_core.bench.NAME`` with ``main(argv) -> int``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

BENCHMARKS = ("render", "registration", "generalisation", "loop", "association", "features", "domain")


def machine_line() -> str:
    """One line naming the machine the figures come from (the core count matters: 2 here)."""
    import platform

    import numpy as np

    return (
        f"machine: {os.cpu_count()} cores, {platform.machine()}, Python {platform.python_version()}, "
        f"numpy {np.__version__}"
    )


Column = tuple[str, str, str]  # (header, key of a row, format spec)


def table(rows: dict[Any, dict[str, float]], first: str, columns: Sequence[Column]) -> str:
    """``rows`` (label → figures) side by side: the label under ``first``, then one right-aligned
    column per (header, key, format spec); a figure a row lacks reads nan."""
    widths = [max(len(first), *(len(str(label)) for label in rows))] + [len(h) for h, _, _ in columns]
    cells = [
        [str(label)] + [f"{r.get(key, float('nan')):{spec}}" for _, key, spec in columns]
        for label, r in rows.items()
    ]
    widths = [max(w, *(len(c[i]) for c in cells)) for i, w in enumerate(widths)]
    head = [first.ljust(widths[0])] + [h.rjust(w) for (h, _, _), w in zip(columns, widths[1:], strict=True)]
    lines = [" ".join(head)]
    lines += [
        " ".join([c[0].ljust(widths[0])] + [v.rjust(w) for v, w in zip(c[1:], widths[1:], strict=True)])
        for c in cells
    ]
    return "\n".join(lines)
