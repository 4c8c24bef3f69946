"""Comparisons on disk, beside their variants' runs, so that they outlive the server (app.compare).

    DIR/comparisons/runs.sqlite     the variants' runs (app.run_store) and a ``comparisons`` table:
                                    the base scenario, the spec, the variants' run ids, and once every
                                    variant is done the figure (PNG) and the CSV as blobs
    DIR/comparisons/runs/<id>/      each variant's telemetry

A comparison's artefacts are written in one statement, so a row has both or neither; a row without
them after a restart was cut short (or waits for its queued variants).  Ids are ``c`` and the row's
AUTOINCREMENT number, never reused, and never part of a path.
"""

from __future__ import annotations

import json
import sqlite3
from dataclasses import dataclass
from typing import Any, Literal

from .run_store import RunStore, numbered

_SCHEMA = """
CREATE TABLE IF NOT EXISTS comparisons (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    base TEXT NOT NULL,
    spec TEXT NOT NULL,
    runs TEXT NOT NULL,
    created REAL NOT NULL,
    figure BLOB,
    csv BLOB
)
"""
Artefact = Literal["figure", "csv"]


def comparison_seq(comparison_id: str) -> int | None:
    """The row number of a comparison id this store could have made (``c3`` → 3), else None."""
    return numbered("c", comparison_id)


@dataclass(frozen=True)
class StoredComparison:
    """One row, as read back at start-up (``drawn``: its figure and CSV are stored)."""

    id: str
    base: dict[str, Any]
    spec: dict[str, Any]
    runs: list[str]
    created: float
    drawn: bool


class ComparisonStore(RunStore):
    """A run store for the variants with the comparisons that group them (one writer, its lock)."""

    def _open(self) -> sqlite3.Connection:
        db = super()._open()
        try:
            db.execute(_SCHEMA)
        except BaseException:
            db.close()
            raise
        return db

    def new_comparison(
        self, base: dict[str, Any], spec: dict[str, Any], runs: list[str], created: float
    ) -> str:
        with self._lock:
            seq = self._db.execute(
                "INSERT INTO comparisons (base, spec, runs, created) VALUES (?, ?, ?, ?)",
                (json.dumps(base), json.dumps(spec), json.dumps(runs), created),
            ).lastrowid
        return f"c{seq}"

    def comparisons(self) -> list[StoredComparison]:
        """Every row, oldest first."""
        with self._lock:
            rows = self._db.execute(
                "SELECT seq, base, spec, runs, created, figure IS NOT NULL FROM comparisons ORDER BY seq"
            ).fetchall()
        return [
            StoredComparison(f"c{seq}", json.loads(b), json.loads(s), json.loads(r), created, bool(drawn))
            for seq, b, s, r, created, drawn in rows
        ]

    def draw(self, comparison_id: str, figure: bytes, csv: bytes) -> None:
        """Keep the comparison's figure and CSV (both in one statement: one transaction)."""
        with self._lock:
            if not self._closed:
                self._db.execute(
                    "UPDATE comparisons SET figure = ?, csv = ? WHERE seq = ?",
                    (figure, csv, comparison_seq(comparison_id)),
                )

    def artefact(self, comparison_id: str, name: Artefact) -> bytes:
        """The stored figure or CSV (KeyError when the row or the artefact is not there)."""
        column = {"figure": "figure", "csv": "csv"}[name]  # a fixed column name, never the caller's text
        with self._lock:
            row = self._db.execute(
                f"SELECT {column} FROM comparisons WHERE seq = ?", (comparison_seq(comparison_id),)
            ).fetchone()
        if row is None or row[0] is None:
            raise KeyError(f"comparison {comparison_id!r} has no stored {name}")
        return bytes(row[0])

    def delete_comparison(self, comparison_id: str) -> None:
        with self._lock:
            if not self._closed:
                self._db.execute("DELETE FROM comparisons WHERE seq = ?", (comparison_seq(comparison_id),))
