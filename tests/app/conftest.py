"""One real demonstrator (engine + viser + uvicorn on free loopback ports) shared by the app tests.

Small images (320×240, focal lengths halved so the view is the same) keep each step cheap.
"""

from __future__ import annotations

import socket
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from app.serve import Demo

SMALL = {
    "camera.width": 320,
    "camera.height": 240,
    "camera.au": 250.0,
    "camera.av": 250.0,
    "assumed.au": 275.0,
    "assumed.av": 260.0,
}
ARTIFACTS = Path(__file__).resolve().parents[2] / "artifacts"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def demo() -> Iterator[Demo]:
    d = Demo(
        "plane",
        viser_port=free_port(),
        api_port=free_port(),
        rate=0,
        overrides=SMALL,
        max_runs=1,
        max_stored=2,
    )
    d.start(play=False)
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
