"""The command line of the library: ``dvs run | compare | sweep | snapshot | bench`` (docs/design.md §8).

One module per command, each exposing ``main(argv) -> int``; :func:`dispatch` imports it only when
its command is called, so ``dvs --help`` is instant.  The demonstrator adds ``dvs serve`` on top
(``app.cli``, the ``dvs`` console script); this package never imports ``app``.
"""

from __future__ import annotations

import argparse
import importlib
import math
from pathlib import Path
from typing import NoReturn

from ..bench import BENCHMARKS

COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("dvs_core.cli.run", "run a scenario headless and write telemetry and figures"),
    "compare": ("dvs_core.cli.compare", "run a lesson's side-by-side comparison headless: figure + CSV"),
    "sweep": ("dvs_core.cli.sweep", "Monte-Carlo sweep of initial poses and calibration errors"),
    "snapshot": ("dvs_core.cli.snapshot", "render a reference and a displaced image to PNG"),
    "bench": ("dvs_core.cli.bench", f"benchmarks: {', '.join((*BENCHMARKS, 'all'))}"),
}
"""command → (module with ``main(argv) -> int``, one line of help)."""


class Parser(argparse.ArgumentParser):
    """argparse with its errors on one line (``dvs run: argument --n: ...``) and exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: {message} (--help for usage)\n")


def output_folder(path: Path) -> Path:
    """``path``, created with its parents before any work is done (a run must not end in a traceback
    because its folder cannot be made); ValueError naming the folder if it cannot be."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"cannot create the folder {path}: {exc.strerror or exc}") from exc
    return path


def positive(text: str) -> float:
    """An argparse type: a finite number above 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text} is not a number above 0")
    return value


def port(text: str) -> int:
    """An argparse type: a TCP port number, 1-65535."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number (1-65535)") from None
    if not 1 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"{value} is not a port number (1-65535)")
    return value


def dispatch(argv: list[str], commands: dict[str, tuple[str, str]], *, description: str) -> int:
    """``dvs COMMAND [ARGS...]``: the module of COMMAND in ``commands`` runs ARGS; its exit code."""
    parser = Parser(
        prog="dvs",
        description=description,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(f"  {name:<9} {doc}" for name, (_, doc) in commands.items()),
    )
    parser.add_argument("command", choices=sorted(commands), metavar="COMMAND", help="see below")
    if not argv or argv[0] in ("-h", "--help"):
        parser.print_help()
        return 0
    args, rest = parser.parse_known_args(argv[:1])
    module = importlib.import_module(commands[args.command][0])
    return int(module.main([*rest, *argv[1:]]) or 0)
