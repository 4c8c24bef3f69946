"""``dvs runs list|show|export``: the scripted runs a ``dvs serve`` keeps, read from its data folder.

    dvs runs list   [--data DIR] [--scenario NAME] [--status S] [--since ISO-DATE] [--batch B] [--json]
    dvs runs show   ID [--data DIR]                the record, as GET /runs/{id} shows it (JSON)
    dvs runs export ID [--data DIR] [-o FILE.zip]  the archive of GET /runs/{id}/export

It reads the folder only (beside a running server too).  With no server on it, a run still marked
running was cut short, and it is shown ``interrupted``, as the next ``dvs serve`` will mark it.
"""

from __future__ import annotations

import argparse
import json
import sys
from datetime import datetime
from pathlib import Path
from typing import get_args

from dvs_core.cli import Parser

from ..run_export import export_archive
from ..run_store import StoreView, default_data_dir
from ..runs import FIGURES, RunRecord, Status, select


def _since(text: str) -> float:
    try:
        return datetime.fromisoformat(text).timestamp()
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not an ISO date (e.g. 2026-12-24 or 2026-12-24T10:00)"
        ) from None


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = Parser(prog="dvs runs", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="action", required=True, metavar="list|show|export")
    data = Parser(add_help=False)
    data.add_argument(
        "--data", type=Path, default=default_data_dir(), metavar="DIR", help="the server's --data folder"
    )
    ls = sub.add_parser("list", parents=[data], help="one line per run, oldest first")
    ls.add_argument("--scenario", default=None)
    ls.add_argument("--status", choices=get_args(Status), default=None)
    ls.add_argument("--since", type=_since, default=None, metavar="DATE", help="created at or after")
    ls.add_argument("--batch", default=None)
    ls.add_argument("--json", action="store_true", help="the records as GET /runs gives them")
    show = sub.add_parser("show", parents=[data], help="one run's record (JSON)")
    show.add_argument("id")
    export = sub.add_parser("export", parents=[data], help="one finished run's archive (zip)")
    export.add_argument("id")
    export.add_argument(
        "-o", "--out", type=Path, default=None, help="the zip to write (default ./dvs-ID.zip)"
    )
    return p.parse_args(argv)


def _line(d: dict) -> str:
    s = d["summary"] or {}
    result = (
        f"{s['final_translation_mm']:.3g} mm {s['final_rotation_deg']:.3g}° in {s['steps']} steps"
        if s
        else d["error"]
    )
    when = datetime.fromtimestamp(d["created"]).isoformat(timespec="seconds")
    return f"{d['id']:>7}  {when}  {d['scenario']:<20} {d['status']:<11} {d['batch'] or '-':>6}  {result}"


def main(argv: list[str] | None = None) -> int:
    args = parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        view = StoreView(args.data)
    except ValueError as exc:
        print(f"dvs runs: {exc}", file=sys.stderr)
        return 2
    try:
        records = {row.id: RunRecord.from_store(row) for row in view.rows()}
        if args.action == "list":
            chosen = select(
                list(records.values()),
                scenario=args.scenario,
                status=args.status,
                since=args.since,
                batch=args.batch,
            )
            described = [r.describe() for r in chosen]
            if args.json:
                print(json.dumps(described, indent=2))
            else:
                print("\n".join(_line(d) for d in described) or "no scripted runs")
            return 0
        rec = records.get(args.id)
        if rec is None:
            print(f"dvs runs: no scripted run {args.id!r} in {view.folder}", file=sys.stderr)
            return 2
        if args.action == "show":
            print(json.dumps(rec.describe(), indent=2))
            return 0
        if not rec.stored:
            print(f"dvs runs: run {rec.id} has no result (status {rec.status})", file=sys.stderr)
            return 2
        figures: dict[str, bytes] = {name: view.figure(rec.id, name) for name in FIGURES}
        data = export_archive(
            rec.describe(), rec.scenario.model_dump(mode="json"), view.arrays(rec.id), figures
        )
        out = args.out or Path(f"dvs-{rec.id}.zip")
        out.write_bytes(data)
        print(f"dvs runs: wrote {out} ({len(data) / 1e3:.0f} kB)")
        return 0
    except OSError as exc:
        print(f"dvs runs: {exc}", file=sys.stderr)
        return 2
    finally:
        view.close()
