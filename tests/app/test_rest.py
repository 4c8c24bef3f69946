"""REST API against the real uvicorn server of a running demonstrator (loopback, httpx)."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from dvs_core.sim.telemetry import FIELDS, columns


def wait_state(api, pred, timeout=60.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        s = api.get("/state").json()
        if pred(s):
            return s
        time.sleep(0.05)
    raise TimeoutError(f"state never satisfied the condition; last {s}")


def decode(resp) -> np.ndarray:
    assert resp.status_code == 200, resp.text
    assert resp.headers["content-type"] == "image/png"
    return cv2.imdecode(np.frombuffer(resp.content, np.uint8), cv2.IMREAD_COLOR)


def test_run_controls_step_start_pause_reset(api):
    s = api.get("/state").json()
    assert (s["phase"], s["step"], s["playing"]) == ("ready", 0, False)
    s = api.post("/run/step").json()
    assert (s["phase"], s["step"], s["playing"]) == ("running", 1, False)
    assert all(e is not None for e in s["eps"]) and s["eps_v_norm"] > 0
    assert api.post("/run/start").json()["playing"] is True
    s = wait_state(api, lambda s: s["step"] >= 4)
    assert s["hz"] > 0
    paused = api.post("/run/pause").json()
    assert paused["playing"] is False
    time.sleep(0.5)
    assert api.get("/state").json()["step"] == paused["step"]  # nothing runs while paused
    s = api.post("/run/reset").json()
    assert (s["phase"], s["step"]) == ("ready", 0)
    assert api.post("/run/jump").status_code == 422


def test_gains_put_get_and_gui_shows_it(api, demo):
    before = api.get("/gains").json()
    r = api.put("/gains", json={"lam": 7.5, "lambda_v": 0.8})
    assert r.status_code == 200, r.text
    assert r.json() == {**before, "lam": 7.5, "lambda_v": 0.8}
    assert api.get("/gains").json() == r.json()
    assert demo.engine.snapshot.scenario.control.lam == 7.5
    demo.viewer.refresh()  # what the refresh thread does at 10 Hz, done now
    assert demo.viewer.controls.value("gains", "lam") == pytest.approx(7.5)
    assert demo.viewer.controls.value("gains", "lambda_v") == pytest.approx(0.8)


def test_gui_change_shows_in_rest(api, demo):
    demo.viewer.controls.set_value("gains", "gamma", 3.25)  # as if a user typed it
    wait = time.monotonic() + 10
    while api.get("/gains").json()["gamma"] != 3.25 and time.monotonic() < wait:
        time.sleep(0.02)
    assert api.get("/gains").json()["gamma"] == 3.25
    demo.viewer.controls.set_value("method", "law", "proportional")  # a non-live change: new run
    wait_state(api, lambda s: s["phase"] == "ready")
    deadline = time.monotonic() + 10
    while api.get("/method").json()["law"] != "proportional" and time.monotonic() < deadline:
        time.sleep(0.02)
    assert api.get("/method").json()["law"] == "proportional"
    assert api.get("/gains").json()["gamma"] == 3.25  # the live change survived the reset
    assert api.put("/method", json={"law": "planned"}).json()["law"] == "planned"


@pytest.mark.parametrize(
    ("path", "body", "field", "allowed"),
    [
        ("/gains", {"lam": -1}, "lam", "0 < value ≤ 100"),
        ("/gains", {"gamma": 5000}, "gamma", "0 ≤ value ≤ 1000"),
        ("/calibration", {"au": 5}, "au", "10 < value ≤ 10000"),
        ("/lighting", {"color_gain": [1, 9, 1]}, "color_gain", "0 ≤ value ≤ 5"),
        ("/lighting", {"bias": 300}, "bias", "-255 ≤ value ≤ 255"),
        ("/method", {"error": "bogus"}, "error", "one of nonmetric, modified, plane, pose"),
    ],
)
def test_invalid_settings_are_422_naming_field_and_range(api, demo, path, body, field, allowed):
    api.post("/run/step")
    before = demo.engine.snapshot
    r = api.put(path, json=body)
    assert r.status_code == 422
    item = r.json()["detail"][0]
    assert field in item["loc"] and item["allowed"] == allowed
    after = demo.engine.snapshot
    assert after.scenario == before.scenario and after.k == before.k and after.run == before.run


def test_invalid_requests_do_not_disturb_a_running_loop(api, demo):
    api.put("/gains", json={"lam": 10.0})
    api.post("/run/start")
    k0 = wait_state(api, lambda s: s["step"] >= 2)["step"]
    for body in ({"lam": 0}, {"nope": 1}, {"lambda_w": "fast"}):
        assert api.put("/gains", json=body).status_code == 422
    r = api.put("/scenario", json={"name": "no-such-scenario"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "name"]
    assert "'paper-fig2-saddle'" in r.json()["detail"][0]["msg"]  # the shipped names
    r = api.put("/scenario", json={"name": "plane", "overrides": {"control.lam": -2}})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "overrides"]
    assert "control.lam" in r.json()["detail"][0]["msg"]
    s = wait_state(api, lambda s: s["step"] >= k0 + 2)
    assert s["playing"] and s["phase"] == "running" and api.get("/gains").json()["lam"] == 10.0
    api.post("/run/pause")


def test_calibration_and_lighting_are_live(api, demo):
    api.post("/run/step")
    cal = api.put("/calibration", json={"au": 300.0, "v0": 100.0}).json()
    assert cal["au"] == 300.0 and cal["v0"] == 100.0 and cal["u0"] == pytest.approx(159.5)  # centre
    assert api.get("/state").json()["step"] == 1  # live: no reset
    api.put("/calibration", json={"au": 275.0, "v0": 119.5})
    dark = decode(api.get("/images/current.png", params={"overlay": False})).astype(float).mean()
    li = api.put("/lighting", json={"gain": 1.5, "spot": True, "spot_strength": 0.0}).json()
    assert li["gain"] == 1.5 and li["spot"] is True
    assert demo.engine.snapshot.scenario.world.lighting.spot.strength == 0.0
    api.post("/run/step")
    bright = decode(api.get("/images/current.png", params={"overlay": False})).astype(float).mean()
    assert 1.3 < bright / dark < 1.6  # the next rendered image is ×1.5 brighter (some pixels saturate)
    assert api.put("/lighting", json={"gain": 1.0, "spot": False}).json()["spot"] is False


def test_scenario_get_and_select(api, demo):
    info = api.get("/scenario").json()
    assert info["name"] == "plane" and {"plane", "paper-fig2-saddle"} <= set(info["available"])
    assert info["scenario"]["camera"]["width"] == 320
    api.post("/run/step")
    run = demo.engine.snapshot.run
    r = api.put("/scenario", json={"name": "plane", "overrides": {"stop.max_steps": 7}})
    assert r.status_code == 200, r.text
    sc = r.json()["scenario"]
    assert sc["stop"]["max_steps"] == 7 and sc["camera"]["width"] == 320  # the session's --set kept
    assert demo.engine.snapshot.run == run + 1 and api.get("/state").json()["step"] == 0
    api.post("/run/start")
    s = wait_state(api, lambda s: s["phase"] != "running" and s["step"] > 0)
    assert (s["phase"], s["step"]) == ("budget", 7) and "budget" in s["reason"]
    api.put("/scenario", json={"name": "plane"})


def test_telemetry_json_and_csv(api):
    for _ in range(4):
        api.post("/run/step")
    t = api.get("/telemetry").json()
    assert t["k"] == [0, 1, 2, 3] and t["next"] == 4
    assert set(t["data"]) == set(FIELDS)
    assert len(t["data"]["eps"]) == 4 and len(t["data"]["eps"][0]) == 6
    assert t["data"]["t"] == pytest.approx([0.0, 0.01, 0.02, 0.03])
    t2 = api.get("/telemetry", params={"since": 2}).json()
    assert t2["k"] == [2, 3] and t2["data"]["rms"] == t["data"]["rms"][2:]
    for r in (api.get("/telemetry?format=csv"), api.get("/telemetry", headers={"Accept": "text/csv"})):
        assert r.headers["content-type"].startswith("text/csv")
        lines = r.text.strip().splitlines()
        assert lines[0].split(",") == ["k", *columns()] and len(lines) == 5
        assert float(lines[3].split(",")[columns().index("rms") + 1]) == pytest.approx(t["data"]["rms"][2])
    r = api.get("/telemetry", params={"since": -1})
    assert r.status_code == 422 and "since" in r.json()["detail"][0]["loc"]


def test_images(api):
    assert api.get("/images/current.png").status_code == 404  # before the first step
    ref = decode(api.get("/images/reference.png"))
    assert ref.shape == (240, 320, 3)
    api.post("/run/step")
    for which in ("current", "error"):
        img = decode(api.get(f"/images/{which}.png"))
        assert img.shape == (240, 320, 3) and img.std() > 5
    raw = decode(api.get("/images/reference.png", params={"overlay": False}))
    yellow = (ref[:, :, 0] < 60) & (ref[:, :, 1] > 180) & (ref[:, :, 2] > 230)  # BGR: the template box
    assert (
        yellow.sum() > 200 and not ((raw[:, :, 0] < 60) & (raw[:, :, 2] > 230) & (raw[:, :, 1] > 180)).any()
    )
    assert api.get("/images/depth.png").status_code == 422


def test_openapi_documents_every_endpoint(api):
    paths = api.get("/openapi.json").json()["paths"]
    for p in (
        "/state",
        "/gains",
        "/calibration",
        "/lighting",
        "/method",
        "/scenario",
        "/run/{action}",
        "/telemetry",
        "/images/{which}.png",
        "/runs",
        "/runs/{run_id}",
        "/runs/{run_id}/telemetry",
        "/runs/{run_id}/figures/{name}.png",
    ):
        assert p in paths, p
    assert api.get("/docs").status_code == 200


def test_openapi_groups_every_endpoint_under_one_tag(api):
    doc = api.get("/openapi.json").json()
    groups = [t["name"] for t in doc["tags"]]
    assert groups == ["live run", "settings", "scripted runs", "lessons", "comparisons"]
    tags = {(path, verb): op.get("tags") for path, ops in doc["paths"].items() for verb, op in ops.items()}
    assert all(t is not None and len(t) == 1 and t[0] in groups for t in tags.values()), tags
    assert tags["/run/{action}", "post"] == ["live run"] and tags["/gains", "put"] == ["settings"]
    assert tags["/runs/{run_id}", "delete"] == ["scripted runs"] and tags["/lessons", "get"] == ["lessons"]


def test_photometric_method_over_rest_and_in_the_gui(api, demo):
    """``method`` selects photometric visual servoing: a new run of that method, stepped, imaged and
    retuned live over REST, and shown in the GUI's Method folder; a bad value is a 422 naming it."""
    try:
        r = api.put("/method", json={"method": "photometric", "photometric_law": "levenberg_marquardt"})
        assert r.status_code == 200, r.text
        assert (r.json()["method"], r.json()["photometric_law"]) == ("photometric", "levenberg_marquardt")
        assert demo.engine.snapshot.scenario.method == "photometric"
        s = api.post("/run/step").json()
        assert (s["phase"], s["step"]) == ("running", 1)
        assert s["eps_v_norm"] > 0  # ε holds the law's step δ = −ξ/λ
        error = decode(api.get("/images/error.png"))
        assert error[12:-12, 12:-12].std() > 5  # I − I* over the whole image but its border
        r = api.put("/gains", json={"photometric_gain": 20.0})  # live: the run goes on
        assert r.status_code == 200, r.text
        assert api.post("/run/step").json()["step"] == 2
        assert demo.engine.snapshot.scenario.photometric.gain == 20.0
        demo.viewer.refresh()
        assert demo.viewer.controls.value("method", "method") == "photometric"
        bad = api.put("/method", json={"method": "bogus"})
        assert bad.status_code == 422 and "method" in bad.json()["detail"][0]["loc"]
    finally:
        api.put("/method", json={"method": "dvs"})
        api.put("/gains", json={"photometric_gain": 30.0})
