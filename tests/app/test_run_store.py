"""Scripted runs kept in a data folder: they outlive the manager and the server, a crash leaves
``interrupted``, a corrupt index is moved aside, and no request's id reaches the file system."""

from __future__ import annotations

import io
import json
import sqlite3
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import httpx
import numpy as np
import pytest

from app.run_store import INTERRUPTED, RunStore
from app.runs import FIGURES, Full, OverQuota, RunManager
from app.schemas import telemetry_table
from dvs_core.scenarios import load_scenario

ROOT = Path(__file__).resolve().parents[2]
SHORT = {"stop.max_steps": 5}
# runs until it is stopped: tolerances it cannot meet and nearly the largest step budget allowed (the
# divergence watch ends it after a thousand steps or more; the tests act within a poll of its first)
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
        lambda: (r := api.get(f"/runs/{run_id}").json())["status"] not in ("queued", "running") and r,
        f"run {run_id}",
    )


def tree(folder: Path) -> dict[str, tuple[int, int]]:
    """Every path below ``folder`` with its size and modification time."""
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns) for p in folder.rglob("*")}


def csv_bytes(runs: RunManager, run_id: str) -> bytes:
    return bytes(telemetry_table(runs.arrays(run_id), 0, "csv", "").body)


def test_a_new_manager_serves_the_stored_run_unchanged(tmp_path, small):
    runs = RunManager(data_dir=tmp_path)
    rec = runs.submit(load_scenario("plane").with_overrides({**small, **SHORT}), {**small, **SHORT})
    runs.start()
    wait_for(lambda: runs.get(rec.id).status not in ("queued", "running"), "the run to finish")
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


def comparison(overrides: dict) -> dict:
    """A two-variant comparison request of the plane with ``overrides``."""
    variants = [{"name": "planned"}, {"name": "(20)", "overrides": {"control.law": "proportional"}}]
    return {"scenario": "plane", "overrides": overrides, "variants": variants}


def drawings(api: httpx.Client, comparison_id: str) -> list[bytes]:
    """A comparison's figure and CSV, as served."""
    return [
        api.get(f"/comparisons/{comparison_id}/{name}").content for name in ("figure.png", "telemetry.csv")
    ]


def test_a_killed_server_keeps_its_finished_work_and_marks_the_cut_work_interrupted(tmp_path, spawn, small):
    """Runs and comparisons alike: what ended before a SIGKILL is served the same, byte for byte."""
    server = spawn(data=tmp_path)
    with httpx.Client(base_url=server.api, timeout=60) as api:
        first = api.post("/runs", json={"overrides": {**small, **SHORT}}).json()
        made = api.post("/comparisons", json=comparison({**small, **SHORT})).json()
        done = wait_run(api, first["id"])
        assert done["status"] == "done" and done["stored"], done
        csv = api.get(f"/runs/{first['id']}/telemetry", params={"format": "csv"}).content
        figures = {n: api.get(f"/runs/{first['id']}/figures/{n}.png").content for n in FIGURES}
        compared = wait_for(
            lambda: (c := api.get(f"/comparisons/{made['id']}").json())["status"] != "running" and c,
            "the comparison",
        )
        assert compared["status"] == "done", compared
        drawn = [
            api.get(f"/comparisons/{made['id']}/{name}").content for name in ("figure.png", "telemetry.csv")
        ]
        second = api.post("/runs", json={"overrides": {**small, **LONG}}).json()
        lasting = api.post("/comparisons", json=comparison({**small, **LONG})).json()
        wait_for(lambda: api.get(f"/runs/{second['id']}").json()["step"] > 0, "the long run to step")
        wait_for(
            lambda: all(v["step"] > 0 for v in api.get(f"/comparisons/{lasting['id']}").json()["variants"]),
            "the long comparison to step",
        )
    server.proc.kill()  # SIGKILL: no clean-up of any kind
    server.proc.wait(timeout=30)

    again = spawn(data=tmp_path)
    with httpx.Client(base_url=again.api, timeout=60) as api:
        kept = {c["id"]: c for c in api.get("/comparisons").json()}
        assert kept[made["id"]] == compared
        assert drawings(api, made["id"]) == drawn
        cut_short = kept[lasting["id"]]
        assert cut_short["status"] == "interrupted" and cut_short["reason"] == INTERRUPTED, cut_short
        assert api.get(f"/comparisons/{lasting['id']}/figure.png").status_code == 409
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
    runs.start()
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


def test_a_batch_survives_a_killed_server_none_lost_the_queue_resumes(tmp_path, spawn, small):
    """Three short runs, one that never ends on its own, eight short ones, one worker: the server is
    killed while the fourth steps, so by construction three are done, one is cut and eight queued."""
    short = {**small, **SHORT}
    batch = [{"overrides": short}] * 3 + [{"overrides": {**small, **LONG}}] + [{"overrides": short}] * 8
    server = spawn("--workers", "1", data=tmp_path)
    with httpx.Client(base_url=server.api, timeout=60) as api:
        made = api.post("/runs/batch", json={"runs": batch})
        assert made.status_code == 202, made.text
        bid, ids = made.json()["batch"], made.json()["ids"]
        assert len(ids) == 12 and api.get(f"/runs/{ids[5]}").json()["position"] >= 1
        wait_for(lambda: api.get(f"/runs/{ids[3]}").json()["step"] > 0, "the fourth run to step")
        before = {r["id"]: r for r in api.get("/runs", params={"batch": bid, "status": "done"}).json()}
        csv = api.get(f"/runs/{ids[0]}/telemetry", params={"format": "csv"}).content
    assert sorted(before) == sorted(ids[:3])
    server.proc.kill()
    server.proc.wait(timeout=30)

    again = spawn("--workers", "1", data=tmp_path)
    with httpx.Client(base_url=again.api, timeout=60) as api:
        wait_for(
            lambda: api.get("/runs/store").json()["queued"] + api.get("/runs/store").json()["active"] == 0,
            "the queue to drain",
        )
        listed = api.get("/runs", params={"batch": bid})
        runs = {r["id"]: r for r in listed.json()}
        assert listed.headers["x-total-count"] == "12" and list(runs) == ids  # none lost, in order
        assert {i: runs[i] for i in ids[:3]} == before  # the finished ones unchanged
        assert api.get(f"/runs/{ids[0]}/telemetry", params={"format": "csv"}).content == csv
        assert runs[ids[3]]["status"] == "interrupted" and runs[ids[3]]["error"] == INTERRUPTED
        resumed = [runs[i] for i in ids[4:]]
        assert all(r["status"] == "done" and r["summary"]["steps"] == 5 for r in resumed), resumed
        assert api.get("/runs/store").json()["by_status"] == {"done": 11, "interrupted": 1}
        only_cut = api.get("/runs", params={"status": "interrupted"}).json()
        assert [r["id"] for r in only_cut] == [ids[3]]
        assert api.get("/runs", params={"since": "2999-01-01T00:00:00"}).json() == []
        page = api.get("/runs", params={"batch": bid, "offset": 10, "limit": 5})
        assert [r["id"] for r in page.json()] == ids[10:] and page.headers["x-total-count"] == "12"
        # provenance: what ran each result, read back from the store
        prov = runs[ids[4]]["provenance"]
        assert prov["seeds"] == {"world.seed": 0} and prov["dvs"] and prov["python"].startswith("3.")
        assert prov["numpy"] == np.__version__ and prov["cores"] >= 1 and prov["cpu"]
        assert prov["wall_s"] > 0 and prov["queued_s"] >= 0
        assert prov["commit"] is None or len(prov["commit"].removesuffix("+dirty")) == 40


def test_the_export_is_the_whole_run_the_same_bytes_over_rest_and_the_cli(tmp_path, spawn, small):
    server = spawn(data=tmp_path)
    with httpx.Client(base_url=server.api, timeout=60) as api:
        run = wait_run(api, api.post("/runs", json={"overrides": {**small, **SHORT}}).json()["id"])
        got = api.get(f"/runs/{run['id']}/export")
        assert got.status_code == 200 and got.headers["content-type"] == "application/zip"
        csv = api.get(f"/runs/{run['id']}/telemetry", params={"format": "csv"}).content
        figures = {n: api.get(f"/runs/{run['id']}/figures/{n}.png").content for n in FIGURES}
        assert api.get("/runs/r999/export").status_code == 404
        shown = dvs("runs", "show", run["id"], "--data", str(tmp_path))  # beside the running server
        cut = api.post("/runs", json={"overrides": {**small, **LONG}}).json()
        assert api.get(f"/runs/{cut['id']}/export").status_code == 409  # no result yet
        wait_for(lambda: api.get(f"/runs/{cut['id']}").json()["step"] > 0, "the long run to step")
    server.proc.kill()
    server.proc.wait(timeout=30)
    assert shown.returncode == 0 and json.loads(shown.stdout) == run
    # no server now: the CLI reads the folder alone, and shows the cut run as the next start will
    cli = dvs("runs", "export", run["id"], "--data", str(tmp_path), "-o", str(tmp_path / "x.zip"))
    assert cli.returncode == 0, cli.stderr
    assert (tmp_path / "x.zip").read_bytes() == got.content
    lines = dvs("runs", "list", "--data", str(tmp_path)).stdout.splitlines()
    assert len(lines) == 2 and run["id"] in lines[0] and " done " in lines[0], lines
    assert cut["id"] in lines[1] and " interrupted " in lines[1], lines
    cut_only = json.loads(
        dvs("runs", "list", "--data", str(tmp_path), "--status", "interrupted", "--json").stdout
    )
    assert [r["id"] for r in cut_only] == [cut["id"]] and cut_only[0]["error"] == INTERRUPTED
    missing = dvs("runs", "show", "r999", "--data", str(tmp_path))
    assert missing.returncode == 2 and missing.stderr.count("\n") == 1 and "r999" in missing.stderr
    with zipfile.ZipFile(io.BytesIO(got.content)) as zf:
        names = sorted(n.split("/", 1)[1] for n in zf.namelist())
        members = ["run.json", "scenario.json", "summary.json", "telemetry.csv", "telemetry.npz"]
        assert names == sorted([*members, "figure.png", "errors.png"])

        def member(name: str) -> bytes:
            return zf.read(f"{run['id']}/{name}")

        assert member("telemetry.csv") == csv
        assert {n: member(f"{n}.png") for n in FIGURES} == figures
        record = json.loads(member("run.json"))
        assert record["id"] == run["id"] and record["provenance"] == run["provenance"]
        assert json.loads(member("summary.json")) == run["summary"]
        with np.load(io.BytesIO(member("telemetry.npz"))) as z:
            assert len(z["t"]) == run["summary"]["steps"] == 5
        scenario = load_scenario(_written(tmp_path / "scenario.json", member("scenario.json")))
        assert scenario.stop.max_steps == 5 and scenario.camera.width == small["camera.width"]


def _written(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def dvs(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "app.cli", *args], cwd=ROOT, capture_output=True, text=True, timeout=120
    )


def test_past_the_quota_new_runs_are_refused_and_a_queued_one_fails_saying_so(tmp_path, small):
    """A run's artefacts take a few hundred kB; a 300 kB quota lets the first run in only."""
    quota = 300_000
    runs = RunManager(max_active=1, data_dir=tmp_path, quota_bytes=quota)
    assert runs.store is not None and runs.store.used_bytes() < quota
    runs.start()
    short = load_scenario("plane").with_overrides({**small, **SHORT})
    (first, second), _ = runs.submit_many([(short, {}), (short, {})])
    wait_for(lambda: runs.get(second.id).status not in ("queued", "running"), "the second run to end")
    assert runs.get(first.id).status == "done" and runs.store.used_bytes() > quota
    cut = runs.get(second.id)
    assert cut.status == "failed" and "quota 0.3 MB" in cut.error and "--quota" in cut.error, cut.error
    with pytest.raises(OverQuota, match=rf"{tmp_path}.*quota 0.3 MB.*DELETE"):
        runs.submit(short)
    assert [r.id for r in runs.records()] == [first.id, second.id]  # nothing evicted, nothing added
    runs.delete(first.id)
    assert runs.submit(short).status in ("queued", "running")  # room again
    runs.close(timeout=60.0)


def test_runs_past_their_age_are_removed_and_each_removal_is_said(tmp_path, small, capsys):
    runs = RunManager(data_dir=tmp_path)
    runs.start()
    rec = runs.submit(load_scenario("plane").with_overrides({**small, **SHORT}))
    wait_for(lambda: runs.get(rec.id).status == "done", "the run to finish")
    runs.close()
    kept = RunManager(data_dir=tmp_path, max_age_s=86400.0)
    kept.start()
    assert [r.id for r in kept.records()] == [rec.id]
    kept.close()
    capsys.readouterr()
    time.sleep(0.01)
    aged = RunManager(data_dir=tmp_path, max_age_s=0.005)
    aged.start()
    err = capsys.readouterr().err
    assert aged.records() == [] and not (tmp_path / "runs" / rec.id).exists()
    assert "removed 1 scripted runs that ended more than" in err and "--max-age" in err and rec.id in err
    aged.close()


def test_an_index_written_before_provenance_and_batches_opens_and_gains_them(tmp_path, small):
    scenario = load_scenario("plane").with_overrides(small).model_dump(mode="json")
    with sqlite3.connect(tmp_path / "runs.sqlite") as db:
        db.execute(
            "CREATE TABLE runs (seq INTEGER PRIMARY KEY AUTOINCREMENT, scenario TEXT NOT NULL, request TEXT"
            " NOT NULL, status TEXT NOT NULL, reason TEXT NOT NULL DEFAULT '', step INTEGER NOT NULL DEFAULT"
            " 0, summary TEXT, created REAL NOT NULL, finished REAL)"
        )
        db.execute(
            "INSERT INTO runs (scenario, request, status, reason, created, finished)"
            " VALUES (?, ?, ?, ?, ?, ?)",
            (json.dumps(scenario), '{"overrides": {}}', "failed", "an old failure", 1.0, 2.0),
        )
    runs = RunManager(data_dir=tmp_path)
    (old,) = runs.records()
    assert (old.id, old.status, old.error, old.batch, old.provenance()) == (
        "r1",
        "failed",
        "an old failure",
        None,
        None,
    )
    runs.close()
    with sqlite3.connect(tmp_path / "runs.sqlite") as db:
        columns = {name for _, name, *_ in db.execute("PRAGMA table_info(runs)")}
    assert {"started", "provenance", "bytes", "batch"} <= columns
