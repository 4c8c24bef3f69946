"""The `dvs` command line: the library's commands (dvs_core.cli) plus `serve` (app.cli), one dispatcher."""

from __future__ import annotations

import importlib
import subprocess
import sys

from app.cli import COMMANDS, main
from dvs_core.cli import COMMANDS as LIBRARY


def test_dvs_offers_serve_on_top_of_every_library_command():
    assert list(COMMANDS) == ["serve", "run", "compare", "sweep", "snapshot", "bench"]
    assert {k: v for k, v in COMMANDS.items() if k != "serve"} == LIBRARY
    for module, _ in COMMANDS.values():
        assert callable(importlib.import_module(module).main), module
        assert module.startswith("app.cli." if module.startswith("app") else "dvs_core.cli.")


def dvs(*args: str) -> subprocess.CompletedProcess:
    """`python -m app.cli ARGS` (this checkout's code, as the helpers and tests run it)."""
    cmd = [sys.executable, "-m", "app.cli", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60)


def test_python_m_app_cli_lists_the_commands_and_dispatches():
    proc = dvs("--help")
    assert proc.returncode == 0, proc.stderr
    for name in COMMANDS:
        assert f"  {name} " in proc.stdout, name
    bad = dvs("nope")
    assert bad.returncode == 2 and "invalid choice: 'nope'" in bad.stderr


def test_each_command_refuses_bad_arguments_with_exit_code_2(capsys):
    assert main(["sweep", "plane", "--n", "0"]) == 2 and "--n must be ≥ 1" in capsys.readouterr().err
    assert main(["sweep", "plane", "--variants", "x"]) == 2 and "unknown variants" in capsys.readouterr().err
    assert main(["bench", "nope"]) == 2 and "unknown benchmark 'nope'" in capsys.readouterr().err
    assert main(["run", "no-such-scenario"]) == 2 and "dvs run:" in capsys.readouterr().err
