"""``dvs bench viewers``: what the server pays per viewer — the presenter's loop rate with 0, 1, 10 and
N viewers, side by side.

    dvs bench viewers [--n 30] [--seconds 8] [--rounds 2] [--scenario paper-fig2-saddle]
                      [--view-hz 10] [--scene-hz 1] [--set K=V ...]

A viewer here is a real websocket client of viser's — its subprotocol, its camera message first as a
browser sends, then every message the server sends read off the socket — that draws nothing: what
the browsers of a class, on machines of their own, cost the lecturer's server.  The clients run in a
child process (their reading is not the server's work), all in one asyncio loop.  For each count of
viewers, each round connects them, resets and starts the live run flat out (no step budget, no
convergence), warms up for 2 s and counts the steps for ``--seconds``; then one more client joins
while the run plays, as a late student or a page refresh does, and the time until it holds the whole
current state (viser's replay, ended by its ReplayDoneMessage) is taken.

Reported per count (medians over rounds): the loop rate and its ratio to 0 viewers in the same round,
the bytes per second each viewer receives, the server's resident memory (in the first round: it only
grows) and its growth per viewer beyond the first (the first makes the server build the scene's
messages, which the others share), the server's cores (all its threads) and the clients', and the
late join (ms, kB).
Goal: at least 85 % of the 0-viewer loop rate with 30 viewers.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing
import os
import sys
import time
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any

import msgspec
import numpy as np
import psutil
import viser
import websockets.asyncio.client as wsc
import zstandard
from websockets.typing import Subprotocol

from dvs_core.scenarios import add_overrides_argument, parse_assignments

from .loop_rate import measured_demo
from .serve import Demo
from .viewer import SCENE_HZ

WARMUP_S = 2.0
GOAL = 0.85  # of the 0-viewer loop rate, with --n viewers
CAMERA = {  # a browser's first message: viser counts a client as connected once it has sent it
    "wxyz": (1.0, 0.0, 0.0, 0.0),
    "position": (0.0, 0.0, -1.0),
    "fov": 1.0,
    "near": 0.01,
    "far": 100.0,
    "image_height": 800,
    "image_width": 1280,
    "look_at": (0.0, 0.0, 0.0),
    "up_direction": (0.0, -1.0, 0.0),
}
REPLAY_DONE = b"ReplayDoneMessage"  # the type name viser puts at the end of a joining client's replay


# ------------------------------------------------------------------------ the clients (child process)
class _Clients:
    """N viewer connections in one asyncio loop; each reads every message and counts its bytes."""

    def __init__(self) -> None:
        self.sockets: list[Any] = []
        self.tasks: list[asyncio.Task[None]] = []
        self.bytes = 0

    @staticmethod
    async def _open(url: str, cookie: str | None = None) -> Any:
        protocol = Subprotocol(f"viser-v{viser.__version__}")  # viser refuses another version's client
        headers = {} if cookie is None else {"Cookie": cookie}
        ws = await wsc.connect(
            url, subprotocols=[protocol], max_size=None, compression=None, additional_headers=headers
        )
        await ws.send(msgspec.msgpack.encode({"type": "ViewerCameraMessage", **CAMERA}))
        return ws

    async def _read(self, ws: Any) -> None:
        async for message in ws:
            self.bytes += len(message)

    async def connect(self, url: str, n: int) -> None:
        self.sockets = list(await asyncio.gather(*(self._open(url) for _ in range(n))))
        self.tasks = [asyncio.create_task(self._read(ws)) for ws in self.sockets]

    async def add(self, url: str, cookie: str) -> int:
        """One more client with a Cookie header (a page with its seat); its index."""
        ws = await self._open(url, cookie)
        self.sockets.append(ws)
        self.tasks.append(asyncio.create_task(self._read(ws)))
        return len(self.sockets) - 1

    async def press(self, index: int, uuid: str, value: Any) -> None:
        """Client ``index`` sets widget ``uuid`` to ``value``, as its page's click does."""
        message = {"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": value}}
        await self.sockets[index].send(msgspec.msgpack.encode(message))

    async def close(self) -> None:
        await asyncio.gather(*(ws.close() for ws in self.sockets), return_exceptions=True)
        await asyncio.gather(*self.tasks, return_exceptions=True)
        self.sockets, self.tasks = [], []

    async def join(self, url: str) -> tuple[float, int]:
        """One more client: seconds from connecting until its replay of the current state is whole,
        and the bytes of that replay."""
        t0 = time.perf_counter()
        ws = await self._open(url)
        unzip, size = zstandard.ZstdDecompressor(), 0
        try:
            async for message in ws:
                size += len(message)
                inner, packed = (int.from_bytes(message[i : i + 8], "little") for i in (0, 8))
                if REPLAY_DONE in unzip.decompress(message[16 : 16 + packed], max_output_size=inner):
                    return time.perf_counter() - t0, size
            raise RuntimeError("the server closed a joining viewer before its replay was whole")
        finally:
            await ws.close()


def _serve_clients(pipe: Connection) -> None:
    """The child process: run the parent's commands (connect N, read the bytes so far, join, close)."""

    async def main() -> None:
        clients = _Clients()
        loop = asyncio.get_running_loop()
        while True:
            command, *args = await loop.run_in_executor(None, pipe.recv)
            if command == "connect":
                await clients.connect(*args)
                pipe.send(len(clients.sockets))
            elif command == "add":
                pipe.send(await clients.add(*args))
            elif command == "press":
                await clients.press(*args)
                pipe.send(0)
            elif command == "read":
                pipe.send(clients.bytes)
            elif command == "join":
                pipe.send(await clients.join(*args))
            elif command == "close":
                await clients.close()
                pipe.send(0)
            else:
                await clients.close()
                return

    asyncio.run(main())


class ClientProcess:
    """The viewers' child process, driven over a pipe."""

    def __init__(self) -> None:
        context = multiprocessing.get_context("spawn")  # no copy of the server's threads
        self._pipe, child = context.Pipe()
        self.process = context.Process(target=_serve_clients, args=(child,), daemon=True)
        self.process.start()
        self.cpu = psutil.Process(self.process.pid)

    def ask(self, *command: Any) -> Any:
        self._pipe.send(command)
        if not self._pipe.poll(120):
            raise RuntimeError(f"the viewer clients did not answer {command[0]!r}")
        return self._pipe.recv()

    def cpu_s(self) -> float:
        times = self.cpu.cpu_times()
        return times.user + times.system

    def close(self) -> None:
        if self.process.is_alive():
            self._pipe.send(("quit",))
            self.process.join(10)
        if self.process.is_alive():
            self.process.kill()


# ------------------------------------------------------------------------------ the server (this one)
def _wait_clients(demo: Demo, n: int, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while len(demo.viewer.server.get_clients()) != n:
        if time.monotonic() > deadline:
            raise RuntimeError(f"{n} viewers did not connect ({len(demo.viewer.server.get_clients())} did)")
        time.sleep(0.05)


def _round(demo: Demo, clients: ClientProcess, n: int, seconds: float) -> dict[str, float]:
    """One round with ``n`` viewers: loop rate, bytes per viewer, memory, cores, a late join."""
    me, eng = psutil.Process(), demo.engine
    url = demo.viewer_url.replace("http", "ws", 1)
    if n:
        clients.ask("connect", url, n)
    _wait_clients(demo, n)
    eng.call("reset")
    eng.call("start")
    time.sleep(WARMUP_S)
    s0, t0, c0, k0 = eng.snapshot, time.perf_counter(), time.process_time(), clients.cpu_s()
    b0 = clients.ask("read")
    time.sleep(seconds)
    s1, t1, c1, k1 = eng.snapshot, time.perf_counter(), time.process_time(), clients.cpu_s()
    b1 = clients.ask("read")
    rss = me.memory_info().rss
    # a late join needs others before it: the first viewer's scene comes after its replay
    join_s, join_bytes = clients.ask("join", url) if n else (float("nan"), 0)
    eng.call("pause")
    clients.ask("close")
    _wait_clients(demo, 0)
    steps = s1.k - s0.k
    if not s1.playing or steps < 2:
        raise RuntimeError(f"the run stopped during a round (try fewer --seconds): {s1.phase}: {s1.reason}")
    wall = t1 - t0
    return {
        "steps_per_s": steps / wall,
        "kB_per_s_per_viewer": (b1 - b0) / wall / n / 1e3 if n else 0.0,
        "server_rss_MB": rss / 1e6,
        "server_cores": (c1 - c0) / wall,
        "client_cores": (k1 - k0) / wall,
        "join_ms": 1e3 * join_s,
        "join_kB": join_bytes / 1e3,
    }


Figures = dict[int, dict[str, float]]  # count of viewers → its figures


Rows = dict[int, list[dict[str, float]]]  # count → each round's figures
Round = Callable[[Demo, ClientProcess, int, float], dict[str, float]]  # one count in one round


def interleaved(demo: Demo, one: Round, counts: tuple[int, ...], *, seconds: float, rounds: int) -> Figures:
    """``one`` for every count in each round (the counts of a round share the machine's speed of
    the moment); the median of each figure per count, with ``vs_0`` the median of each round's
    steps/s ratio to that round's first count (0) — the machine's speed drifts between rounds —
    and ``server_rss_MB`` the first round's (memory only grows).  Shared by app.own_runs_bench."""
    rows: Rows = {n: [] for n in counts}
    clients = ClientProcess()
    try:
        for _ in range(rounds):
            for n in counts:
                rows[n].append(one(demo, clients, n, seconds))
    finally:
        clients.close()
    out = {n: {key: float(np.median([r[key] for r in v])) for key in v[0]} for n, v in rows.items()}
    for n, r in out.items():
        ratios = [a["steps_per_s"] / b["steps_per_s"] for a, b in zip(rows[n], rows[counts[0]], strict=True)]
        r["vs_0"] = float(np.median(ratios))
        r["server_rss_MB"] = rows[n][0]["server_rss_MB"]
    return out


def measure(demo: Demo, counts: tuple[int, ...], *, seconds: float, rounds: int) -> Figures:
    """Median figures per count of viewers, rounds interleaved (:func:`interleaved`)."""
    out = interleaved(demo, _round, counts, seconds=seconds, rounds=rounds)
    for n, r in out.items():
        # the first viewer makes the server build the scene's messages, which every later one shares
        r["rss_MB_per_viewer"] = (
            (r["server_rss_MB"] - out[1]["server_rss_MB"]) / (n - 1) if n > 1 else float("nan")
        )
    return out


COLUMNS = (  # the table's columns: header, figure, format
    ("steps/s", "steps_per_s", ".1f"),
    ("× 0 viewers", "vs_0", ".2f"),
    ("kB/s per viewer", "kB_per_s_per_viewer", ".1f"),
    ("server RSS MB", "server_rss_MB", ".0f"),
    ("MB per viewer", "rss_MB_per_viewer", ".2f"),
    ("server cores", "server_cores", ".2f"),
    ("client cores", "client_cores", ".2f"),
    ("late join ms", "join_ms", ".0f"),
    ("join kB", "join_kB", ".0f"),
)


def count_in(lo: int, hi: int) -> Callable[[str], int]:
    """An argparse type: an integer in [lo, hi]."""

    def count(text: str) -> int:
        n = int(text)
        if not lo <= n <= hi:
            raise argparse.ArgumentTypeError(f"must be {lo}-{hi}, got {n}")
        return n

    return count


def add_round_options(p: argparse.ArgumentParser, what: str, largest: int, most: int) -> None:
    """The options of a bench of the served demonstrator by counts of ``what`` (viewers, own runs):
    the largest count, the seconds and rounds, the live scenario and its view's rates, overrides."""
    from dvs_core.cli import positive

    p.add_argument(
        "--n",
        type=count_in(1, most),
        default=largest,
        help=f"the largest count of {what} (default {largest})",
    )
    p.add_argument("--seconds", type=positive, default=8.0, help="counted seconds per round (default 8)")
    p.add_argument(
        "--rounds", type=count_in(1, 200), default=2, help="rounds, each visiting every count (default 2)"
    )
    p.add_argument("--scenario", default="paper-fig2-saddle", help="the live run (default paper-fig2-saddle)")
    p.add_argument("--view-hz", type=positive, default=10.0, help="status and image panels, Hz (default 10)")
    p.add_argument("--scene-hz", type=positive, default=SCENE_HZ, help=f"3-D scene Hz (default {SCENE_HZ:g})")
    add_overrides_argument(p)


def main(argv: list[str] | None = None) -> int:
    from dvs_core.bench import machine_line, table
    from dvs_core.cli import Parser

    p = Parser(prog="dvs bench viewers", description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    add_round_options(p, "viewers", 30, 200)
    args = p.parse_args(argv)
    counts = tuple(sorted({0, *(c for c in (1, 10) if c < args.n), args.n}))
    try:
        demo = measured_demo(args.scenario, parse_assignments(args.overrides), args.view_hz, args.scene_hz)
    except ValueError as exc:
        print(f"dvs bench viewers: {exc}", file=sys.stderr)
        return 2
    try:
        demo.start(play=False)
        result = measure(demo, counts, seconds=args.seconds, rounds=args.rounds)
    except RuntimeError as exc:  # the run ended inside a round, or the clients did not connect
        print(f"dvs bench viewers: {exc}", file=sys.stderr)
        return 1
    finally:
        demo.close()
    top = result[args.n]["vs_0"]
    print(
        f"{args.scenario}, engine flat out, panels {args.view_hz:g} Hz, 3-D scene {args.scene_hz:g} Hz, "
        f"viewers read every message and draw nothing; medians of {args.rounds} rounds; "
        f"load {os.getloadavg()[0]:.1f}"
    )
    print(machine_line())
    print(table(result, "viewers", COLUMNS))
    verdict = "met" if top >= GOAL else "NOT met"
    print(f"goal: {args.n} viewers keep ≥ {GOAL:.0%} of the 0-viewer loop rate: {top:.1%}, {verdict}")
    print(json.dumps({str(n): {k: round(v, 3) for k, v in r.items()} for n, r in result.items()}, indent=2))
    return 0
