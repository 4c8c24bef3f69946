"""The ``dvs`` command line.  Each sub-command lives in its own module exposing ``main(argv) -> int``;
modules are imported lazily so that ``dvs --help`` is instant."""

from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS: dict[str, tuple[str, str]] = {
    "serve": ("app.serve", "start the demonstrator: engine thread + viser view + REST API"),
    "run": ("dvs_core.sim.cli", "run a scenario headless and write telemetry and figures"),
    "compare": ("dvs_core.sim.lesson_cli", "run a lesson's side-by-side comparison headless: figure + CSV"),
    "sweep": ("dvs_core.sim.sweep", "Monte-Carlo sweep of initial poses and calibration errors"),
    "snapshot": ("dvs_core.world.snapshot", "render a reference and a displaced image to PNG"),
    "bench": (
        "dvs_core.bench",
        "benchmarks: render, registration, generalisation, loop, association, features, all",
    ),
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog="dvs",
        description="Direct visual servoing: library, headless runs, benchmarks and the web demonstrator.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(f"  {name:<9} {doc}" for name, (_, doc) in COMMANDS.items()),
    )
    parser.add_argument("command", choices=sorted(COMMANDS), metavar="COMMAND", help="see below")
    if not argv or argv[0] in ("-h", "--help"):
        parser.print_help()
        return 0
    args, rest = parser.parse_known_args(argv[:1])
    module = importlib.import_module(COMMANDS[args.command][0])
    return int(module.main([*rest, *argv[1:]]) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
