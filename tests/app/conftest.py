"""One real demonstrator (engine + viser + uvicorn on free loopback ports) shared by the app tests.

Small images (320×240, focal lengths halved so the view is the same) keep each step cheap.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from app.serve import Demo, free_port
from dvs_core.scenarios import small_images

SMALL = small_images(275.0, 260.0)  # the plane's K̂ (550/520) halved
ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = ROOT / "artifacts"


def small_demo(**options: Any) -> Demo:
    """A started demonstrator of the plane at SMALL size on free ports, paused at step 0, flat out
    when played (``options``: more of Demo's, e.g. a token)."""
    d = Demo(
        "plane",
        viser_port=free_port(),
        api_port=free_port(),
        rate=0,
        overrides=SMALL,
        max_runs=1,
        max_stored=2,
        **options,
    )
    d.start(play=False)
    return d


@pytest.fixture(scope="session")
def demo() -> Iterator[Demo]:
    d = small_demo()
    yield d
    d.close()


@pytest.fixture(scope="session")
def small() -> dict:
    return dict(SMALL)


@pytest.fixture(scope="session")
def artifacts() -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS


@pytest.fixture(scope="session")
def port():
    return free_port


@pytest.fixture()
def api(demo: Demo) -> Iterator[httpx.Client]:
    """A client of the live REST server; the live run is reset (paused, step 0) before each test."""
    with httpx.Client(base_url=demo.api_url, timeout=60.0) as c:
        assert c.post("/run/reset").status_code == 200
        yield c


LASTING = {"stop.tol_v": 1e-12, "stop.tol_w": 1e-12, "stop.max_steps": 10_000}  # no convergence, no budget


@pytest.fixture()
def lasting(api: httpx.Client, demo: Demo) -> Iterator[dict]:
    """The shared demo's live run made to last while a page watches it (LASTING, 20 steps/s); its
    stopping rules, rate and pause are restored afterwards.  Yields LASTING (a scenario switch in the
    test passes it on)."""
    eng = demo.engine
    stop = eng.snapshot.scenario.stop
    original = {key: getattr(stop, key.removeprefix("stop.")) for key in LASTING}
    eng.call("update", LASTING)
    eng.rate = 20
    try:
        yield dict(LASTING)
    finally:
        eng.rate = 0
        api.post("/run/pause")
        if eng.snapshot.scenario.name != "plane":
            api.put("/scenario", json={"name": "plane"})
        eng.call("update", original)


class Served:
    """A real `dvs serve` process on free loopback ports (``api``: its REST base URL)."""

    def __init__(self, args: list[str], api_port: int, viser_port: int) -> None:
        ports = ["--api-port", str(api_port), "--viser-port", str(viser_port)]
        cmd = [sys.executable, "-m", "app.cli", "serve", *ports, *args]  # this checkout's code
        self.ports = (api_port, viser_port)
        self.api = f"http://127.0.0.1:{api_port}"
        self.proc = subprocess.Popen(
            cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        token = args[args.index("--token") + 1] if "--token" in args else None
        auth = {"Authorization": f"Bearer {token}"} if token else {}
        deadline = time.monotonic() + 90
        while True:
            assert self.proc.poll() is None, self.proc.stdout.read()
            try:
                httpx.get(f"{self.api}/state", headers=auth, timeout=2).raise_for_status()
                return
            except httpx.TransportError:
                assert time.monotonic() < deadline, "dvs serve did not answer"
                time.sleep(0.2)

    def stop(self) -> str:
        """SIGTERM, then the output (killed if it did not exit within 30 s)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            out, _ = self.proc.communicate(timeout=30)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
        return out


@pytest.fixture()
def spawn(small) -> Iterator[Callable[..., Served]]:
    """Start `dvs serve` processes (small images, extra CLI args, scripted runs kept in ``data`` or in
    memory only); all are stopped after the test."""
    started: list[Served] = []

    def start(*args: str, data: Path | None = None) -> Served:
        sets = [a for k, v in small.items() for a in ("--set", f"{k}={v}")]
        store = ["--data", str(data) if data is not None else "none"]  # never the user's own folder
        started.append(Served([*sets, *store, *args], free_port(), free_port()))
        return started[-1]

    yield start
    for s in started:
        s.stop()
