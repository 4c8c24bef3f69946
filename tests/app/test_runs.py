"""Scripted (headless) runs over REST: start → status → telemetry → figures → delete; the queue and
the limits."""

from __future__ import annotations

import time

import cv2
import numpy as np


def wait_run(api, run_id, timeout=90.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        r = api.get(f"/runs/{run_id}").json()
        if r["status"] not in ("queued", "running"):
            return r
        time.sleep(0.1)
    raise TimeoutError(f"run {run_id} still running: {r}")


def test_scripted_run_from_start_to_results(api, demo, small):
    live_before = demo.engine.snapshot.k
    r = api.post("/runs", json={"scenario": "plane", "overrides": {**small, "stop.max_steps": 20}})
    assert r.status_code == 202, r.text
    run = r.json()
    assert run["status"] == "running" and run["max_steps"] == 20
    assert run["id"] in [x["id"] for x in api.get("/runs").json()]
    done = wait_run(api, run["id"])
    assert done["status"] == "done", done
    s = done["summary"]
    assert s["scenario"] == "plane" and s["status"] in ("budget", "converged") and 0 < s["steps"] <= 20
    # the robot moved towards the goal: the final pose error is below the initial one (≈ 23 cm)
    tel = api.get(f"/runs/{run['id']}/telemetry").json()
    assert tel["k"] == list(range(s["steps"]))
    assert tel["data"]["t_err_norm"][-1] < tel["data"]["t_err_norm"][0]
    assert s["final_translation_mm"] == tel["data"]["t_err_norm"][-1] * 1000.0
    csv = api.get(f"/runs/{run['id']}/telemetry", params={"format": "csv", "since": 10}).text.splitlines()
    assert len(csv) == 1 + s["steps"] - 10 and csv[1].startswith("10,")
    for name in ("figure", "errors"):
        fig = api.get(f"/runs/{run['id']}/figures/{name}.png")
        assert fig.status_code == 200 and fig.headers["content-type"] == "image/png"
        img = cv2.imdecode(np.frombuffer(fig.content, np.uint8), cv2.IMREAD_COLOR)
        assert img.shape[0] > 200 and img.shape[1] > 200 and img.std() > 10
    assert api.get(f"/runs/{run['id']}/figures/nope.png").status_code == 422  # not one of the figures
    assert demo.engine.snapshot.k == live_before  # the paused live run was not touched
    assert api.delete(f"/runs/{run['id']}").status_code == 204
    assert api.get(f"/runs/{run['id']}").status_code == 404
    assert api.delete(f"/runs/{run['id']}").status_code == 404


def test_invalid_scripted_run_is_422(api):
    r = api.post("/runs", json={"scenario": "plane", "overrides": {"control.lam": -3}})
    assert r.status_code == 422 and "control.lam" in r.json()["detail"][0]["msg"]
    r = api.post("/runs", json={"scenario": "plane", "overrides": {"no.such.key": 1}})
    assert r.status_code == 422 and "no.such.key" in r.json()["detail"][0]["msg"]
    r = api.post("/runs", json={"scenario": "atlantis"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "scenario"]
    assert api.get("/runs").json() == []


def test_runs_beyond_the_workers_wait_in_order_and_the_record_limit_refuses(api, small):
    """The test demo steps 1 run at a time and keeps 2 records (in memory): a second run waits queued
    with its place, starts when the first is gone, and a third record is refused, nothing evicted."""
    r = api.post("/runs", json={"overrides": {**small, "stop.max_steps": 100000}})
    assert r.status_code == 422 and "at most 13020 steps at this image size" in r.json()["detail"][0]["msg"]
    long = {**small, "stop.max_steps": 13000, "stop.tol_v": 1e-12, "stop.tol_w": 1e-12}  # never ends here
    a = api.post("/runs", json={"overrides": long}).json()
    b = api.post("/runs", json={"overrides": {**small, "stop.max_steps": 2}}).json()
    assert (a["status"], a["position"]) == ("running", None)
    assert (b["status"], b["position"], b["started"], b["provenance"]) == ("queued", 1, None, None)
    assert api.get(f"/runs/{b['id']}").json()["position"] == 1
    r = api.post("/runs", json={"overrides": long})
    detail = r.json()["detail"]
    assert r.status_code == 409 and "limit 2" in detail and "--max-stored" in detail and "DELETE" in detail
    assert api.get(f"/runs/{b['id']}/telemetry").status_code == 409  # no result while queued
    store = api.get("/runs/store").json()
    assert (store["active"], store["queued"], store["max_active"], store["folder"]) == (1, 1, 1, None)
    assert store["by_status"] == {"running": 1, "queued": 1}
    assert api.delete(f"/runs/{a['id']}").status_code == 204  # cancels it: the queued one starts
    done = wait_run(api, b["id"])
    assert done["status"] == "done" and done["summary"]["steps"] == 2, done
    assert done["provenance"]["seeds"] == {"world.seed": 0} and done["provenance"]["wall_s"] >= 0
    assert api.delete(f"/runs/{b['id']}").status_code == 204
    assert api.get("/runs").json() == []


def test_a_queued_run_can_be_deleted_before_it_starts(api, small):
    long = {**small, "stop.max_steps": 13000, "stop.tol_v": 1e-12, "stop.tol_w": 1e-12}
    a = api.post("/runs", json={"overrides": long}).json()
    b = api.post("/runs", json={"overrides": {**small, "stop.max_steps": 2}}).json()
    assert api.delete(f"/runs/{b['id']}").status_code == 204
    assert api.get(f"/runs/{b['id']}").status_code == 404
    assert [r["id"] for r in api.get("/runs").json()] == [a["id"]]
    assert api.get("/runs/store").json()["queued"] == 0
    assert api.delete(f"/runs/{a['id']}").status_code == 204


def test_a_worker_process_that_dies_fails_its_run_and_the_next_run_gets_a_new_one(small):
    import multiprocessing
    import os
    import signal

    from app.runs import RunManager
    from dvs_core.scenarios import load_scenario

    long = load_scenario("plane").with_overrides(
        {**small, "stop.max_steps": 13000, "stop.tol_v": 1e-12, "stop.tol_w": 1e-12}
    )
    others = set(multiprocessing.active_children())  # the shared demo's workers, if any
    runs = RunManager(max_active=1)
    runs.start()
    try:
        cut = runs.submit(long)
        deadline = time.monotonic() + 120
        while runs.get(cut.id).step == 0:
            assert time.monotonic() < deadline, "the run did not step"
            time.sleep(0.05)
        (child,) = set(multiprocessing.active_children()) - others
        os.kill(child.pid, signal.SIGKILL)
        while runs.get(cut.id).status == "running":
            assert time.monotonic() < deadline, "the run was not marked"
            time.sleep(0.05)
        rec = runs.get(cut.id)
        assert rec.status == "failed" and "the worker process ended (exit code -9)" in rec.error, rec.error
        nxt = runs.submit(load_scenario("plane").with_overrides({**small, "stop.max_steps": 3}))
        while runs.get(nxt.id).status in ("queued", "running"):
            assert time.monotonic() < deadline, "the next run did not end"
            time.sleep(0.05)
        assert runs.get(nxt.id).status == "done" and runs.get(nxt.id).summary["steps"] == 3
        (again,) = set(multiprocessing.active_children()) - others
        assert again.pid != child.pid
    finally:
        runs.close(timeout=30.0)
    assert set(multiprocessing.active_children()) <= others  # closing ends its worker processes
