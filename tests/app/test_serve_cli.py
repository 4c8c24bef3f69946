"""`dvs serve` as a real process: prints its URLs, answers on loopback, stops cleanly on SIGTERM."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx

DVS = Path(sys.executable).with_name("dvs")


def test_serve_prints_urls_and_stops_on_sigterm(small, port):
    api, view = port(), port()
    sets = [a for k, v in small.items() for a in ("--set", f"{k}={v}")]
    cmd = [str(DVS), "serve", "--api-port", str(api), "--viser-port", str(view), *sets]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 60
        while True:
            assert proc.poll() is None, proc.stdout.read()
            try:
                state = httpx.get(f"http://127.0.0.1:{api}/state", timeout=2).json()
                break
            except httpx.TransportError:
                assert time.monotonic() < deadline, "dvs serve did not answer"
                time.sleep(0.2)
        assert (state["phase"], state["playing"]) == ("ready", False)
        assert httpx.get(f"http://127.0.0.1:{view}", timeout=5).status_code == 200  # viser's page
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, out
    assert f"http://127.0.0.1:{view}" in out and f"http://127.0.0.1:{api}/docs" in out
    assert out.rstrip().endswith("dvs serve: stopped")


def test_serve_rejects_a_bad_scenario():
    r = subprocess.run(
        [str(DVS), "serve", "--scenario", "atlantis"], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 2 and "unknown scenario 'atlantis'" in r.stderr
