"""``dvs bench own-runs``: how many students' own runs the machine holds — the presenter's loop rate
and the own runs' rates with 0, 1, N/2 and N own runs playing, side by side.

    dvs bench own-runs [--n 8] [--seconds 8] [--rounds 2] [--scenario paper-fig2-saddle]
                       [--view-hz 10] [--scene-hz 1] [--set K=V ...]

Each own run is taken as a student's page takes it (app.sandbox): a real viewer websocket with its
seat cookie (in a child process, as in app.viewers_bench) presses "My own run", then the own run's
Start, and reads every message its page is sent.  The presenter's run and the own runs all go flat
out: the worst case, a class in which every run plays at once.  Each round visits every count: it
resets and starts the presenter's run, takes the own runs, warms up for 2 s and counts the steps
for ``--seconds``, then the pages leave their runs.

Reported per count (medians over rounds): the presenter's steps/s and its ratio to 0 own runs in
the same round; the own runs' steps/s — median, lowest and highest (how fair the share is) — and
their simulated seconds per real second; the server's resident memory (in the first round) and its
growth per own run; the bytes per second each own run's page receives.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any

import httpx
import numpy as np
import psutil

from dvs_core.scenarios import parse_assignments

from .loop_rate import measured_demo
from .sandbox import LEAVE, OFFER, OwnRun
from .serve import Demo
from .viewers_bench import WARMUP_S, ClientProcess, Figures, add_round_options, interleaved

TOKEN = "own-runs-bench"  # own runs are offered to watchers, and there are watchers only with a key


def _until(condition: Any, what: str, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise RuntimeError(f"not within {timeout:g} s: {what}")
        time.sleep(0.02)


def _take(demo: Demo, clients: ClientProcess, url: str) -> tuple[int, OwnRun]:
    """One more student's page takes an own run and starts it: (its client index, the run)."""
    seats = demo.seats
    assert seats is not None
    page = httpx.get(demo.viewer_url + "/", timeout=30)
    cookie = f"{demo.roles.seat_cookie}={page.cookies[demo.roles.seat_cookie]}"
    known = set(demo.viewer.server.get_clients())
    index = clients.ask("add", url, cookie)
    _until(lambda: set(demo.viewer.server.get_clients()) - known, "the page connects")
    (client_id,) = set(demo.viewer.server.get_clients()) - known
    _until(lambda: seats.offer(client_id) is not None, "the page is offered an own run")
    offer = seats.offer(client_id)
    assert offer is not None
    clients.ask("press", index, offer._impl.uuid, OFFER)

    def shown() -> OwnRun | None:
        run = seats.run_of(client_id)
        return run if run is not None and run.view is not None else None

    _until(lambda: shown() is not None, "the own run is shown")
    run = shown()
    assert run is not None and run.view is not None
    clients.ask("press", index, run.view.controls.run._impl.uuid, "Start")
    _until(lambda: run.engine.snapshot.playing, "the own run plays")
    return index, run


def _round(demo: Demo, clients: ClientProcess, n: int, seconds: float) -> dict[str, float]:
    """One round with ``n`` own runs playing beside the presenter's."""
    me, eng, seats = psutil.Process(), demo.engine, demo.seats
    assert seats is not None
    url = demo.viewer_url.replace("http", "ws", 1)
    eng.call("reset")
    eng.call("start")
    taken = [_take(demo, clients, url) for _ in range(n)]
    time.sleep(WARMUP_S)
    runs = [run for _, run in taken]
    s0, k0, t0, b0 = (
        eng.snapshot,
        [r.engine.snapshot.k for r in runs],
        time.perf_counter(),
        clients.ask("read"),
    )
    time.sleep(seconds)
    s1, k1, t1, b1 = (
        eng.snapshot,
        [r.engine.snapshot.k for r in runs],
        time.perf_counter(),
        clients.ask("read"),
    )
    rss = me.memory_info().rss
    stopped = [r.engine.snapshot for r in runs if not r.engine.snapshot.playing]
    for index, run in taken:
        assert run.leave is not None
        clients.ask("press", index, run.leave._impl.uuid, LEAVE)
    _until(lambda: seats.counts()["open"] == 0, "the own runs end")
    eng.call("pause")
    clients.ask("close")
    _until(lambda: not demo.viewer.server.get_clients(), "the pages close")
    if not s1.playing or stopped:
        snap = stopped[0] if stopped else s1
        raise RuntimeError(f"a run stopped during a round (try fewer --seconds): {snap.phase}: {snap.reason}")
    wall = t1 - t0
    own = np.array([(b - a) / wall for a, b in zip(k0, k1, strict=True)]) if n else np.full(1, np.nan)
    return {
        "steps_per_s": (s1.k - s0.k) / wall,
        "own_median": float(np.median(own)),
        "own_lowest": float(own.min()),
        "own_highest": float(own.max()),
        "own_real_time": float(np.median(own)) * eng.snapshot.scenario.dt,
        "server_rss_MB": rss / 1e6,
        "kB_per_s_per_page": (b1 - b0) / wall / n / 1e3 if n else 0.0,
    }


def measure(demo: Demo, counts: tuple[int, ...], *, seconds: float, rounds: int) -> Figures:
    """Median figures per count of own runs, rounds interleaved (app.viewers_bench.interleaved)."""
    out = interleaved(demo, _round, counts, seconds=seconds, rounds=rounds)
    for n, r in out.items():
        r["rss_MB_per_own_run"] = (r["server_rss_MB"] - out[0]["server_rss_MB"]) / n if n else float("nan")
    return out


COLUMNS = (  # the table's columns: header, figure, format
    ("presenter steps/s", "steps_per_s", ".1f"),
    ("× 0 own runs", "vs_0", ".2f"),
    ("own run steps/s (median)", "own_median", ".1f"),
    ("lowest", "own_lowest", ".1f"),
    ("highest", "own_highest", ".1f"),
    ("own run × real time", "own_real_time", ".2f"),
    ("server RSS MB", "server_rss_MB", ".0f"),
    ("MB per own run", "rss_MB_per_own_run", ".0f"),
    ("kB/s per page", "kB_per_s_per_page", ".0f"),
)


def main(argv: list[str] | None = None) -> int:
    from dvs_core.bench import machine_line, table
    from dvs_core.cli import Parser

    p = Parser(prog="dvs bench own-runs", description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    add_round_options(p, "own runs", 8, 64)
    args = p.parse_args(argv)
    counts = tuple(sorted({0, 1, max(1, args.n // 2), args.n}))
    try:
        demo = measured_demo(
            args.scenario,
            parse_assignments(args.overrides),
            args.view_hz,
            args.scene_hz,
            token=TOKEN,
            own_runs=args.n,
        )
    except ValueError as exc:
        print(f"dvs bench own-runs: {exc}", file=sys.stderr)
        return 2
    try:
        demo.start(play=False)
        result = measure(demo, counts, seconds=args.seconds, rounds=args.rounds)
    except RuntimeError as exc:  # a run ended inside a round, or a page did not get its own run
        print(f"dvs bench own-runs: {exc}", file=sys.stderr)
        return 1
    finally:
        demo.close()
    assert demo.seats is not None
    print(
        f"{args.scenario}, the presenter's run and every own run flat out, panels {args.view_hz:g} Hz, "
        f"3-D scene {args.scene_hz:g} Hz, own runs on {demo.seats.share.slots} shared core(s); "
        f"medians of {args.rounds} rounds; load {os.getloadavg()[0]:.1f}"
    )
    print(machine_line())
    print(table(result, "own runs", COLUMNS))
    print(json.dumps({str(n): {k: round(v, 3) for k, v in r.items()} for n, r in result.items()}, indent=2))
    return 0
