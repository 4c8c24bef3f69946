"""Deadlines for the REST server's connections, so that idle or slow clients cannot lock anyone out.

uvicorn (h11) waits for ever for a connection's first request and for a request's head and body,
and its ``limit_concurrency`` counts idle connections: 255 connections that send nothing made every
other client's request a 503 for as long as they stayed open, and a body trickled in at one byte a
second was read to its end.  :class:`BoundedH11Protocol` adds what a server facing a classroom needs:

* a **request deadline**: a request (its head and its body) must arrive whole within
  ``request_timeout`` seconds of its first byte, or of the connection's opening; else the server
  answers 408 and closes the connection;
* **idle connections are bounded**: when more than ``max_idle`` connections wait between requests,
  the longest-waiting ones are closed as a new one comes (a client that reuses its connection opens
  a new one, as after uvicorn's own keep-alive timeout).

Handling a request (the app's own time) has no deadline here: the engine bounds its commands.
"""

from __future__ import annotations

import asyncio
from functools import partial
from typing import Any

from uvicorn.protocols.http.h11_impl import H11Protocol

REQUEST_TIMEOUT = 10.0  # s: a whole request, head and body (a JSON body is at most 64 kB)
MAX_IDLE = 128  # connections kept open between requests (polling pages, keep-alive clients)
TIMEOUT_RESPONSE = b"HTTP/1.1 408 Request Timeout\r\ncontent-length: 0\r\nconnection: close\r\n\r\n"


class BoundedH11Protocol(H11Protocol):
    """uvicorn's h11 protocol with a deadline for each request and a bound on idle connections."""

    def __init__(self, *args: Any, request_timeout: float, max_idle: int, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.request_timeout = request_timeout
        self.max_idle = max_idle
        self._deadline: asyncio.TimerHandle | None = None
        self._idle_since: float | None = None  # when it began to wait for a request; None while one
        # is received or handled

    # -------------------------------------------------------------------- the request's deadline
    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._idle_since = self.loop.time()  # waiting for its first request: idle, and evictable
        self._arm()  # an opened connection must send its request, like any other
        self._evict_idle()

    def data_received(self, data: bytes) -> None:
        if self._idle_since is not None:  # the first bytes of a new request
            self._idle_since = None
            self._arm()
        super().data_received(data)
        if self.cycle is not None and not self.cycle.more_body:  # received whole: the app's turn
            self._disarm()

    def on_response_complete(self) -> None:
        super().on_response_complete()  # arms uvicorn's keep-alive timeout
        self._idle_since = self.loop.time()

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm()
        super().connection_lost(exc)

    def _arm(self) -> None:
        self._disarm()
        self._deadline = self.loop.call_later(self.request_timeout, self._timed_out)

    def _disarm(self) -> None:
        if self._deadline is not None:
            self._deadline.cancel()
            self._deadline = None

    def _timed_out(self) -> None:
        """The request did not arrive in time: 408 unless a response has begun, then close."""
        self._deadline = None
        if self.transport.is_closing():
            return
        if self.cycle is None or not self.cycle.response_started:
            self.transport.write(TIMEOUT_RESPONSE)
        self.transport.close()

    # -------------------------------------------------------------------- idle connections
    def _evict_idle(self) -> None:
        """Close the longest-waiting idle connections beyond ``max_idle`` (this new one is the last)."""
        idle = sorted(
            (p for p in self.connections if isinstance(p, BoundedH11Protocol) and p._idle_since is not None),
            key=lambda p: p._idle_since or 0.0,
        )
        for protocol in idle[: max(0, len(idle) - self.max_idle)]:
            protocol.transport.close()


def bounded_h11(request_timeout: float = REQUEST_TIMEOUT, max_idle: int = MAX_IDLE) -> Any:
    """The protocol factory for ``uvicorn.Config(http=...)``."""
    return partial(BoundedH11Protocol, request_timeout=request_timeout, max_idle=max_idle)
