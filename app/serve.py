"""The demonstrator in one object: the engine thread, the viser view and the REST API on uvicorn.

:class:`Demo` is what ``dvs serve`` (app.cli.serve) starts, and what the app tests and examples start
in-process.  Both servers bind ``host`` and answer only requests that name this server in Host and,
for changes and the viewer's websocket, in Origin (app.security); ``close()`` stops the loop, the
servers and any scripted runs within a few seconds.
"""

from __future__ import annotations

import errno
import socket
import threading
import time
from pathlib import Path
from typing import Any

import uvicorn

from dvs_core.scenarios import load_scenario

from .api import create_app
from .compare import MAX_IN_MEMORY as COMPARISONS_IN_MEMORY
from .compare import ComparisonManager
from .engine import Engine
from .http_limits import REQUEST_TIMEOUT, bounded_h11
from .presenter import Roles
from .runs import RunManager
from .sandbox import IDLE_S, Seats, default_runs
from .security import Policy, guarded_websockets
from .viewer import SCENE_HZ, Viewer


def free_port() -> int:
    """A loopback TCP port free now, for a :class:`Demo` started beside others (tests, benchmarks)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def listening_socket(host: str, port: int, what: str) -> socket.socket:
    """A TCP socket bound to ``host:port`` for ``what`` (uvicorn serves on it); ValueError naming the
    port when it is out of range, in use or cannot be bound, so that a start fails with one line."""
    if not 1 <= port <= 65535:
        raise ValueError(f"the {what} port must be 1-65535, got {port}")
    bare = host.strip("[]")
    # the protocol named, as getaddrinfo would give it: asyncio turns Nagle's algorithm off only on
    # sockets whose proto is TCP, and without that each answer on a kept-alive connection waited for
    # the client's delayed ACK
    family = socket.AF_INET6 if ":" in bare else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as asyncio's servers do
    try:
        sock.bind((bare, port))
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            raise ValueError(f"port {port} ({what}) is already in use on {host}") from None
        raise ValueError(f"cannot listen on {host}:{port} ({what}): {exc.strerror or exc}") from None
    return sock


class Demo:
    """The whole demonstrator in one object; ``start()`` runs it in background threads, ``close()`` ends it.

    >>> demo = Demo("plane", api_port=8001, viser_port=8081, overrides={"stop.max_steps": 50})
    >>> demo.start(); ...; demo.close()
    """

    def __init__(
        self,
        scenario: str = "plane",
        *,
        host: str = "127.0.0.1",
        viser_port: int = 8080,
        api_port: int = 8000,
        rate: float | None = None,
        overrides: dict[str, Any] | None = None,
        max_runs: int = 2,
        max_stored: int | None = 20,
        quota_bytes: int | None = None,
        max_age_s: float | None = None,
        token: str | None = None,
        view_hz: float = 10.0,
        scene_hz: float = SCENE_HZ,
        request_timeout: float = REQUEST_TIMEOUT,
        allow_hosts: tuple[str, ...] = (),
        data_dir: Path | None = None,
        own_runs: int | None = None,
        own_idle_s: float = IDLE_S,
    ) -> None:
        own_runs = default_runs() if own_runs is None else own_runs
        if own_runs < 0:
            raise ValueError(f"the number of own runs must be >= 0, got {own_runs}")
        sc = load_scenario(scenario).with_overrides(overrides or {})
        # scripted runs (kept in ``data_dir`` if given) first: a store that cannot be opened is a
        # ValueError before any port is taken
        self.runs = RunManager(
            max_active=max_runs,
            max_stored=max_stored,
            data_dir=data_dir,
            quota_bytes=quota_bytes,
            max_age_s=max_age_s,
        )
        try:  # comparisons beside them, in a folder of their own
            self.comparisons = ComparisonManager(
                max_active=max_runs,
                max_stored=None if data_dir is not None else COMPARISONS_IN_MEMORY,
                data_dir=None if data_dir is None else data_dir / "comparisons",
                quota_bytes=quota_bytes,
                max_age_s=max_age_s,
            )
        except BaseException:
            self.runs.close()
            raise
        try:
            # both ports are checked before anything is built: viser would move to the next free port
            # without a word, and a bind error of uvicorn's would end its thread, not the start
            listening_socket(host, viser_port, "browser view").close()
            self._api_socket = listening_socket(host, api_port, "REST API")
        except BaseException:
            self.comparisons.close()
            self.runs.close()  # releases the data folder
            raise
        try:
            self.host = host
            self.policy = Policy.for_bind(host, token, allow_hosts)
            self.engine = Engine(sc, rate=rate, defaults=overrides)
            self.roles = Roles(token, viser_port)  # with a token, one presenter and many watchers
            # watchers' own runs (with a token: without one every page drives the shared run)
            self.seats = Seats(own_runs, idle_s=own_idle_s) if self.roles.locked and own_runs else None
            with guarded_websockets(self.policy, self.roles.page, self.roles.stamp):
                self.viewer = Viewer(
                    self.engine,
                    host=host,
                    port=viser_port,
                    view_hz=view_hz,
                    scene_hz=scene_hz,
                    roles=self.roles,
                    comparisons=self.comparisons,  # the Lessons tab's, the REST API's too
                    sandboxes=self.seats,
                )
            if self.viewer.server.get_port() != viser_port:  # taken between the check and viser's bind
                self.viewer.stop()
                raise ValueError(f"port {viser_port} (browser view) is already in use on {host}")
        except BaseException:
            self._api_socket.close()
            self.comparisons.close()
            self.runs.close()
            raise
        self.viewer_url = f"http://{host}:{viser_port}"
        self.api_url = f"http://{host}:{api_port}"
        self.app = create_app(
            self.engine, self.runs, self.comparisons, viewer_url=self.viewer_url, policy=self.policy
        )
        config = uvicorn.Config(
            self.app,
            host=host,
            port=api_port,
            log_level="warning",
            lifespan="off",
            http=bounded_h11(request_timeout),  # deadlines for idle and slow clients (app.http_limits)
            limit_concurrency=256,  # beyond: 503 at once (idle connections are bounded below it)
            timeout_keep_alive=30,  # polling clients keep their connection (no close-vs-reuse race)
            timeout_graceful_shutdown=1,  # then open connections are closed
        )
        self.http = uvicorn.Server(config)
        self._http_thread = threading.Thread(
            target=self.http.run, kwargs={"sockets": [self._api_socket]}, name="dvs-rest", daemon=True
        )

    def start(self, *, play: bool = True, timeout: float = 30.0) -> None:
        """Start the engine, the view's refresh and the REST server (returns once it listens)."""
        self.engine.start()
        self.viewer.start()
        self.runs.start()  # the queued runs a store kept resume
        self._http_thread.start()
        deadline = time.monotonic() + timeout
        while not self.http.started:
            if not self._http_thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError(f"the REST server did not start on {self.api_url}")
            time.sleep(0.02)
        if play:  # queued: the engine applies it after its warm-up, and the banner need not wait
            self.engine.submit("start")

    def close(self) -> None:
        """Stop accepting requests, cancel scripted runs and comparisons, stop the loop and the view
        (≈ 5 s at most)."""
        self.http.should_exit = True
        self.runs.close(timeout=2.0)
        self.comparisons.close(timeout=1.0)
        self.engine.close(timeout=2.0)
        if self._http_thread.is_alive():
            self._http_thread.join(2.0)
        self._api_socket.close()
        self.viewer.stop()
