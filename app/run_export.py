"""One archive per scripted run (``GET /runs/{id}/export``, ``dvs runs export``): everything needed to
read the result, and to run it again, without the server.

    <id>/run.json          the record: status, reason, overrides, batch, provenance (app.provenance)
    <id>/scenario.json     the whole scenario as run (``dvs run <id>/scenario.json`` runs it again)
    <id>/summary.json      the run's summary
    <id>/telemetry.csv     one row per step (the bytes of GET /runs/{id}/telemetry?format=csv)
    <id>/telemetry.npz     the same arrays, as numpy wrote them
    <id>/figure.png, <id>/errors.png

The archive is the same bytes each time it is made from the same run: its members carry the run's
end time, not the time of the export.
"""

from __future__ import annotations

import io
import json
import time
import zipfile
from collections.abc import Mapping
from typing import Any

import numpy as np

from dvs_core.sim.telemetry import csv_table


def export_archive(
    record: dict[str, Any],
    scenario: dict[str, Any],
    arrays: dict[str, np.ndarray],
    figures: Mapping[str, bytes],
) -> bytes:
    """The zip of one finished run: ``record`` as ``describe()`` gives it, its scenario, arrays and
    figures (PNG bytes by name)."""
    run_id, ended = record["id"], record["finished"] or record["created"]
    stamp = time.gmtime(max(ended, 315532800))[:6]  # zip dates start in 1980
    npz = io.BytesIO()
    np.savez(npz, allow_pickle=False, **arrays)
    members: dict[str, bytes] = {
        "run.json": _json(record),
        "scenario.json": _json(scenario),
        "summary.json": _json(record["summary"]),
        "telemetry.csv": csv_table(arrays).encode(),
        "telemetry.npz": npz.getvalue(),
        **{f"{name}.png": png for name, png in figures.items()},
    }
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, data in members.items():
            info = zipfile.ZipInfo(f"{run_id}/{name}", date_time=stamp)
            # PNG and npz are compressed already; text shrinks well
            info.compress_type = (
                zipfile.ZIP_STORED if name.endswith((".png", ".npz")) else zipfile.ZIP_DEFLATED
            )
            info.external_attr = 0o644 << 16
            zf.writestr(info, data)
    return buf.getvalue()


def _json(value: Any) -> bytes:
    return (json.dumps(value, indent=2, ensure_ascii=False, allow_nan=True) + "\n").encode()
