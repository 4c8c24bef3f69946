"""Scripted runs on disk, so that their results outlive the server (app.runs uses it when given a folder).

    DIR/runs.sqlite        one row per run: scenario, request, status, reason, summary, times
    DIR/runs/<id>/         the artefacts the REST API serves: telemetry.npz, figure.png, errors.png

Ids are made here (``r`` and the row's AUTOINCREMENT number, never reused) and a text is taken for
one only if it has that form; a folder path is built from nothing else.  Artefacts are written to a
temporary file in the run's folder, fsynced and moved into place (``os.replace``) before the row is
marked done in one transaction, so a row that says done always has its files; a crash before the
commit leaves the row ``running``, and the next start marks it ``interrupted`` and removes its folder.

The journal is WAL (readers do not block the one writer) with ``synchronous=FULL``: commits happen
twice per run only, so a sync on each costs nothing worth saving, and a run a client has seen as done
stays done after a power loss too (NORMAL would keep the file consistent but may lose the last commits).
"""

from __future__ import annotations

import fcntl
import io
import json
import os
import re
import secrets
import shutil
import sqlite3
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np

from dvs_core.cli import output_folder

INTERRUPTED = "the server stopped during the run"
_ID = re.compile(r"r([1-9][0-9]{0,17})")
_SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    scenario TEXT NOT NULL,
    request TEXT NOT NULL,
    status TEXT NOT NULL,
    reason TEXT NOT NULL DEFAULT '',
    step INTEGER NOT NULL DEFAULT 0,
    summary TEXT,
    created REAL NOT NULL,
    finished REAL
)
"""
DONE: Final = "done"  # the one status committed after its artefacts: a folder is kept for it only


class _Corrupt(sqlite3.DatabaseError):
    """The index opened but is damaged."""


_UNREADABLE = {sqlite3.SQLITE_CORRUPT, sqlite3.SQLITE_NOTADB}  # other errors (permissions...) are not it


def run_seq(run_id: str) -> int | None:
    """The row number of a run id this store could have made (``r17`` → 17), else None."""
    m = _ID.fullmatch(run_id)
    return int(m.group(1)) if m else None


@dataclass(frozen=True)
class StoredRun:
    """One row of the index, as read back at start-up."""

    id: str
    scenario: dict[str, Any]
    request: dict[str, Any]
    status: str
    reason: str
    step: int
    summary: dict[str, Any] | None
    created: float
    finished: float | None


def _write_atomic(path: Path, data: bytes) -> None:
    """``data`` at ``path`` whole or not at all: a temporary file beside it, fsynced, then renamed."""
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    try:
        with open(tmp, "xb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _fsync_dir(path: Path) -> None:
    """Make the renames in ``path`` durable (the directory entry is what a rename changes)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _remove(path: Path) -> None:
    if path.is_symlink() or path.is_file():
        path.unlink(missing_ok=True)
    elif path.is_dir():
        shutil.rmtree(path, ignore_errors=True)


class RunStore:
    """The index and the artefacts of scripted runs in ``folder`` (thread-safe: one lock, one connection).

    ``notice`` is a one-line message for the operator when the start-up had to recover (a corrupt
    index moved aside), else None.  ValueError naming the path when the folder or the index cannot
    be made."""

    def __init__(self, folder: Path) -> None:
        self.folder = output_folder(Path(folder))
        # one server per folder: a second one would mark the first one's running runs interrupted
        self._lock_file = open(self.folder / ".lock", "a")  # held until close()
        try:
            fcntl.flock(self._lock_file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._lock_file.close()
            raise ValueError(f"the run store {self.folder} is in use by another dvs serve") from None
        self.db_path = self.folder / "runs.sqlite"
        self.runs_dir = output_folder(self.folder / "runs")
        self.notice: str | None = None
        self._lock = threading.Lock()
        self._closed = False  # a worker that outlived close() must not write
        try:
            self._db = self._open()
        except sqlite3.DatabaseError as exc:
            if not isinstance(exc, _Corrupt) and exc.sqlite_errorcode not in _UNREADABLE:
                raise ValueError(f"cannot open the run store {self.db_path}: {exc}") from None
            moved = self._move_aside()
            try:
                self._db = self._open()
            except sqlite3.DatabaseError as again:
                raise ValueError(f"cannot open the run store {self.db_path}: {again}") from None
            self.notice = (
                f"the run store {self.db_path} is unreadable ({exc}); moved to {moved.name} (its run "
                f"folders to {moved.name.replace('runs.sqlite', 'runs')}), starting afresh"
            )
        self._recover()

    def _open(self) -> sqlite3.Connection:
        db = sqlite3.connect(self.db_path, check_same_thread=False, isolation_level=None)
        try:
            if db.execute("PRAGMA journal_mode=WAL").fetchone()[0].lower() != "wal":
                raise ValueError(f"{self.db_path}: the WAL journal is not available here")
            db.execute("PRAGMA synchronous=FULL")
            if (check := db.execute("PRAGMA quick_check").fetchone()[0]) != "ok":
                raise _Corrupt(f"integrity check: {check}")
            db.execute(_SCHEMA)
        except BaseException:
            db.close()
            raise
        return db

    def _move_aside(self) -> Path:
        """Move the unreadable index (and its journal files, and the folders it listed) aside; where
        the index went."""
        stamp = time.strftime("%Y%m%dT%H%M%S")
        moved = self.db_path.with_name(f"{self.db_path.name}.corrupt-{stamp}")
        for suffix in ("", "-wal", "-shm"):
            src = self.db_path.with_name(self.db_path.name + suffix)
            if src.exists():
                os.replace(src, moved.with_name(moved.name + suffix))
        os.replace(self.runs_dir, self.folder / moved.name.replace("runs.sqlite", "runs"))
        self.runs_dir.mkdir()
        return moved

    def _recover(self) -> None:
        """Rows a crash left running are interrupted; folders without a committed row are removed."""
        with self._lock:
            self._db.execute(
                "UPDATE runs SET status = 'interrupted', reason = ?, finished = COALESCE(finished, ?)"
                " WHERE status IN ('running', 'queued')",
                (INTERRUPTED, time.time()),
            )
            kept = {
                f"r{seq}" for (seq,) in self._db.execute("SELECT seq FROM runs WHERE status = ?", (DONE,))
            }
        for entry in self.runs_dir.iterdir():
            if entry.name not in kept or not entry.is_dir() or entry.is_symlink():
                _remove(entry)

    def _folder(self, run_id: str) -> Path:
        if run_seq(run_id) is None:
            raise KeyError(f"no scripted run {run_id!r}")
        return self.runs_dir / run_id

    def rows(self) -> list[StoredRun]:
        with self._lock:
            cur = self._db.execute(
                "SELECT seq, scenario, request, status, reason, step, summary, created, finished"
                " FROM runs ORDER BY seq"
            )
            rows = cur.fetchall()
        return [
            StoredRun(
                f"r{seq}",
                json.loads(sc),
                json.loads(req),
                status,
                reason,
                step,
                None if summary is None else json.loads(summary),
                created,
                finished,
            )
            for seq, sc, req, status, reason, step, summary, created, finished in rows
        ]

    def new_run(self, scenario: dict[str, Any], request: dict[str, Any], created: float) -> str:
        """A row for a run that starts now (status running); its id."""
        with self._lock:
            cur = self._db.execute(
                "INSERT INTO runs (scenario, request, status, created) VALUES (?, ?, 'running', ?)",
                (json.dumps(scenario), json.dumps(request), created),
            )
        return f"r{cur.lastrowid}"

    def finish(
        self,
        run_id: str,
        *,
        status: str,
        step: int,
        summary: dict[str, Any],
        arrays: dict[str, np.ndarray],
        figures: Mapping[str, bytes],
    ) -> float | None:
        """Write the artefacts, then mark the row ``status`` in one transaction; the time it was marked,
        or None (nothing kept) when the row is gone (the run was deleted meanwhile)."""
        folder = self._folder(run_id)
        buf = io.BytesIO()
        np.savez(buf, allow_pickle=False, **arrays)
        with self._lock:
            if self._closed or not self._running(run_id):
                return None
            folder.mkdir(exist_ok=True)
            try:
                _write_atomic(folder / "telemetry.npz", buf.getvalue())
                for name, png in figures.items():
                    _write_atomic(folder / f"{name}.png", png)
                _fsync_dir(folder)
                finished = time.time()
                self._db.execute(  # one statement: one transaction (the connection autocommits)
                    "UPDATE runs SET status = ?, step = ?, summary = ?, finished = ?"
                    " WHERE seq = ? AND status = 'running'",
                    (status, step, json.dumps(summary), finished, run_seq(run_id)),
                )
            except BaseException:
                _remove(folder)
                raise
        return finished

    def _running(self, run_id: str) -> bool:
        row = self._db.execute("SELECT status FROM runs WHERE seq = ?", (run_seq(run_id),)).fetchone()
        return row is not None and row[0] == "running"

    def end(self, run_id: str, status: str, reason: str) -> None:
        """Mark a running row ended without artefacts (failed, interrupted)."""
        with self._lock:
            if self._closed:
                return
            self._db.execute(
                "UPDATE runs SET status = ?, reason = ?, finished = ? WHERE seq = ? AND status = 'running'",
                (status, reason, time.time(), run_seq(run_id)),
            )

    def arrays(self, run_id: str) -> dict[str, np.ndarray]:
        with np.load(self._folder(run_id) / "telemetry.npz", allow_pickle=False) as z:
            return {k: z[k] for k in z.files}

    def figure(self, run_id: str, name: str) -> bytes:
        return (self._folder(run_id) / f"{name}.png").read_bytes()

    def delete(self, run_id: str) -> None:
        """Remove the row, then the folder (a crash between leaves a folder the next start removes)."""
        folder = self._folder(run_id)
        with self._lock:
            self._db.execute("DELETE FROM runs WHERE seq = ?", (run_seq(run_id),))
            _remove(folder)

    def close(self) -> None:
        """Mark the runs still running interrupted and close the index."""
        with self._lock:
            if self._closed:
                return
            self._db.execute(
                "UPDATE runs SET status = 'interrupted', reason = ?, finished = ? WHERE status = 'running'",
                (INTERRUPTED, time.time()),
            )
            self._db.close()
            self._closed = True
            self._lock_file.close()  # releases the folder
