"""The `dvs` command line: the library's commands (dvs_core.cli) plus `serve` (app.cli), one dispatcher."""

from __future__ import annotations

import contextlib
import importlib
import io
import socket
import subprocess
import sys

from app.cli import COMMANDS, main
from app.serve import free_port
from dvs_core.bench import BENCHMARKS as LIBRARY_BENCHMARKS
from dvs_core.cli import COMMANDS as LIBRARY


def test_dvs_offers_serve_on_top_of_every_library_command():
    assert list(COMMANDS) == ["serve", "runs", "run", "compare", "sweep", "snapshot", "bench"]
    ours = ("serve", "runs", "bench")  # bench: the library's benchmarks and the demonstrator's
    shared = {k: v for k, v in LIBRARY.items() if k != "bench"}
    assert {k: v for k, v in COMMANDS.items() if k not in ours} == shared
    assert COMMANDS["bench"][0] == "app.cli.bench"
    for name in LIBRARY_BENCHMARKS:
        assert f" {name}," in COMMANDS["bench"][1]
    for module, _ in COMMANDS.values():
        assert callable(importlib.import_module(module).main), module
        assert module.startswith("app.cli." if module.startswith("app") else "dvs_core.cli.")


def dvs_process(*args: str) -> subprocess.CompletedProcess:
    """`python -m app.cli ARGS` (this checkout's code, as the helpers and tests run it)."""
    cmd = [sys.executable, "-m", "app.cli", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60)


def dvs(*args: str) -> subprocess.CompletedProcess:
    """`dvs ARGS` run by the same ``main`` in this process, its exit code and what it printed (an
    exception would fail the test as a traceback would; a process start per case is seconds)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(args))
        except SystemExit as exc:  # argparse's own exits
            code = exc.code if isinstance(exc.code, int) else 2
    return subprocess.CompletedProcess(["dvs", *args], code, out.getvalue(), err.getvalue())


def test_python_m_app_cli_lists_the_commands_and_dispatches():
    proc = dvs_process("--help")
    assert proc.returncode == 0, proc.stderr
    for name in COMMANDS:
        assert f"  {name} " in proc.stdout, name
    bad = dvs_process("nope")
    assert bad.returncode == 2 and "invalid choice: 'nope'" in bad.stderr
    _one_line_error(dvs_process("run", "plane", "--nope"), "dvs run: unrecognized arguments: --nope")


def test_each_command_refuses_bad_arguments_with_exit_code_2(capsys):
    assert main(["sweep", "plane", "--n", "0"]) == 2 and "--n must be ≥ 1" in capsys.readouterr().err
    assert main(["sweep", "plane", "--variants", "x"]) == 2 and "unknown variants" in capsys.readouterr().err
    assert main(["bench", "nope"]) == 2 and "unknown benchmark 'nope'" in capsys.readouterr().err
    assert main(["run", "no-such-scenario"]) == 2 and "dvs run:" in capsys.readouterr().err


def _one_line_error(proc: subprocess.CompletedProcess, *needles: str) -> str:
    """The command failed with exit code 2 and one line on stderr holding ``needles`` (no traceback)."""
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def test_a_scenario_file_that_is_not_a_mapping_or_an_uncreatable_folder_is_one_line(tmp_path):
    listed = tmp_path / "list.yaml"
    listed.write_text("- a\n- b\n")
    _one_line_error(dvs("run", str(listed)), "dvs run:", str(listed), "mapping", "list")
    blocker = tmp_path / "file"
    blocker.write_text("")
    run = dvs("run", "plane", "--out", str(blocker / "run"))
    _one_line_error(run, "cannot create the folder", "file/run")
    _one_line_error(dvs("snapshot", "--out", str(blocker / "snap")), "dvs snapshot:", "file/snap")
    _one_line_error(dvs("compare", "02-calibration", "--out", str(blocker / "c")), "dvs compare:")
    _one_line_error(dvs("sweep", "plane", "--out", str(blocker / "s")), "dvs sweep:")
    _one_line_error(dvs("run", str(tmp_path)), "unknown scenario")  # a folder: no suffix, no file
    _one_line_error(dvs("run", "plane", "--nope"), "dvs run: unrecognized arguments: --nope")


def test_dvs_serve_names_a_bad_or_taken_port_and_exits():
    _one_line_error(dvs("serve", "--viser-port", "70000"), "--viser-port", "70000", "1-65535")
    _one_line_error(dvs("serve", "--api-port", "http"), "--api-port", "'http'")
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        busy = str(taken.getsockname()[1])
        free = str(free_port())
        line = _one_line_error(dvs("serve", "--scenario", "plane", "--viser-port", busy, "--api-port", free))
        assert line == f"dvs serve: port {busy} (browser view) is already in use on 127.0.0.1"
        line = _one_line_error(dvs("serve", "--scenario", "plane", "--viser-port", free, "--api-port", busy))
        assert line == f"dvs serve: port {busy} (REST API) is already in use on 127.0.0.1"


def test_the_scripted_run_limits_and_the_runs_command_refuse_bad_arguments_in_one_line(tmp_path):
    _one_line_error(dvs("serve", "--quota", "0"), "--quota", "above 0")
    _one_line_error(dvs("serve", "--max-age", "nan"), "--max-age", "above 0")
    _one_line_error(dvs("serve", "--quota", "5", "--data", "none"), "--quota needs a data folder")
    _one_line_error(dvs("serve", "--workers", "0", "--data", str(tmp_path / "d")), "concurrent runs (0)")
    _one_line_error(dvs("runs", "list", "--data", str(tmp_path)), "no run store in", str(tmp_path))
    _one_line_error(dvs("runs", "list", "--since", "yesterday"), "'yesterday' is not an ISO date")
    _one_line_error(dvs("runs", "frobnicate"), "invalid choice")
