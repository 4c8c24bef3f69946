"""Scripted (headless) runs over REST: start → status → telemetry → figures → delete; limits."""

from __future__ import annotations

import time

import cv2
import numpy as np


def wait_run(api, run_id, timeout=90.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        r = api.get(f"/runs/{run_id}").json()
        if r["status"] != "running":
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


def test_limits_on_concurrent_and_stored_runs(api, small):
    """The test demo allows 1 concurrent run and 2 stored results."""
    r = api.post("/runs", json={"overrides": {**small, "stop.max_steps": 100000}})
    assert r.status_code == 422 and "at most 13020 steps at this image size" in r.json()["detail"][0]["msg"]
    long = {**small, "stop.max_steps": 13000}  # pixels × steps ≤ 1e9: 320 × 240 × 13 000 ≈ 1.0e9
    a = api.post("/runs", json={"overrides": long}).json()
    r = api.post("/runs", json={"overrides": long})
    assert r.status_code == 429 and "limit 1" in r.json()["detail"]
    assert api.get(f"/runs/{a['id']}/telemetry").status_code == 409  # no result while running
    assert api.delete(f"/runs/{a['id']}").status_code == 204  # cancels it
    short = {**small, "stop.max_steps": 2}
    ids = []
    for _ in range(2):
        deadline = time.monotonic() + 30
        while (r := api.post("/runs", json={"overrides": short})).status_code == 429:
            assert time.monotonic() < deadline  # the cancelled run's worker is still winding down
            time.sleep(0.1)
        ids.append(r.json()["id"])
        assert wait_run(api, ids[-1])["summary"]["steps"] == 2
    r = api.post("/runs", json={"overrides": short})
    detail = r.json()["detail"]
    assert r.status_code == 409 and "limit 2" in detail and "--max-stored" in detail and "DELETE" in detail
    for i in ids:
        assert api.delete(f"/runs/{i}").status_code == 204
