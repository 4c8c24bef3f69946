"""Schema fuzzing (schemathesis 4) of every REST operation of a real `dvs serve` on loopback.

Positive and negative data, the hardening checks (no 5xx, documented status codes and content types,
responses that match their schemas), bounded to FUZZ_EXAMPLES test cases per operation and phase —
an amount of work, not a time window, so that a slow machine runs the same test, only longer.  `make
fuzz` runs the same command against a server you started.  The figures (operations, examples,
failures) are printed."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

FUZZ_EXAMPLES = int(os.environ.get("DVS_FUZZ_EXAMPLES", "4"))
CHECKS = "not_a_server_error,status_code_conformance,content_type_conformance,response_schema_conformance"


def fuzz(api: str, report: Path, examples: int = FUZZ_EXAMPLES, seed: int = 1) -> subprocess.CompletedProcess:
    st = Path(sys.executable).with_name("schemathesis")
    cmd = [str(st), "run", f"{api}/openapi.json", "--checks", CHECKS, "--mode", "all"]
    cmd += ["--max-examples", str(examples), "--seed", str(seed), "--workers", "1"]
    # a hang check, not a speed goal: its default (10 s) failed a heavy request on one loaded core
    cmd += ["--request-timeout", "120"]
    cmd += ["--report", "json", "--report-json-path", str(report)]
    # run in the report's folder: schemathesis keeps a .schemathesis/ cache in its working directory
    # the timeout only stops a hung run: it is many times what the work takes on a slow machine
    return subprocess.run(cmd, cwd=report.parent, capture_output=True, text=True, timeout=1800)


@pytest.mark.slow
def test_schemathesis_finds_no_failure(spawn, tmp_path):
    # the default set-up (a store), with a quota that a few runs and comparisons fill: the fuzz tests
    # the answers (507 past it), and runs it started beside it would take the cores it is answered on
    server = spawn("--workers", "1", "--max-stored", "2", "--quota", "1", data=tmp_path / "data")
    out = fuzz(server.api, tmp_path / "fuzz.json")
    log = server.stop()
    report = json.loads((tmp_path / "fuzz.json").read_text())
    cases, ops, took = report["test_cases"], report["operations"], report["running_time"]
    print(
        f"\nfuzz: {ops['tested']}/{ops['total']} operations, {cases['generated']} examples, "
        f"{cases['unique_failures']} failures, {len(report['errors'])} errors in {took:.0f} s"
    )
    assert out.returncode == 0, out.stdout[-4000:]
    assert cases["unique_failures"] == 0 and report["errors"] == [] and cases["generated"] > 200
    assert ops["tested"] == ops["total"] >= 20
    assert all(p["status"] == "success" for name, p in report["phases"].items() if name != "examples")
    assert "Traceback" not in log, log[-4000:]  # nothing failed inside the server either
