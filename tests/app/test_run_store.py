"""Scripted runs kept in a data folder: they outlive the manager and the server, a crash leaves
``interrupted``, a corrupt index is moved aside, and no request's id reaches the file system."""

from __future__ import annotations

import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from app.run_store import INTERRUPTED, RunStore
from app.runs import FIGURES, Full, RunManager
from app.schemas import telemetry_table
from dvs_core.scenarios import load_scenario

ROOT = Path(__file__).resolve().parents[2]
SHORT = {"stop.max_steps": 5}
# runs until it is stopped: tolerances it cannot meet and nearly the largest step budget allowed
LONG = {"stop.max_steps": 13000, "stop.tol_v": 1e-12, "stop.tol_w": 1e-12}


def wait_for(condition, what: str, timeout: float = 120.0):
    deadline = time.monotonic() + timeout
    while not (value := condition()):
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.1)
    return value


def wait_run(api: httpx.Client, run_id: str) -> dict:
    """The run's record once it is no longer running."""
    return wait_for(
        lambda: (r := api.get(f"/runs/{run_id}").json())["status"] != "running" and r, f"run {run_id}"
    )


def tree(folder: Path) -> dict[str, tuple[int, int]]:
    """Every path below ``folder`` with its size and modification time."""
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns) for p in folder.rglob("*")}


def csv_bytes(runs: RunManager, run_id: str) -> bytes:
    return bytes(telemetry_table(runs.arrays(run_id), 0, "csv", "").body)


def test_a_new_manager_serves_the_stored_run_unchanged(tmp_path, small):
    runs = RunManager(data_dir=tmp_path)
    rec = runs.submit(load_scenario("plane").with_overrides({**small, **SHORT}), {**small, **SHORT})
    wait_for(lambda: runs.get(rec.id).status != "running", "the run to finish")
    before = runs.get(rec.id).describe()
    assert before["status"] == "done" and before["stored"] and before["summary"]["steps"] == 5, before
    arrays, csv = runs.arrays(rec.id), csv_bytes(runs, rec.id)
    figures = {name: runs.figure(rec.id, name) for name in FIGURES}
    runs.close()

    again = RunManager(data_dir=tmp_path)
    assert [r.describe() for r in again.records()] == [before]
    assert csv_bytes(again, rec.id) == csv
    stored = again.arrays(rec.id)
    assert list(stored) == list(arrays)
    assert all(
        stored[k].dtype == arrays[k].dtype and np.array_equal(stored[k], arrays[k], equal_nan=True)
        for k in arrays
    )
    assert {name: again.figure(rec.id, name) for name in FIGURES} == figures
    assert all(png.startswith(b"\x89PNG") for png in figures.values())
    for bad in ("../x", "..", f"{rec.id}/../x", "r0"):  # not a stored id: refused before any path is made
        with pytest.raises(KeyError):
            again.figure(bad, "figure")
    # a new run gets a new id, and deleting removes the row and the folder
    assert (tmp_path / "runs" / rec.id).is_dir()
    again.delete(rec.id)
    assert not (tmp_path / "runs" / rec.id).exists() and again.records() == []
    again.close()
    third = RunManager(data_dir=tmp_path)
    assert third.records() == []
    other = third.submit(load_scenario("plane").with_overrides({**small, **SHORT}))
    assert other.id != rec.id
    third.close()


def test_a_killed_server_keeps_its_finished_runs_and_marks_the_cut_one_interrupted(tmp_path, spawn, small):
    server = spawn(data=tmp_path)
    with httpx.Client(base_url=server.api, timeout=60) as api:
        first = api.post("/runs", json={"overrides": {**small, **SHORT}}).json()
        done = wait_run(api, first["id"])
        assert done["status"] == "done" and done["stored"], done
        csv = api.get(f"/runs/{first['id']}/telemetry", params={"format": "csv"}).content
        figures = {n: api.get(f"/runs/{first['id']}/figures/{n}.png").content for n in FIGURES}
        second = api.post("/runs", json={"overrides": {**small, **LONG}}).json()
        wait_for(lambda: api.get(f"/runs/{second['id']}").json()["step"] > 0, "the long run to step")
    server.proc.kill()  # SIGKILL: no clean-up of any kind
    server.proc.wait(timeout=30)

    again = spawn(data=tmp_path)
    with httpx.Client(base_url=again.api, timeout=60) as api:
        listed = {r["id"]: r for r in api.get("/runs").json()}
        assert listed[first["id"]] == done
        assert api.get(f"/runs/{first['id']}/telemetry", params={"format": "csv"}).content == csv
        assert {n: api.get(f"/runs/{first['id']}/figures/{n}.png").content for n in FIGURES} == figures
        cut = listed[second["id"]]
        assert cut["status"] == "interrupted" and cut["error"] == INTERRUPTED and cut["summary"] is None
        assert api.get(f"/runs/{second['id']}/telemetry").status_code == 409
        assert not (tmp_path / "runs" / second["id"]).exists()
        assert api.delete(f"/runs/{first['id']}").status_code == 204
        assert not (tmp_path / "runs" / first["id"]).exists()
        assert [r["id"] for r in api.get("/runs").json()] == [second["id"]]


def test_a_corrupt_index_is_moved_aside_and_the_server_starts_afresh(tmp_path, spawn):
    garbage = b"this is not a database\n" * 100
    (tmp_path / "runs.sqlite").write_bytes(garbage)
    server = spawn(data=tmp_path)
    assert httpx.get(f"{server.api}/runs", timeout=30).json() == []
    out = server.stop()
    lines = [line for line in out.splitlines() if "runs.sqlite" in line]
    assert len(lines) == 1 and str(tmp_path / "runs.sqlite") in lines[0], out
    assert "Traceback" not in out, out
    (moved,) = tmp_path.glob("runs.sqlite.corrupt-*")
    assert moved.read_bytes() == garbage and moved.name in lines[0]
    with sqlite3.connect(tmp_path / "runs.sqlite") as db:  # the fresh index is a database
        assert db.execute("SELECT count(*) FROM runs").fetchone() == (0,)


def test_a_folder_serves_one_store_at_a_time(tmp_path):
    """A second server on the same folder is refused before it touches the index (it would mark the
    first one's running runs interrupted); the folder is free again once the first one closes."""
    first = RunStore(tmp_path / "data")
    with pytest.raises(ValueError, match="in use by another dvs serve"):
        RunStore(tmp_path / "data")
    first.close()
    RunStore(tmp_path / "data").close()


def test_a_store_that_cannot_open_is_one_line(tmp_path):
    (tmp_path / "runs.sqlite").mkdir()  # not a file sqlite can open, and not corrupt data either
    try:
        RunStore(tmp_path)
    except ValueError as exc:
        assert str(tmp_path / "runs.sqlite") in str(exc)
    else:
        raise AssertionError("a folder in place of the index was accepted")


def test_a_bad_data_folder_is_a_one_line_error(tmp_path):
    afile = tmp_path / "a-file"
    afile.write_text("")
    r = subprocess.run(
        [sys.executable, "-m", "app.cli", "serve", "--data", str(afile)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and str(afile) in r.stderr, r.stderr
    assert r.stderr.startswith("dvs serve: ")


def test_unknown_and_path_like_run_ids_are_404_and_touch_nothing(tmp_path, spawn, small):
    server = spawn(data=tmp_path)
    with httpx.Client(base_url=server.api, timeout=60) as api:
        run = api.post("/runs", json={"overrides": {**small, **SHORT}}).json()
        wait_run(api, run["id"])
        (tmp_path / "x").write_text("outside the runs folder")
        before = tree(tmp_path)
        for bad in ("..%2Fx", "%2e%2e", "%2e%2e%2fx", "..%2F..%2Fx", "r0", "r999", "x", "r1%2F..%2F..%2Fx"):
            for method, tail in (
                ("GET", ""),
                ("GET", "/telemetry"),
                ("GET", "/figures/figure.png"),
                ("DELETE", ""),
            ):
                r = api.request(method, f"/runs/{bad}{tail}")
                assert r.status_code == 404, (method, bad, tail, r.status_code, r.text)
        assert tree(tmp_path) == before
        assert api.get(f"/runs/{run['id']}").json()["status"] == "done"


def test_a_stopped_manager_leaves_its_run_interrupted_and_the_limit_counts_it(tmp_path, small):
    long = load_scenario("plane").with_overrides({**small, **LONG})
    runs = RunManager(max_active=1, max_stored=1, data_dir=tmp_path)
    rec = runs.submit(long)
    wait_for(lambda: runs.get(rec.id).step > 0, "the long run to step")
    runs.close(timeout=60.0)

    again = RunManager(max_active=1, max_stored=1, data_dir=tmp_path)
    (cut,) = again.records()
    assert (cut.id, cut.status, cut.error, cut.stored) == (rec.id, "interrupted", INTERRUPTED, False)
    with pytest.raises(Full, match=r"limit 1, set by `dvs serve --max-stored N`.*DELETE"):
        again.submit(long)  # nothing is evicted to make room
    assert [r.id for r in again.records()] == [rec.id]
    again.close()
