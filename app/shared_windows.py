"""One encoding per broadcast message window, shared by every viewer that is sent that window.

viser (1.1) sends each connection its own copy of the broadcast stream: per connection, a producer
(``viser.infra._infra._message_producer``) takes windows of messages from the server's broadcast
buffer (``AsyncMessageBuffer.window_generator``) and encodes each one — msgpack of every message,
zstd of that, the numpy buffers appended — before sending it.  Viewers that are caught up take the
same windows (a tick of the view is one atomic window, app.viewer), so with N of them the same
window is encoded N times, under the GIL the engine's loop also needs.

:func:`install` replaces that producer, which viser's connection handler looks up in its module at
each connection, by :func:`_shared_producer`.  viser has no hook between taking a window and
encoding it, hence a copy: it mirrors viser's ``_message_producer`` (same window generator, same
``buffer.done`` loop, same ``websocket.send`` of one bytes object per window, same deterministic
close of the generator in ``finally``, errors left to propagate as there) and differs only in where
the bytes of a window come from: a small LRU cache per event loop (:class:`WindowCache`), keyed by the
identities of the window's messages.  The first producer to send a window encodes it with
:func:`encode_window`, viser's encoding of a window copied out of ``_message_producer``; later
producers sent the same messages in the same order reuse those bytes.  Windows that differ — a
late joiner's replay, ending with its ReplayDoneMessage, a window cut at another moment, one
without a message that excludes its client — have other keys and are encoded for themselves.  A
connection's own buffer (``persistent_messages`` false: ``client.gui``, ``client.scene``) goes to
viser's producer unchanged: its windows are that client's alone.

What a shared window carries is that of its first encoding, at most MAX_AGE_S old (an older one
is encoded again), where viser's would be that of the moment each producer took it:

- ``timestampSec``.  viser's client uses it to estimate its clock offset (the smallest difference
  seen, which an earlier stamp only raises), to pace the windows it applies and to see that it runs
  behind: a viewer sent a window later is told how late it is.
- a handle's props (a widget's, a scene node's).  viser's create messages hold their handle's
  props, which each assignment changes in place and follows with an update message pushed after
  it; a viewer sent the older encoding gets that update next, so it ends with the same state.
  (viser's own producers, encoding one window at different moments, already send different props
  to different viewers.)

Thread safety: viser runs every producer of a server as a task of that server's one asyncio loop,
in one thread, so a cache (and its zstd compressor, which is not thread-safe) is used by one
thread at a time and needs no lock.  Several servers in one process (the tests) have loops of
their own, hence one cache per loop; a producer checks that it runs in its buffer's loop and in the
thread that loop's cache was made in, and raises otherwise.

:func:`install` leaves viser's producer in place, with one warning, if viser's internals are not
those read here (the producer's signature and source, the window generator's, the encoding
helpers'): a viser that changed them must be re-read, not patched blind, and the sharing is only a
saving — every viewer is served as viser serves it, at viser's cost.
"""

from __future__ import annotations

import asyncio
import dataclasses
import hashlib
import inspect
import threading
import time
import warnings
import weakref
from collections import OrderedDict
from collections.abc import Sequence
from typing import Any, NamedTuple

import msgspec.msgpack
import viser
import zstandard
from viser.infra import _infra
from viser.infra._async_message_buffer import AsyncMessageBuffer
from viser.infra._messages import Message
from websockets.asyncio.server import ServerConnection

MAX_WINDOWS = 64  # windows kept per loop: caught-up viewers take the newest few
MAX_BYTES = 32 * 2**20  # and at most this many bytes of them (a replay's windows hold the meshes)
# a window encoded longer ago is encoded again (see the module's docstring): well above the time the
# loop takes to send one window to every viewer, even with the engine's threads taking the GIL
MAX_AGE_S = 1.0

# What this module was written against (viser 1.1.1): a change to any of these needs a new reading.
SIGNATURES: dict[str, tuple[Any, str]] = {
    "_message_producer": (
        _infra._message_producer,
        "(websocket: 'ServerConnection', buffer: 'AsyncMessageBuffer', client_id: 'int', "
        "backlog_done_message: 'Message | None' = None) -> 'None'",
    ),
    "_append_aligned_buffers": (
        _infra._append_aligned_buffers,
        "(parts: 'list[bytes | memoryview]', binary_buffers: 'list[memoryview]', "
        "current_offset: 'int') -> 'None'",
    ),
    "AsyncMessageBuffer.window_generator": (
        AsyncMessageBuffer.window_generator,
        "(self, client_id: 'int', backlog_done_message: 'Message | None' = None) "
        "-> 'AsyncGenerator[Sequence[Message], None]'",
    ),
    "Message.as_serializable_dict": (
        Message.as_serializable_dict,
        "(self, binary_buffers: 'Optional[List[memoryview]]' = None) -> 'Dict[str, Any]'",
    ),
}
PRODUCER_SHA256 = "8283328d06cfa014576888930c49a857a2d79892dc89f9694444895945018ea3"  # its source
BUFFER_FIELDS = ("event_loop", "persistent_messages", "done")  # AsyncMessageBuffer's, read here

VISER_PRODUCER = _infra._message_producer  # viser's own, for the connections' own buffers


def encode_window(messages: Sequence[Message], timestamp: float, zstd: zstandard.ZstdCompressor) -> bytes:
    """The bytes viser's ``_message_producer`` sends for the window ``messages`` taken at
    ``timestamp`` (its ``time.perf_counter()``): a copy of its encoding, whose layout its docstring
    gives.  ``zstd`` is a level-1 compressor; its one-shot ``compress`` keeps no state between
    windows, so one compressor serves every window of a loop."""
    binary_buffers: list[memoryview] = []
    serialized_messages = tuple(message.as_serializable_dict(binary_buffers) for message in messages)
    inner = msgspec.msgpack.encode(
        {
            "messages": serialized_messages,
            "timestampSec": timestamp,
            "binaryBufferLengths": tuple(b.nbytes for b in binary_buffers),
        }
    )
    compressed = zstd.compress(inner)
    parts: list[bytes | memoryview] = [
        len(inner).to_bytes(8, "little"),
        len(compressed).to_bytes(8, "little"),
        compressed,
    ]
    _infra._append_aligned_buffers(parts, binary_buffers, 16 + len(compressed))
    return b"".join(parts)


class WindowStats(NamedTuple):
    """Windows of a server's broadcast stream encoded, and sent from an earlier encoding."""

    encodings: int
    hits: int


@dataclasses.dataclass
class _Entry:
    # the messages themselves, not only their ids: while the entry lives no other object can take
    # one of those ids, so an equal key is the same messages
    messages: tuple[Message, ...]
    timestamp: float  # its first encoding's, which its payload carries
    payload: bytes


class WindowCache:
    """The encoded windows of one event loop's broadcast buffer, newest last, bounded by
    MAX_WINDOWS and MAX_BYTES (the newest is kept whatever its size); one encoded more than
    MAX_AGE_S ago is encoded again."""

    def __init__(self) -> None:
        self.thread = threading.get_ident()  # the loop's thread: the only one that may use it
        self._zstd = zstandard.ZstdCompressor(level=1)  # viser's level
        self._entries: OrderedDict[tuple[int, ...], _Entry] = OrderedDict()
        self._bytes = 0
        self.encodings = 0
        self.hits = 0

    def payload(self, window: Sequence[Message]) -> bytes:
        """The bytes to send for ``window``: a recent encoding of the same messages, or a new one."""
        key = tuple(map(id, window))
        now = time.perf_counter()
        entry = self._entries.pop(key, None)
        if entry is not None and now - entry.timestamp <= MAX_AGE_S:
            self.hits += 1
        else:
            if entry is not None:
                self._bytes -= len(entry.payload)
            entry = _Entry(tuple(window), now, encode_window(window, now, self._zstd))
            self.encodings += 1
            self._bytes += len(entry.payload)
        self._entries[key] = entry  # the newest last: evicted last
        while len(self._entries) > MAX_WINDOWS or (self._bytes > MAX_BYTES and len(self._entries) > 1):
            _, old = self._entries.popitem(last=False)
            self._bytes -= len(old.payload)
        return entry.payload


_caches: weakref.WeakKeyDictionary[asyncio.AbstractEventLoop, WindowCache] = weakref.WeakKeyDictionary()
_caches_lock = threading.Lock()  # producers of different servers' loops may start at once


def _cache_of(buffer: AsyncMessageBuffer) -> WindowCache:
    """The cache of the running loop, which must be ``buffer``'s and run in the cache's thread (the
    cache is used without a lock on that ground)."""
    loop = asyncio.get_running_loop()
    if loop is not buffer.event_loop:
        raise RuntimeError("a viser producer runs outside its message buffer's event loop")
    with _caches_lock:
        cache = _caches.get(loop)
        if cache is None:
            cache = _caches[loop] = WindowCache()
    if cache.thread != threading.get_ident():
        raise RuntimeError("viser's event loop runs in another thread than its window cache was made in")
    return cache


async def _shared_producer(
    websocket: ServerConnection,
    buffer: AsyncMessageBuffer,
    client_id: int,
    backlog_done_message: Message | None = None,
) -> None:
    """viser's ``_message_producer`` (same arguments, loop, sends and close), the windows of the
    broadcast buffer encoded once per loop (:class:`WindowCache`)."""
    if not buffer.persistent_messages:  # a connection's own buffer: nobody else is sent its windows
        await VISER_PRODUCER(websocket, buffer, client_id, backlog_done_message)
        return
    cache = _cache_of(buffer)
    window_generator = buffer.window_generator(client_id, backlog_done_message=backlog_done_message)
    try:
        while not buffer.done:
            try:
                outgoing = await window_generator.__anext__()
            except StopAsyncIteration:
                break
            await websocket.send(cache.payload(outgoing))
    finally:
        # as viser does: a cancellation at send leaves the generator suspended at its yield, and
        # only aclose() runs its finally (the buffer's GC cursor, the flush waiter) now
        await window_generator.aclose()


def stats(server: viser.ViserServer) -> WindowStats:
    """The counts of ``server``'s broadcast windows so far (zero before its first viewer)."""
    with _caches_lock:
        cache = _caches.get(server._websock_server._broadcast_buffer.event_loop)
    return WindowStats(0, 0) if cache is None else WindowStats(cache.encodings, cache.hits)


def _check_viser() -> None:
    """RuntimeError unless viser's internals are those this module mirrors and calls."""
    for name, (function, expected) in SIGNATURES.items():
        if str(inspect.signature(function)) != expected:
            raise RuntimeError(f"viser's {name} is not the one app.shared_windows was written for")
    try:
        source = inspect.getsource(VISER_PRODUCER).encode()
    except OSError as exc:  # installed without its sources: nothing to compare
        raise RuntimeError("the source of viser's _message_producer cannot be read") from exc
    if hashlib.sha256(source).hexdigest() != PRODUCER_SHA256:
        raise RuntimeError("viser's _message_producer changed: app.shared_windows must be re-read against it")
    fields = {f.name for f in dataclasses.fields(AsyncMessageBuffer)}
    if missing := [name for name in BUFFER_FIELDS if name not in fields]:
        raise RuntimeError(f"viser's AsyncMessageBuffer has no {', '.join(missing)}")


def install() -> bool:
    """Make viser's connections share the encodings of broadcast windows, process-wide; a second
    call does nothing.  Call before the first viewer connects (a connection keeps the producer it
    started with).  Whether the windows are shared: False, with a warning saying why, if viser's
    internals are not those this module was written against or something else replaced viser's
    producer (viser's own then serves every viewer)."""
    current = _infra._message_producer
    if current is _shared_producer:
        return True
    try:
        if current is not VISER_PRODUCER:
            raise RuntimeError("viser's _message_producer was replaced, by something other than this module")
        _check_viser()
    except RuntimeError as exc:
        warnings.warn(f"{exc}; each viewer's windows are encoded for it alone", RuntimeWarning, stacklevel=2)
        return False
    _infra._message_producer = _shared_producer
    return True
