"""The ``dvs`` command line: the library's commands (:mod:`dvs_core.cli`) and ``dvs serve`` (app.cli.serve).

    dvs serve | runs | run | compare | sweep | snapshot | bench  [ARGS...]   (also: python -m app.cli ...)
"""

from __future__ import annotations

import sys

from dvs_core.cli import COMMANDS as LIBRARY_COMMANDS
from dvs_core.cli import dispatch

from .bench import BENCHMARKS

COMMANDS: dict[str, tuple[str, str]] = {
    "serve": ("app.cli.serve", "start the demonstrator: engine thread + viser view + REST API"),
    "runs": ("app.cli.runs", "list, show and export the scripted runs a dvs serve keeps (its --data)"),
    **LIBRARY_COMMANDS,
    "bench": ("app.cli.bench", f"benchmarks: {', '.join((*BENCHMARKS, 'all'))}"),
}


def main(argv: list[str] | None = None) -> int:
    description = "Direct visual servoing: library, headless runs, benchmarks and the web demonstrator."
    return dispatch(list(sys.argv[1:] if argv is None else argv), COMMANDS, description=description)
