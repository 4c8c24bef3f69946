"""Viewers sent the same broadcast window share one encoding of it (app.shared_windows).

Real parts throughout: a started demonstrator, real websocket clients that speak viser's protocol
(test_viewer_messages.viewer_socket), and, for the bytes, viser's own producer and the shared one
serving one real message buffer over a real websocket server.  Nothing waits on a duration: every
wait is for a condition, with a generous deadline.
"""

from __future__ import annotations

import asyncio
import contextlib
import copy
import time
from collections.abc import Callable, Iterator
from typing import Any

import msgspec
import pytest
import websockets.asyncio.client
import websockets.asyncio.server
import zstandard
from conftest import LASTING, small_demo
from test_viewer_messages import until, viewer_socket
from viser.infra import _infra
from viser.infra._async_message_buffer import AsyncMessageBuffer
from viser.infra._messages import Message

from app import shared_windows
from app.serve import Demo

REPLAY_DONE = "ReplayDoneMessage"
# a marker's texts: viser's create message holds the widget's props, which each assignment changes
# in place, so the compared period starts at an update (START), once every viewer has the create
OPEN, START, END = "shared-windows: open", "shared-windows: start", "shared-windows: end"
TIMEOUT = 120.0  # s, for any one condition: a loaded machine is slow, never wrong


@pytest.fixture(scope="module")
def served() -> Iterator[Demo]:
    d = small_demo()  # a demonstrator of its own: its windows, and their counts, are this module's
    d.engine.call("update", LASTING)  # no convergence while it is stepped and played
    yield d
    d.close()


def decode(frame: bytes) -> tuple[list[dict[str, Any]], float]:
    """The messages of one window (binary placeholders resolved to (dtype, bytes)) and its
    timestamp, every length of viser's layout checked (infra._infra._message_producer)."""
    inner_size, packed = (int.from_bytes(frame[i : i + 8], "little") for i in (0, 8))
    inner = zstandard.ZstdDecompressor().decompress(frame[16 : 16 + packed], max_output_size=inner_size)
    assert len(inner) == inner_size
    window = msgspec.msgpack.decode(inner)
    assert set(window) == {"messages", "timestampSec", "binaryBufferLengths"}
    buffers, offset = [], 16 + packed
    for n in window["binaryBufferLengths"]:
        offset += -offset % 8  # each buffer 8-byte aligned
        buffers.append(frame[offset : offset + n])
        offset += n
    assert offset == len(frame), "the binary buffers fill the frame"

    def resolved(value: Any) -> Any:
        if isinstance(value, dict) and "__binary_index" in value:
            return (value["dtype"], buffers[value["__binary_index"]])
        if isinstance(value, dict):
            return {k: resolved(v) for k, v in value.items()}
        if isinstance(value, list):
            return [resolved(v) for v in value]
        return value

    return [resolved(m) for m in window["messages"]], window["timestampSec"]


class Client:
    """One real viewer connection and the decoded messages of every window it received."""

    def __init__(self, ws: Any) -> None:
        self.ws = ws
        self.windows: list[list[dict[str, Any]]] = []

    @property
    def messages(self) -> list[dict[str, Any]]:
        return [m for window in self.windows for m in window]

    def read(self) -> None:
        """Decode every window received so far (the connection's thread queues them)."""
        with contextlib.suppress(TimeoutError):
            while True:
                self.windows.append(decode(self.ws.recv(timeout=0))[0])

    def saw(self, text: str) -> bool:
        return any(text in repr(m) for m in self.messages)


def read_until(viewers: list[Client], condition: Callable[[Client], bool], what: str) -> None:
    """Read every viewer until ``condition`` holds for each."""

    def done() -> bool:
        for v in viewers:
            v.read()
        return all(condition(v) for v in viewers)

    until(done, what, TIMEOUT)


def binary(value: Any) -> bool:
    """Whether a decoded message holds a binary buffer (a numpy array on the server)."""
    if isinstance(value, tuple):
        return True
    if isinstance(value, dict):
        return any(binary(v) for v in value.values())
    return isinstance(value, list) and any(binary(v) for v in value)


def between(messages: list[dict[str, Any]], start: str, end: str) -> list[dict[str, Any]]:
    """The messages after the first that shows ``start`` and before the first that shows ``end``."""
    i = next(k for k, m in enumerate(messages) if start in repr(m))
    j = next(k for k, m in enumerate(messages) if end in repr(m))
    return messages[i + 1 : j]


def test_install_is_idempotent_and_checks_viser(monkeypatch):
    assert shared_windows.install()  # the Demo already did: nothing more
    assert _infra._message_producer is shared_windows._shared_producer
    shared_windows._check_viser()  # this viser is the one the module was written against
    monkeypatch.setattr(shared_windows, "PRODUCER_SHA256", "0" * 64)  # as if viser's had changed
    with pytest.raises(RuntimeError, match="must be re-read"):
        shared_windows._check_viser()
    # a changed viser is served by its own producer, with a warning: the sharing is only a saving
    monkeypatch.setattr(_infra, "_message_producer", shared_windows.VISER_PRODUCER)
    with pytest.warns(RuntimeWarning, match="must be re-read.*encoded for it alone"):
        assert not shared_windows.install()
    assert _infra._message_producer is shared_windows.VISER_PRODUCER


def test_caught_up_viewers_share_encodings_and_receive_the_same_stream(served):
    server, engine = served.viewer.server, served.engine
    with contextlib.ExitStack() as stack:
        viewers = [Client(stack.enter_context(viewer_socket(served))) for _ in range(3)]
        read_until(viewers, lambda v: v.saw(REPLAY_DONE), "each viewer has its replay")
        marker = server.gui.add_markdown(OPEN)
        try:
            read_until(viewers, lambda v: v.saw(OPEN), "each viewer has the marker")
            marker.content = START
            read_until(viewers, lambda v: v.saw(START), "each viewer is caught up")
            before, deadline, step = shared_windows.stats(server), time.monotonic() + TIMEOUT, 0
            # step by step, each step's windows read by every viewer before the next: none falls
            # behind, so none has a message superseded before it was sent (viser's buffer culls
            # those) and all three must receive exactly the same messages
            while shared_windows.stats(server).hits == before.hits or step < 3:
                assert time.monotonic() < deadline, f"no window was shared: {shared_windows.stats(server)}"
                engine.call("step")
                served.viewer.refresh()
                text = f"shared-windows: step {step};"  # the ';': step 1 is not read in step 10
                marker.content = text
                read_until(viewers, lambda v, t=text: v.saw(t), f"every viewer has step {step}")
                step += 1
            marker.content = END
            read_until(viewers, lambda v: v.saw(END), "every viewer has the end marker")
        finally:
            marker.remove()
    after = shared_windows.stats(server)
    assert after.encodings > before.encodings and after.hits > before.hits, (before, after)
    streams = [between(v.messages, START, END) for v in viewers]
    assert streams[0], "the compared period holds messages"
    assert any(binary(m) for m in streams[0]), "and binary buffers"
    assert streams[1] == streams[0] and streams[2] == streams[0]
    assert all(REPLAY_DONE not in repr(s) for s in streams)  # a replay's end marker is not broadcast


def test_a_late_joiner_gets_its_whole_replay_while_the_run_plays(served):
    server, engine = served.viewer.server, served.engine
    engine.call("start")
    try:
        with viewer_socket(served) as first, viewer_socket(served) as second:
            early = [Client(first), Client(second)]
            read_until(early, lambda v: v.saw(REPLAY_DONE), "the first viewers have their replays")
            hits = shared_windows.stats(server).hits
            shared = "the playing run's windows are shared"
            until(lambda: shared_windows.stats(server).hits > hits, shared, TIMEOUT)
            with viewer_socket(served) as third:
                late = Client(third)
                read_until([late], lambda v: v.saw(REPLAY_DONE), "the late viewer has its replay")
                end = next(i for i, w in enumerate(late.windows) if REPLAY_DONE in repr(w))
                assert late.windows[end][-1]["type"] == REPLAY_DONE  # it ends the replay's last window
                replay = [m for w in late.windows[: end + 1] for m in w]
                assert sum(m["type"] == REPLAY_DONE for m in replay) == 1
                assert any(binary(m) for m in replay), "the replay holds the current scene"
                n = len(late.windows)
                read_until([late], lambda v: len(v.windows) > n, "live windows follow the replay")
                assert REPLAY_DONE not in repr(late.windows[end + 1 :])
    finally:
        engine.call("pause")


Frames = dict[str, list[bytes]]  # a producer's path → the first frame each connection received


async def _first_frames(messages: list[Message], client_id: int) -> tuple[list[Message], Frames]:
    """The first window (the buffer's messages) and its bytes, as sent by viser's producer (one
    connection) and by the shared one (two connections), all three on one real buffer holding
    ``messages``, over a real websocket server."""
    buffer = AsyncMessageBuffer(
        asyncio.get_running_loop(), persistent_messages=True, max_window_size=len(messages) + 1
    )
    for message in messages:
        buffer.push(message)
    window = list(buffer.message_from_id.values())  # in order: what a first window takes
    producers = {"/viser": shared_windows.VISER_PRODUCER, "/shared": _infra._message_producer}

    async def handler(connection: websockets.asyncio.server.ServerConnection) -> None:
        assert connection.request is not None
        await producers[connection.request.path](connection, buffer, client_id)

    frames: Frames = {path: [] for path in producers}
    async with websockets.asyncio.server.serve(handler, "127.0.0.1", 0, max_size=None) as ws_server:
        port = ws_server.sockets[0].getsockname()[1]
        for path in ("/viser", "/shared", "/shared"):
            url = f"ws://127.0.0.1:{port}{path}"
            async with websockets.asyncio.client.connect(url, max_size=None) as ws:
                frame = await asyncio.wait_for(ws.recv(), TIMEOUT)
                assert isinstance(frame, bytes)
                frames[path].append(frame)
        buffer.set_done()  # the producers wait for more messages: ends them, as a server's stop does
    return window, frames


def test_a_shared_window_has_the_bytes_viser_would_send(served):
    websock = served.viewer.server._websock_server
    with websock._broadcast_buffer.buffer_lock:  # the demo's whole scene, copied: a create message
        # holds its widget's props, which the demo's view changes in place as it refreshes
        messages = copy.deepcopy(list(websock._broadcast_buffer.message_from_id.values()))
    client_id = -1  # no message excludes it: the window is every message, in order
    window, frames = asyncio.run(_first_frames(messages, client_id))
    (viser_frame,), (shared_frame, shared_again) = frames["/viser"], frames["/shared"]
    assert shared_again == shared_frame  # the second connection was sent the first's encoding
    zstd = zstandard.ZstdCompressor(level=1)
    for frame in (viser_frame, shared_frame):
        timestamp = decode(frame)[1]
        assert shared_windows.encode_window(window, timestamp, zstd) == frame
    assert decode(viser_frame)[0] == decode(shared_frame)[0]
    assert any(binary(m) for m in decode(viser_frame)[0]), "binary buffers"
