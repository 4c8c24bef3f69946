"""Side-by-side comparisons over REST: start → status → one figure and one CSV → delete; bad input is 422."""

from __future__ import annotations

import csv
import io
import time

import cv2
import numpy as np
import pytest


def wait_done(api, cid, timeout=120.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        c = api.get(f"/comparisons/{cid}").json()
        if c["status"] != "running":
            return c
        time.sleep(0.2)
    raise TimeoutError(f"comparison {cid} still running: {c}")


def test_comparison_from_start_to_figure_and_csv(api, demo, small):
    live_before = demo.engine.snapshot.k
    body = {
        "scenario": "plane",
        "overrides": {**small, "stop.max_steps": 8},
        "variants": [
            {"name": "planned", "overrides": {}},
            {"name": "proportional", "overrides": {"control.law": "proportional"}},
        ],
    }
    r = api.post("/comparisons", json=body)
    assert r.status_code == 202, r.text
    c = r.json()
    assert c["status"] == "running" and c["differs"] == ["control.law"]
    assert [v["name"] for v in c["variants"]] == ["planned", "proportional"]
    assert c["id"] in [x["id"] for x in api.get("/comparisons").json()]
    done = wait_done(api, c["id"])
    assert done["status"] == "done", done
    planned, prop = (v["summary"] for v in done["variants"])
    assert planned["steps"] == prop["steps"] == 8
    assert planned["initial_translation_mm"] == prop["initial_translation_mm"]  # the same start
    assert planned["final_translation_mm"] != prop["final_translation_mm"]  # one setting different

    fig = api.get(f"/comparisons/{c['id']}/figure.png")
    assert fig.status_code == 200 and fig.headers["content-type"] == "image/png"
    img = cv2.imdecode(np.frombuffer(fig.content, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape[0] > 500 and img.shape[1] > 900 and img.std() > 10
    text = api.get(f"/comparisons/{c['id']}/telemetry.csv")
    assert text.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(text.text)))
    assert [r["variant"] for r in rows] == ["planned"] * 8 + ["proportional"] * 8
    last = {r["variant"]: float(r["t_err_norm"]) * 1000.0 for r in rows if r["k"] == "7"}
    want = {"planned": planned["final_translation_mm"], "proportional": prop["final_translation_mm"]}
    assert last == pytest.approx(want, abs=1e-5)  # the CSV keeps 9 decimals of metres
    assert demo.engine.snapshot.k == live_before  # the live run was not touched

    assert api.delete(f"/comparisons/{c['id']}").status_code == 204
    assert api.get(f"/comparisons/{c['id']}").status_code == 404
    assert api.get(f"/comparisons/{c['id']}/figure.png").status_code == 404


def test_running_comparison_has_no_figure_and_can_be_cancelled(api, small):
    body = {
        "scenario": "plane",
        "overrides": {**small, "stop.max_steps": 10000},
        "variants": [{"name": "a"}, {"name": "b", "overrides": {"control.lam": 5.0}}],
    }
    c = api.post("/comparisons", json=body).json()
    r = api.get(f"/comparisons/{c['id']}/figure.png")
    assert r.status_code == 409 and "no result yet" in r.json()["detail"]
    assert api.get(f"/comparisons/{c['id']}/telemetry.csv").status_code == 409
    assert api.delete(f"/comparisons/{c['id']}").status_code == 204


def test_invalid_comparisons_are_422_naming_the_field(api):
    before = api.get("/comparisons").json()
    two = [{"name": "a"}, {"name": "b"}]
    r = api.post("/comparisons", json={"variants": [{"name": "a"}]})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "variants"]
    r = api.post(
        "/comparisons", json={"variants": [{"name": "a"}, {"name": "b", "overrides": {"control.lam": -1}}]}
    )
    d = r.json()["detail"][0]
    assert r.status_code == 422 and d["loc"] == ["body", "variants", 1, "overrides"]
    assert "variant 'b'" in d["msg"] and "control.lam" in d["msg"]
    r = api.post(
        "/comparisons",
        json={"variants": [{"name": "a"}, {"name": "b", "overrides": {"initial.rotation_deg": [0, 0, 9]}}]},
    )
    assert r.status_code == 422 and "same pose" in r.text
    r = api.post("/comparisons", json={"variants": [{"name": "a"}, {"name": "a"}]})
    assert r.status_code == 422 and "must differ" in r.text
    r = api.post("/comparisons", json={"scenario": "atlantis", "variants": two})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "scenario"]
    r = api.post("/comparisons", json={"overrides": {"no.such": 1}, "variants": two})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "overrides"]
    assert api.get("/comparisons/nope").status_code == 404
    assert api.get("/comparisons").json() == before  # nothing was started
