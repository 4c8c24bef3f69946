"""A real headless Chromium opens the viser view and a run goes.

Client side: the page connects (the server sees the client), receives the GUI (the status line),
starts the run with its Start button and draws a non-blank WebGL canvas.  Server side: the scene
has the expected nodes.  The screenshot is kept as artifacts/browser.png.
"""

from __future__ import annotations

import json
import time

import cv2
import numpy as np
import pytest

from app.browser import Browser, available
from app.viewer import NODES

if available() is None:
    pytest.skip(
        "CHROMIUM IS NOT INSTALLED: the browser test did not run (apt-get install chromium; .ci/run does)",
        allow_module_level=True,
    )


CLICK_START = """(() => {
  const b = [...document.querySelectorAll('button')].find(x => x.innerText.trim() === 'Start');
  if (b) b.click();
  return b !== undefined;
})()"""


def test_view_in_a_real_browser(api, demo, artifacts):
    server = demo.viewer.server
    with Browser(timeout=60) as b:
        b.open(demo.viewer_url)
        deadline = time.monotonic() + 60
        while not server.get_clients():
            assert time.monotonic() < deadline, "the page never connected"
            time.sleep(0.1)
        b.wait_for("document.body.innerText.includes('plane ·')")  # our status line arrived
        b.wait_for("document.querySelectorAll('canvas').length > 0")
        assert api.get("/state").json()["playing"] is False
        assert b.evaluate(CLICK_START)  # the page's Start button drives the engine
        demo.engine.wait(lambda s: s.playing, timeout=30)
        step = api.get("/state").json()["step"]
        # the loop keeps running with the page open (the first step may compile the kernels: a fresh
        # clone has no numba cache yet)
        demo.engine.wait(lambda s: s.k > step + 1, timeout=90)
        time.sleep(3.0)  # let textures and images arrive and the scene render
        shot = b.screenshot()
    api.post("/run/pause")
    (artifacts / "browser.png").write_bytes(shot)
    img = cv2.imdecode(np.frombuffer(shot, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape[:2] == (800, 1280)
    scene = img[200:, 350:850]  # the 3-D canvas: right of the notification, left of the control panel
    assert scene.std() > 10, f"the 3-D view looks blank (pixel std {scene.std():.1f})"
    names = set(server.scene._handle_from_node_name)  # viser keeps no public node list
    for node in (*NODES, "/world/plane", "/world/background"):
        assert node in names, node
    assert len(demo.viewer.trajectory.points) >= 1  # one node, its points replaced in place


SCENE_NODES = "JSON.stringify(Object.keys(window.__viserSceneTree.getState()))"  # viser's E2E shim
CHART_LENGTHS = """JSON.stringify(Object.values(window.__viserTestpoints.uplots)
  .map(u => u.chart.data[0].length))"""


def _client_nodes(b: Browser) -> set[str]:
    return set(json.loads(b.evaluate(SCENE_NODES) or "[]"))


def test_switching_scenario_in_a_real_browser_replaces_the_object(api, demo):
    """The page's own scene tree: after a switch the old object's node is gone, the new one is there,
    the charts are cleared and the status line names the new scenario with no "nan"."""
    with Browser(timeout=60) as b:
        b.open(demo.viewer_url)
        b.wait_for("document.body.innerText.includes('plane ·')")
        b.wait_for(f"{SCENE_NODES}.includes('/world/plane')")
        for _ in range(3):
            api.post("/run/step")
        b.wait_for(f"{CHART_LENGTHS} === '[3,3,3,3,3]'")
        try:
            assert api.put("/scenario", json={"name": "paper-fig2-saddle"}).status_code == 200
            b.wait_for(f"{SCENE_NODES}.includes('/world/saddle')")
            b.wait_for("document.body.innerText.includes('paper-fig2-saddle ·')")
            time.sleep(0.5)  # a stale node would arrive with the new one: give it time to show
            nodes = _client_nodes(b)
            assert "/world/plane" not in nodes, sorted(nodes)
            assert {"/world/saddle", "/world/background", *NODES} <= nodes
            b.wait_for(f"{CHART_LENGTHS} === '[1,1,1,1,1]'")  # cleared, sent after the new meshes
            text = b.evaluate("document.body.innerText")
            assert "nan" not in text.lower() and "‖εv‖ —" in text
        finally:
            api.put("/scenario", json={"name": "plane"})
        b.wait_for(f"{SCENE_NODES}.includes('/world/plane')")
        assert "/world/saddle" not in _client_nodes(b)
