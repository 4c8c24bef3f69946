"""What produced a scripted run: the software, its commit and the machine (stored with each result).

:func:`machine` is read once per process (a git call and /proc/cpuinfo); :func:`seeds` names every
seed of a scenario, so a stored run can be run again to the same numbers on the same machine.
"""

from __future__ import annotations

import functools
import importlib.metadata
import os
import platform
import subprocess
from pathlib import Path
from typing import Any

import numpy as np

from dvs_core.scenarios import Scenario

_SOURCE = Path(__file__).resolve().parents[1]  # the checkout (editable) or site-packages (installed)


def _commit() -> str | None:
    """The git commit of the running code (``+dirty`` when its files differ), or None outside a
    checkout (an installed wheel: the version names it)."""
    if not (_SOURCE / ".git").exists():
        return None
    try:
        head = subprocess.run(
            ["git", "-C", str(_SOURCE), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10
        )
        if head.returncode != 0:
            return None
        dirty = subprocess.run(
            ["git", "-C", str(_SOURCE), "status", "--porcelain", "--untracked-files=no", "app", "dvs_core"],
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


@functools.cache
def machine() -> dict[str, Any]:
    """The software and the machine this process runs on."""
    try:
        version = importlib.metadata.version("dvs")
    except importlib.metadata.PackageNotFoundError:  # run from a tree that was never installed
        version = "unknown"
    return {
        "dvs": version,
        "commit": _commit(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "platform": platform.platform(),
        "cpu": _cpu(),
        "cores": os.cpu_count(),
        "cores_usable": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
    }


def seeds(scenario: Scenario) -> dict[str, int]:
    """Every seed of ``scenario`` by its dotted key (the only source of randomness of a run)."""
    return {"world.seed": scenario.world.seed}
