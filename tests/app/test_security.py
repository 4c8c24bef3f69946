"""Hardening of the live server on the real uvicorn + viser servers over loopback:
no file-system reach, no 5xx from hostile input, bounded bodies and answers, Host/Origin/token checks."""

from __future__ import annotations

import json
import threading
import time

import cv2
import httpx
import numpy as np
import pytest
import uvicorn
import viser
import websockets.sync.client as wsc
from websockets.exceptions import InvalidStatus

from app.api import create_app
from app.security import MAX_BODY, Policy
from dvs_core.scenarios import load_scenario
from dvs_core.world.textures import TEXTURES


def problems(r: httpx.Response) -> list[dict]:
    assert r.status_code == 422, r.text
    return r.json()["detail"]


# ------------------------------------------------------------------ 1. no file-system reach
@pytest.fixture(scope="module")
def image_file(tmp_path_factory) -> str:
    path = tmp_path_factory.mktemp("tex") / "secret.png"
    cv2.imwrite(str(path), np.full((64, 64, 3), 200, np.uint8))
    return str(path)


@pytest.mark.parametrize("where", ["scenario", "runs"])
def test_texture_paths_are_refused_the_same_whatever_exists(api, demo, image_file, where):
    before = demo.engine.snapshot
    answers = {}
    for name in (image_file, image_file + ".missing", "/etc/shadow", "/etc", "x" * 300):
        for overrides in ({"world.texture": name}, {"world": {"background_texture": name}}):
            if where == "scenario":
                r = api.put("/scenario", json={"name": "plane", "overrides": overrides})
            else:
                r = api.post("/runs", json={"scenario": "plane", "overrides": overrides})
            (item,) = problems(r)
            assert item["loc"] == ["body", "overrides"]
            assert f"choose from {', '.join(sorted(TEXTURES))}" in item["msg"]
            shown = name if len(name) <= 64 else name[:61] + "..."
            answers.setdefault(json.dumps(overrides).replace(json.dumps(name)[1:-1], "NAME"), set()).add(
                item["msg"].replace(shown, "NAME")
            )
    assert all(len(msgs) == 1 for msgs in answers.values()), answers  # no probe tells what exists
    assert demo.engine.snapshot.scenario == before.scenario and api.get("/runs").json() == []
    # a shipped name is fine, and a path stays a library / CLI feature
    assert (
        api.put("/scenario", json={"name": "plane", "overrides": {"world.texture": "marble"}}).status_code
        == 200
    )
    assert load_scenario("plane").with_overrides({"world.texture": image_file}).world.texture == image_file


def test_scenarios_are_named_from_the_shipped_set_only(api):
    for name in ("../../etc/passwd", "/work/x.yaml", "plane.yaml"):
        (item,) = problems(api.put("/scenario", json={"name": name}))
        assert item["loc"] == ["body", "name"] and "'paper-fig2-saddle'" in item["msg"]
    schema = api.get("/openapi.json").json()["components"]["schemas"]
    assert "plane" in schema["ScenarioChoice"]["properties"]["name"]["enum"]


# ------------------------------------------------------------------ 2. no 5xx from any input
@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity", "1e400"])
def test_non_finite_numbers_are_422_naming_the_field(api, token):
    headers = {"content-type": "application/json"}
    (item,) = problems(api.put("/gains", content=f'{{"lam": {token}}}', headers=headers))
    assert item["loc"] == ["body", "lam"] and item["type"] == "finite_number"
    (item,) = problems(api.put("/lighting", content=f'{{"spot_position": [{token}, 0, 0]}}', headers=headers))
    assert item["loc"][:2] == ["body", "spot_position"]
    body = f'{{"name": "plane", "overrides": {{"world.lighting.position": [0, {token}, 0]}}}}'
    (item,) = problems(api.put("/scenario", content=body, headers=headers))
    assert "world.lighting.position.1" in item["msg"]


def test_loose_input_is_refused_and_sections_share_the_scenario_ranges(api):
    (item,) = problems(api.post("/runs", json={"scenaro": "color"}))
    assert item["loc"] == ["body", "scenaro"] and item["type"] == "extra_forbidden"
    for key, value in (("assumed.u0", 5000), ("world.lighting.color_gain", [7, 7, 7]), ("camera.u0", -1e5)):
        (item,) = problems(api.put("/scenario", json={"name": "plane", "overrides": {key: value}}))
        assert key in item["msg"]
    for key, value, section in (
        ("assumed.u0", 4000, "calibration"),
        ("world.lighting.color_gain", [5, 5, 5], "lighting"),
    ):
        r = api.put("/scenario", json={"name": "plane", "overrides": {key: value}})
        assert r.status_code == 200, r.text
        assert api.get(f"/{section}").status_code == 200  # its reader accepts every value the scenario does
    (item,) = problems(api.put("/scenario", json={"name": "plane", "overrides": {"description": "d" * 2001}}))
    assert "description" in item["msg"] and "2000" in item["msg"]
    api.put("/scenario", json={"name": "plane"})


def test_the_cost_of_a_scenario_is_bounded_with_the_bound_in_the_422(api, demo):
    run = demo.engine.snapshot.run
    big = {"camera.width": 2048, "camera.height": 2048, "camera.au": 4000.0, "camera.av": 4000.0}
    (item,) = problems(api.put("/scenario", json={"name": "plane", "overrides": big}))
    assert "4194304 pixels is over the bound of 786432 pixels" in item["msg"]
    (item,) = problems(api.put("/scenario", json={"name": "plane", "overrides": {"stop.max_steps": 100000}}))
    assert "at most 13020 steps at this image size" in item["msg"]  # 320×240 × 13 020 ≤ 1e9
    assert demo.engine.snapshot.run == run  # nothing was built


def test_bodies_and_422_answers_are_bounded(api, demo):
    before = demo.engine.snapshot.scenario
    huge = json.dumps({f"k{i}": 0 for i in range(200_000)})
    r = api.put("/gains", content=huge, headers={"content-type": "application/json"})
    assert r.status_code == 413 and str(MAX_BODY) in r.json()["detail"]
    r = api.put("/scenario", json={"name": "plane", "overrides": {"description": "d" * 50_000_000}})
    assert r.status_code == 413
    many = json.dumps({f"k{i}": 0 for i in range(5000)})  # under the bound: 5000 unknown fields
    assert len(many) < MAX_BODY
    items = problems(api.put("/gains", content=many, headers={"content-type": "application/json"}))
    assert len(items) == 21 and items[-1]["msg"] == "and 4980 more problems"
    r = api.put("/gains", content=many, headers={"content-type": "application/json"})
    assert len(r.content) < 5000
    r = api.put("/gains", content="[" * 60_000, headers={"content-type": "application/json"})
    assert r.status_code == 400 and "parsing the body" in r.json()["detail"]  # not a RecursionError
    assert demo.engine.snapshot.scenario == before


def test_openapi_declares_every_content_type(api):
    paths = api.get("/openapi.json").json()["paths"]
    assert list(paths["/images/{which}.png"]["get"]["responses"]["200"]["content"]) == ["image/png"]
    assert list(paths["/runs/{run_id}/figures/{name}.png"]["get"]["responses"]["200"]["content"]) == [
        "image/png"
    ]
    assert set(paths["/telemetry"]["get"]["responses"]["200"]["content"]) == {"application/json", "text/csv"}
    put = paths["/gains"]["put"]["responses"]
    assert {"401", "403", "413", "415", "422", "429", "503"} <= set(put)


# ------------------------------------------------------------------ 4. only this machine's pages
def test_cross_site_and_rebinding_requests_are_refused(api, demo):
    port = demo.api_url.rsplit(":", 1)[1]
    form = {"content-type": "application/x-www-form-urlencoded"}
    r = api.post("/run/step", content="a=1", headers={**form, "origin": "http://evil.example"})
    assert r.status_code == 403 and "Origin" in r.json()["detail"]
    assert api.post("/run/step", content="a=1", headers=form).status_code == 415  # a form, no Origin
    assert api.post("/run/step", headers={"origin": "null"}).status_code == 403
    assert api.post("/run/step", headers={"sec-fetch-site": "cross-site"}).status_code == 403
    r = api.put("/gains", json={"lam": 5.0}, headers={"content-type": "text/plain"})
    assert r.status_code == 415
    for host in ("evil.example", f"evil.example:{port}", "127.0.0.1.evil.example"):
        r = api.get("/state", headers={"host": host})  # DNS rebinding: the page's own name in Host
        assert r.status_code == 403 and "Host" in r.json()["detail"]
        assert api.post("/run/step", headers={"host": host}).status_code == 403
    assert demo.engine.snapshot.k == 0  # none of them stepped the loop
    ok = {"origin": f"http://127.0.0.1:{port}"}
    assert api.post("/run/step", headers=ok).json()["step"] == 1  # this server's own page may
    assert api.get("/state", headers={"host": f"localhost:{port}"}).status_code == 200


def _serve(app, port: int) -> uvicorn.Server:
    server = uvicorn.Server(
        uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", lifespan="off")
    )
    threading.Thread(target=server.run, daemon=True).start()
    deadline = time.monotonic() + 20
    while not server.started:
        assert time.monotonic() < deadline
        time.sleep(0.02)
    return server


def test_token_is_required_when_configured(demo, port):
    app = create_app(demo.engine, demo.runs, demo.comparisons, policy=Policy.for_bind("127.0.0.1", "s3cret"))
    p = port()
    server = _serve(app, p)
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{p}", timeout=30) as c:
            r = c.get("/state")
            assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
            assert c.get("/state", headers={"authorization": "Bearer wrong"}).status_code == 401
            assert c.get("/state", headers={"authorization": "Bearer s3cret"}).status_code == 200
            assert c.get("/openapi.json").status_code == 200  # the docs stay readable
    finally:
        server.should_exit = True


def test_viser_websocket_checks_origin_and_host(demo):
    url = demo.viewer_url.replace("http", "ws")
    proto = [f"viser-v{viser.__version__}"]
    for headers in ({"Origin": "http://evil.example"}, {"Host": "evil.example"}):
        with pytest.raises(InvalidStatus) as err:
            wsc.connect(url, additional_headers=headers, subprotocols=proto, open_timeout=10).close()
        assert err.value.response.status_code == 403
    with wsc.connect(url, origin=demo.viewer_url, subprotocols=proto, open_timeout=10, max_size=None) as ws:
        assert ws.recv(timeout=10)  # the scene's messages
    assert httpx.get(demo.viewer_url, headers={"host": "evil.example"}).status_code == 403
    assert httpx.get(demo.viewer_url).status_code == 200
