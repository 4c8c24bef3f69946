"""Schema fuzzing (schemathesis 4) of every REST operation of a real `dvs serve` on loopback.

Positive and negative data, the checks of issue 12 (no 5xx, documented status codes and content types,
responses that match their schemas), bounded to FUZZ_SECONDS.  `make fuzz` runs the same command
against a server you started.  The figures (operations, examples, failures) are printed."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

FUZZ_SECONDS = int(os.environ.get("DVS_FUZZ_SECONDS", "60"))
CHECKS = "not_a_server_error,status_code_conformance,content_type_conformance,response_schema_conformance"


def fuzz(api: str, report: Path, seconds: int = FUZZ_SECONDS, seed: int = 1) -> subprocess.CompletedProcess:
    st = Path(sys.executable).with_name("schemathesis")
    cmd = [str(st), "run", f"{api}/openapi.json", "--checks", CHECKS, "--mode", "all"]
    cmd += ["--max-time", str(seconds), "--seed", str(seed), "--workers", "1"]
    cmd += ["--report", "json", "--report-json-path", str(report)]
    # run in the report's folder: schemathesis keeps a .schemathesis/ cache in its working directory
    return subprocess.run(cmd, cwd=report.parent, capture_output=True, text=True, timeout=seconds + 120)


@pytest.mark.slow
def test_schemathesis_finds_no_failure(spawn, tmp_path):
    server = spawn()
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
