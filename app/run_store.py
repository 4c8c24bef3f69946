"""Scripted runs on disk, so that their results outlive the server (app.runs uses it when given a folder).

    DIR/runs.sqlite        one row per run: scenario, request, status, reason, summary, times,
                           provenance (app.provenance), the bytes of its artefacts, its batch
    DIR/runs/<id>/         the artefacts the REST API serves: telemetry.npz, figure.png, errors.png

:class:`StoreView` reads a folder (the ``dvs runs`` command, beside a running server or not);
:class:`RunStore` is the one writer, held by one server at a time.

Ids are made here (``r`` and the row's AUTOINCREMENT number, never reused) and a text is taken for
one only if it has that form; a folder path is built from nothing else.  Artefacts are written to a
temporary file in the run's folder, fsynced and moved into place (``os.replace``) before the row is
marked done in one transaction, so a row that says done always has its files; a crash before the
commit leaves the row ``running``, and the next start marks it ``interrupted`` and removes its folder.
A ``queued`` row stays queued: the next server runs it.

The journal is WAL (readers do not block the one writer) with ``synchronous=FULL``: commits happen
twice per run only, so a sync on each costs nothing worth saving, and a run a client has seen as done
stays done after a power loss too (NORMAL would keep the file consistent but may lose the last commits).
"""

from __future__ import annotations

import dataclasses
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
# columns added after the first stores were written: an older index gains them when it is opened
_ADDED = {
    "started": "REAL",
    "provenance": "TEXT",
    "bytes": "INTEGER NOT NULL DEFAULT 0",
    "batch": "TEXT",
}
_COLUMNS = (
    "seq, scenario, request, status, reason, step, summary, created, finished,"
    " started, provenance, bytes, batch"
)
DONE: Final = "done"  # the one status committed after its artefacts: a folder is kept for it only


class _Corrupt(sqlite3.DatabaseError):
    """The index opened but is damaged."""


_UNREADABLE = {sqlite3.SQLITE_CORRUPT, sqlite3.SQLITE_NOTADB}  # other errors (permissions...) are not it


def default_data_dir() -> Path:
    """Where scripted runs are kept unless ``dvs serve --data`` says otherwise (the XDG data folder)."""
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "dvs"


def numbered(prefix: str, text: str) -> int | None:
    """The row number in an id made of ``prefix`` and a row number (``r17`` → 17), else None: the
    one form of text a store takes for an id."""
    m = re.fullmatch(rf"{prefix}([1-9][0-9]{{0,17}})", text)
    return int(m.group(1)) if m else None


def run_seq(run_id: str) -> int | None:
    """The row number of a run id this store could have made (``r17`` → 17), else None."""
    return numbered("r", run_id)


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
    started: float | None
    provenance: dict[str, Any] | None
    bytes: int
    batch: str | None

    @classmethod
    def from_row(cls, row: tuple[Any, ...]) -> StoredRun:
        seq, sc, req, status, reason, step, summary, created, finished, started, prov, size, batch = row
        return cls(
            f"r{seq}",
            json.loads(sc),
            json.loads(req),
            status,
            reason,
            step,
            None if summary is None else json.loads(summary),
            created,
            finished,
            started,
            None if prov is None else json.loads(prov),
            size or 0,
            batch,
        )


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


class StoreView:
    """A run store's folder read as it is (``dvs runs``): the index opened for reading only.

    ``live`` says whether a server holds the folder; when none does, a row still marked running was
    cut short by a crash and :meth:`rows` shows it ``interrupted``, as the next start will mark it."""

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self.db_path = self.folder / "runs.sqlite"
        self.runs_dir = self.folder / "runs"
        self._lock = threading.Lock()
        if not self.db_path.is_file():
            raise ValueError(f"no run store in {self.folder} (no runs.sqlite)")
        try:
            self._db = sqlite3.connect(
                f"{self.db_path.resolve().as_uri()}?mode=ro", uri=True, check_same_thread=False
            )
            self._db.execute("SELECT count(*) FROM runs").fetchone()
        except sqlite3.DatabaseError as exc:
            raise ValueError(f"cannot read the run store {self.db_path}: {exc}") from None
        self.live = _held(self.folder / ".lock")

    def _folder(self, run_id: str) -> Path:
        if run_seq(run_id) is None:
            raise KeyError(f"no scripted run {run_id!r}")
        return self.runs_dir / run_id

    def _columns(self) -> str:
        have = {name for _, name, *_ in self._db.execute("PRAGMA table_info(runs)")}
        return ", ".join(c if c in have else f"NULL AS {c}" for c in _COLUMNS.split(", "))

    def rows(self) -> list[StoredRun]:
        """Every row, oldest first."""
        with self._lock:
            rows = self._db.execute(f"SELECT {self._columns()} FROM runs ORDER BY seq").fetchall()
        out = [StoredRun.from_row(r) for r in rows]
        if self.live:
            return out
        return [
            dataclasses.replace(r, status="interrupted", reason=INTERRUPTED) if r.status == "running" else r
            for r in out
        ]

    def used_bytes(self) -> int:
        """What the store takes on disk: the index (with its journal) and every run's artefacts."""
        with self._lock:
            (artefacts,) = self._db.execute("SELECT COALESCE(SUM(bytes), 0) FROM runs").fetchone()
        index = sum(
            p.stat().st_size
            for p in (self.db_path, self.db_path.with_name(self.db_path.name + "-wal"))
            if p.exists()
        )
        return int(artefacts) + index

    def arrays(self, run_id: str) -> dict[str, np.ndarray]:
        with np.load(self._folder(run_id) / "telemetry.npz", allow_pickle=False) as z:
            return {k: z[k] for k in z.files}

    def figure(self, run_id: str, name: str) -> bytes:
        return (self._folder(run_id) / f"{name}.png").read_bytes()

    def close(self) -> None:
        with self._lock:
            self._db.close()


def _held(lock_path: Path) -> bool:
    """Whether a server holds the folder's lock (it takes it exclusively for as long as it runs)."""
    try:
        with open(lock_path, "a") as fh:
            try:
                fcntl.flock(fh, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except BlockingIOError:
                return True
            fcntl.flock(fh, fcntl.LOCK_UN)
    except OSError:  # a folder this user cannot write to: no server of theirs holds it
        return False
    return False


class RunStore(StoreView):
    """The index and the artefacts of scripted runs in ``folder``, the one writer (thread-safe: one
    lock, one connection).

    ``notice`` is a one-line message for the operator when the start-up had to recover (a corrupt
    index moved aside), else None.  ValueError naming the path when the folder or the index cannot
    be made."""

    def __init__(self, folder: Path) -> None:  # the view's fields, set up for writing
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
        self.live = True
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
            have = {name for _, name, *_ in db.execute("PRAGMA table_info(runs)")}
            for name, decl in _ADDED.items():
                if name not in have:
                    db.execute(f"ALTER TABLE runs ADD COLUMN {name} {decl}")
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
        """Rows a crash left running are interrupted (queued ones wait for this server); folders
        without a committed row are removed."""
        with self._lock:
            self._db.execute(
                "UPDATE runs SET status = 'interrupted', reason = ?, finished = COALESCE(finished, ?)"
                " WHERE status = 'running'",
                (INTERRUPTED, time.time()),
            )
            kept = {
                f"r{seq}" for (seq,) in self._db.execute("SELECT seq FROM runs WHERE status = ?", (DONE,))
            }
        for entry in self.runs_dir.iterdir():
            if entry.name not in kept or not entry.is_dir() or entry.is_symlink():
                _remove(entry)

    def new_runs(
        self, runs: list[tuple[dict[str, Any], dict[str, Any]]], created: float, *, batch: bool = False
    ) -> tuple[list[str], str | None]:
        """Rows (status queued) for ``runs`` — (scenario, request) pairs — in one transaction: all
        or none; their ids, and the batch's id (``b`` and its first row's number) if ``batch``."""
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                seqs = [
                    self._db.execute(
                        "INSERT INTO runs (scenario, request, status, created) VALUES (?, ?, 'queued', ?)",
                        (json.dumps(scenario), json.dumps(request), created),
                    ).lastrowid
                    for scenario, request in runs
                ]
                batch_id = f"b{seqs[0]}" if batch and seqs else None
                if batch_id is not None:
                    self._db.execute(
                        "UPDATE runs SET batch = ? WHERE seq BETWEEN ? AND ?", (batch_id, seqs[0], seqs[-1])
                    )
                self._db.execute("COMMIT")
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
        return [f"r{seq}" for seq in seqs], batch_id

    def start(self, run_id: str, started: float, provenance: dict[str, Any]) -> None:
        """A queued row starts now, run by the machine and software ``provenance`` describes."""
        with self._lock:
            if not self._closed:
                self._db.execute(
                    "UPDATE runs SET status = 'running', started = ?, provenance = ? WHERE seq = ?"
                    " AND status = 'queued'",
                    (started, json.dumps(provenance), run_seq(run_id)),
                )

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
        files = {"telemetry.npz": buf.getvalue(), **{f"{name}.png": png for name, png in figures.items()}}
        with self._lock:
            if self._closed or not self._running(run_id):
                return None
            folder.mkdir(exist_ok=True)
            try:
                for name, data in files.items():
                    _write_atomic(folder / name, data)
                _fsync_dir(folder)
                finished = time.time()
                self._db.execute(  # one statement: one transaction (the connection autocommits)
                    "UPDATE runs SET status = ?, step = ?, summary = ?, finished = ?, bytes = ?"
                    " WHERE seq = ? AND status = 'running'",
                    (
                        status,
                        step,
                        json.dumps(summary),
                        finished,
                        sum(len(d) for d in files.values()),
                        run_seq(run_id),
                    ),
                )
            except BaseException:
                _remove(folder)
                raise
        return finished

    def _running(self, run_id: str) -> bool:
        row = self._db.execute("SELECT status FROM runs WHERE seq = ?", (run_seq(run_id),)).fetchone()
        return row is not None and row[0] == "running"

    def end(self, run_id: str, status: str, reason: str) -> None:
        """Mark a queued or running row ended without artefacts (failed, cancelled)."""
        with self._lock:
            if self._closed:
                return
            self._db.execute(
                "UPDATE runs SET status = ?, reason = ?, finished = ? WHERE seq = ?"
                " AND status IN ('queued', 'running')",
                (status, reason, time.time(), run_seq(run_id)),
            )

    def delete(self, run_id: str) -> None:
        """Remove the row, then the folder (a crash between leaves a folder the next start removes)."""
        folder = self._folder(run_id)
        with self._lock:
            self._db.execute("DELETE FROM runs WHERE seq = ?", (run_seq(run_id),))
            _remove(folder)

    def close(self) -> None:
        """Mark the runs still running interrupted (queued ones stay queued) and close the index."""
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
