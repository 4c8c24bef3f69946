"""``dvs serve``: one process — the engine thread, the viser view and the REST API on uvicorn.

    dvs serve [--scenario paper-fig2-saddle] [--host 127.0.0.1] [--viser-port 8080] [--api-port 8000]
              [--rate HZ] [--view-hz HZ] [--scene-hz HZ] [--play] [--token TOKEN] [--set KEY=VALUE ...]
              [--data DIR|none] [--quota MB] [--max-age DAYS] [--max-stored N] [--workers N]
              [--own-runs N] [--own-idle MINUTES]

Both servers bind --host (loopback by default) and answer only requests that name this server in
Host and, for changes and the viewer's websocket, in Origin (app.security).  For a bind beyond
loopback, --token (or the DVS_TOKEN environment variable) makes every REST request carry
``Authorization: Bearer TOKEN``, and only the views opened with the presenter's link
(``http://HOST:PORT/?key=TOKEN``, printed at start) drive the run: every other view watches it
read-only, controls disabled (app.presenter).  A watching student may take an own run instead,
a copy of the presenter's setting that their page drives alone: --own-runs of them at once (0: none),
each ended after --own-idle minutes unseen (app.sandbox).

Scripted runs (POST /runs, POST /runs/batch) are kept in --data DIR (runs.sqlite and runs/<id>/), so
that their results outlive the server; --workers of them step at once, the others wait queued (and
resume after a restart).  Retention is stated, never silent: past --quota MB of store a new run is
refused (507) until some are deleted; with --max-age DAYS the runs that ended longer ago are removed,
each removal printed.  `dvs runs list|show|export` reads the same folder.  Comparisons (POST
/comparisons, the Lessons tab's) are kept beside them in DIR/comparisons, under the same quota (each
store its own) and age.

Ctrl-C or SIGTERM stops the loop, the servers and any scripted runs within a few seconds (the ports
are free again), then exits 0.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from pathlib import Path

from dvs_core.cli import Parser, output_folder, port, positive
from dvs_core.scenarios import add_overrides_argument, list_scenarios, parse_assignments

from ..presenter import KEY_PARAM
from ..run_store import default_data_dir
from ..sandbox import IDLE_S, RUNS_PER_CORE
from ..security import ALLOW_ENV, LOOPBACK, TOKEN_ENV, room_hosts
from ..serve import Demo
from ..viewer import SCENE_HZ

STORED_IN_MEMORY = 20  # default --max-stored with --data none (results in memory)
QUOTA_MB = 1024.0  # default --quota with a data folder


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = Parser(
        prog="dvs serve", description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    p.add_argument(
        "--scenario", default="paper-fig2-saddle", help=f"one of {', '.join(list_scenarios())} or a YAML path"
    )
    p.add_argument("--host", default="127.0.0.1", help="bind address of both servers (default 127.0.0.1)")
    p.add_argument("--viser-port", type=port, default=8080, help="browser view (default 8080)")
    p.add_argument("--api-port", type=port, default=8000, help="REST API, docs at /docs (default 8000)")
    p.add_argument(
        "--rate", type=float, default=None, help="loop rate, Hz (default real time 1/dt; 0 = flat out)"
    )
    p.add_argument(
        "--view-hz",
        type=float,
        default=10.0,
        help="display rate of the status and the image panels, Hz (default 10)",
    )
    p.add_argument(
        "--scene-hz",
        type=float,
        default=SCENE_HZ,
        help=f"update rate of the 3-D scene while playing, Hz (default {SCENE_HZ:g})",
    )
    p.add_argument("--play", action="store_true", help="start the run on launch (default: paused at step 0)")
    p.add_argument(
        "--token",
        default=os.environ.get(TOKEN_ENV),
        help=f"REST requests must carry 'Authorization: Bearer TOKEN', and only the view opened with "
        f"?key=TOKEN drives the run, the others watch (default: ${TOKEN_ENV}, if set)",
    )
    p.add_argument(
        "--allow-host",
        dest="allow_hosts",
        action="append",
        default=[n for n in os.environ.get(ALLOW_ENV, "").split(",") if n.strip()],
        metavar="NAME",
        help="also answer requests for this host name (repeatable; e.g. a name behind a proxy; "
        f"default: ${ALLOW_ENV}, comma-separated). Beyond loopback the machine's own addresses "
        "and names are allowed already",
    )
    p.add_argument(
        "--data",
        default=str(default_data_dir()),
        metavar="DIR",
        help="folder that keeps scripted runs across restarts (default $XDG_DATA_HOME/dvs or "
        "~/.local/share/dvs); 'none': in memory only",
    )
    p.add_argument(
        "--quota",
        type=positive,
        default=None,
        metavar="MB",
        help=f"disk the run store may take; beyond, POST /runs is 507 until runs are deleted "
        f"(default {QUOTA_MB:g} MB; not with --data none)",
    )
    p.add_argument(
        "--max-age",
        type=positive,
        default=None,
        metavar="DAYS",
        help="remove scripted runs that ended more than DAYS ago (at start and at each new run; "
        "each removal is printed; default: keep them)",
    )
    p.add_argument(
        "--max-stored",
        type=int,
        default=None,
        metavar="N",
        help=f"scripted runs kept at most; beyond, POST /runs is 409 until some are deleted "
        f"(default: no count with --data, {STORED_IN_MEMORY} with --data none)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=2,
        metavar="N",
        help="scripted runs (and comparison variants) that step at once; the others wait queued (default 2)",
    )
    p.add_argument(
        "--own-runs",
        type=int,
        default=None,
        metavar="N",
        help=f"with --token: own runs that watching students may take at once (default {RUNS_PER_CORE} "
        "per core beyond the first; 0: none)",
    )
    p.add_argument(
        "--own-idle",
        type=positive,
        default=IDLE_S / 60,
        metavar="MINUTES",
        help=f"an own run whose page has been hidden or closed this long is ended (default {IDLE_S / 60:g})",
    )
    add_overrides_argument(
        p, "scenario override for every scenario of the session, e.g. --set camera.width=320"
    )
    return p.parse_args(argv)


def _print_banner(demo: Demo, host: str, token: str | None) -> None:
    """The URLs (for the class too, when bound beyond loopback) and a warning for an open server."""
    view_port, api_port = demo.viewer_url.rsplit(":", 1)[1], demo.api_url.rsplit(":", 1)[1]
    print(f"dvs serve: view  {demo.viewer_url}", flush=True)
    print(f"dvs serve: REST  {demo.api_url}  (OpenAPI docs: {demo.api_url}/docs)", flush=True)
    _print_retention(demo)
    if token:
        print(
            f"dvs serve: presenter: {demo.viewer_url}/?{KEY_PARAM}={token}  (drives the run; every other "
            "view watches read-only)",
            flush=True,
        )
        if demo.seats is not None:
            print(
                f"dvs serve: own runs: a watcher may take one ({demo.seats.max_runs} at once, ended "
                f"{demo.seats.idle_s / 60:g} min after its page is hidden or closed)",
                flush=True,
            )
    if host.strip("[]") in LOOPBACK:
        return
    for name in room_hosts(host):
        shown = f"[{name}]" if ":" in name else name
        print(f"dvs serve: for the class: http://{shown}:{view_port}  (REST http://{shown}:{api_port})")
    if not token:
        print(
            f"dvs serve: warning: served beyond loopback without a token (--token or ${TOKEN_ENV}): "
            "anyone who reaches this machine can drive the run",
            flush=True,
        )


def _print_retention(demo: Demo) -> None:
    """Where scripted runs are kept and for how long: the retention is stated, never silent."""
    runs = demo.runs
    if runs.store is None:
        print(
            f"dvs serve: scripted runs and comparisons in memory only (at most {runs.max_stored} and "
            f"{demo.comparisons.max_stored}; --data DIR keeps them)"
        )
        return
    days = None if runs.max_age_s is None else runs.max_age_s / 86400
    age = "kept until deleted" if days is None else f"removed {days:g} days after they end"
    assert runs.quota_bytes is not None  # main gives a store its quota
    used = runs.store.used_bytes()
    print(
        f"dvs serve: scripted runs in {runs.store.folder} ({used / 1e6:.1f} of {runs.quota_bytes / 1e6:g} MB "
        f"quota, {age}, {runs.max_active} at once); comparisons in {runs.store.folder / 'comparisons'}",
        flush=True,
    )


def main(argv: list[str] | None = None) -> int:
    args = parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        overrides = parse_assignments(args.overrides)
        data = None if args.data.lower() == "none" else output_folder(Path(args.data).expanduser())
        if data is None and args.quota is not None:
            raise ValueError("--quota needs a data folder (not --data none)")
        quota_mb = QUOTA_MB if args.quota is None else args.quota
        max_stored = STORED_IN_MEMORY if data is None and args.max_stored is None else args.max_stored
        demo = Demo(
            args.scenario,
            host=args.host,
            viser_port=args.viser_port,
            api_port=args.api_port,
            rate=args.rate,
            overrides=overrides,
            token=args.token,
            view_hz=args.view_hz,
            scene_hz=args.scene_hz,
            allow_hosts=tuple(args.allow_hosts),
            data_dir=data,
            max_stored=max_stored,
            max_runs=args.workers,
            quota_bytes=None if data is None else int(quota_mb * 1e6),
            max_age_s=None if args.max_age is None else args.max_age * 86400,
            own_runs=args.own_runs,
            own_idle_s=args.own_idle * 60,
        )
    except (ValueError, OSError) as exc:
        print(f"dvs serve: {exc}", file=sys.stderr)
        return 2
    if demo.runs.store is not None and demo.runs.store.notice:
        print(f"dvs serve: warning: {demo.runs.store.notice}", file=sys.stderr, flush=True)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        demo.start(play=args.play)
        _print_banner(demo, args.host, args.token)
        print("dvs serve: Ctrl-C to stop", flush=True)
        stop.wait()
    except RuntimeError as exc:
        print(f"dvs serve: {exc}", file=sys.stderr)
        return 2
    finally:
        demo.close()
    print("dvs serve: stopped", flush=True)
    return 0
