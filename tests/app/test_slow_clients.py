"""Idle and slow clients cannot lock the REST API out (app.http_limits), on a real server on loopback:
500 connections that send nothing, a request head that never ends and a body trickled at one byte a
second, while ``GET /state`` goes on answering as fast as without them."""

from __future__ import annotations

import socket
import statistics
import time
from collections.abc import Callable, Iterator

import httpx
import pytest

from app.http_limits import MAX_IDLE
from app.serve import Demo, free_port

TIMEOUT = 2.0  # s: the server's request deadline here (its default is longer)
IDLE = 500


@pytest.fixture(scope="module")
def server(small: dict) -> Iterator[Demo]:
    d = Demo("plane", viser_port=free_port(), api_port=free_port(), overrides=small, request_timeout=TIMEOUT)
    d.start(play=False)
    yield d
    d.close()


def _latencies(url: str, n: int = 20) -> list[float]:
    """Seconds of ``n`` GET /state, each on a new connection (as a new page or script would)."""
    out = []
    for _ in range(n):
        t = time.perf_counter()
        assert httpx.get(f"{url}/state", timeout=30).status_code == 200
        out.append(time.perf_counter() - t)
    return out


class Raw:
    """A raw client connection that keeps what the server sent; ``reply()`` is it once the server has
    closed the connection, None while it is open."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=30)
        self.sock.setblocking(False)
        self.data, self.closed = b"", False

    def send(self, data: bytes) -> None:
        self.sock.setblocking(True)
        self.sock.sendall(data)
        self.sock.setblocking(False)

    def reply(self) -> bytes | None:
        while not self.closed:
            try:
                chunk = self.sock.recv(4096)
            except BlockingIOError:
                return None
            except ConnectionResetError:
                chunk = b""
            self.data += chunk
            self.closed = not chunk
        return self.data


def _until(condition: Callable[[], bool], what: str, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"not within {timeout:g} s: {what}"
        time.sleep(0.05)


def test_500_idle_connections_neither_stay_nor_slow_state_down(server: Demo):
    port = int(server.api_url.rsplit(":", 1)[1])
    base = statistics.median(_latencies(server.api_url))
    idle = [Raw(port) for _ in range(IDLE)]
    try:
        # beyond MAX_IDLE, the longest-waiting are closed as new ones come; the rest at the deadline
        loaded = statistics.median(_latencies(server.api_url))
        print(f"\nGET /state median {base * 1e3:.1f} ms alone, {loaded * 1e3:.1f} ms beside {IDLE} idle")
        assert loaded <= 5 * base + 0.05
        assert sum(c.reply() is not None for c in idle) >= IDLE - MAX_IDLE
        _until(lambda: all(c.reply() is not None for c in idle), "every idle connection closed")
    finally:
        for c in idle:
            c.sock.close()


def test_a_slow_head_and_a_trickled_body_are_cut_at_the_deadline(server: Demo):
    port = int(server.api_url.rsplit(":", 1)[1])
    host = f"Host: 127.0.0.1:{port}\r\n".encode()
    lam = httpx.get(f"{server.api_url}/gains", timeout=30).json()["lam"]
    head, slow = Raw(port), Raw(port)
    head.send(b"GET /state HTTP/1.1\r\n" + host)  # … and the head never ends
    body = b'{"lam": 7.25}' + b" " * 27
    slow.send(b"PUT /gains HTTP/1.1\r\n" + host + b"Content-Type: application/json\r\n")
    slow.send(b"Content-Length: %d\r\n\r\n" % len(body))
    sent, answers = 0, []
    try:
        while sent < len(body) and slow.reply() is None:  # one byte a second: 40 s in all
            slow.send(body[sent : sent + 1])
            sent += 1
            answers.extend(_latencies(server.api_url, 1))  # the API answers meanwhile
            time.sleep(1.0)
        _until(lambda: slow.reply() is not None and head.reply() is not None, "both connections closed")
    finally:
        head.sock.close()
        slow.sock.close()
    print(f"\nthe trickled body was cut after {sent} of {len(body)} bytes: {slow.reply()!r}")
    assert sent < len(body)
    assert (slow.reply() or b"").startswith(b"HTTP/1.1 408 ")
    assert (head.reply() or b"").startswith(b"HTTP/1.1 408 ")
    assert httpx.get(f"{server.api_url}/gains", timeout=30).json()["lam"] == lam  # never applied
    assert answers and max(answers) < 10 * TIMEOUT  # GET /state was answered all along
