"""The display does not cost the control loop: the engine publishes without making images, nobody
makes them while no browser is connected, the 3-D scene is cheap for a software-WebGL client, and
while playing only the 3-D updates (at ``scene_hz``) make the page redraw its 3-D view."""

from __future__ import annotations

import io
import json
import struct
import time
from collections.abc import Callable

import numpy as np
import pytest
import trimesh

from app.browser import Browser, available
from app.viewer import BACKGROUND_HALF, SCENE_HZ, Viewer, displayed, textured, unlit_glb


def test_the_engine_publishes_without_making_views_and_nobody_makes_them_without_a_client(api, demo):
    viewer, eng = demo.viewer, demo.engine
    assert not viewer.server.get_clients()
    drawn = viewer._drawn_version
    api.post("/run/start")
    eng.wait(lambda s: s.k >= 4, timeout=60)
    time.sleep(2 * viewer.period)  # refresh ticks pass
    api.post("/run/pause")
    snap = eng.snapshot
    assert "views" not in snap.__dict__  # not made by the engine, nor by the idle view
    assert viewer._drawn_version == drawn  # no client: no scene, image or chart updates
    viewer.refresh()  # made on demand, by the reader
    assert "views" in snap.__dict__ and snap.views.current is not None
    assert viewer._drawn_version == snap.version
    assert len(viewer.plot_rms.data[0]) == snap.k


def _glb_json(glb: bytes) -> dict:
    magic, version, length = struct.unpack_from("<4sII", glb, 0)
    assert (magic, version, length) == (b"glTF", 2, len(glb))
    (n,) = struct.unpack_from("<I", glb, 12)
    assert n % 4 == 0
    return json.loads(glb[20 : 20 + n])


def test_the_3d_objects_are_sent_unlit_with_the_background_cropped(demo):
    objects = {name: (mesh, tex) for name, mesh, tex, _ in demo.engine.snapshot.scene.objects}
    mesh, tex = objects["background"]
    shown = displayed("background", mesh)
    assert np.abs(mesh.vertices[:, :2]).max() == 3.0  # the renderer's 6 m plane …
    assert np.abs(shown.vertices[:, :2]).max() == BACKGROUND_HALF  # … is drawn 2 m wide
    assert 0 < len(shown.faces) < len(mesh.faces)
    np.testing.assert_allclose(shown.visual.uv.max(axis=0), [4.0, 4.0])  # same texture scale: 6 at 3 m
    assert displayed("plane", objects["plane"][0]) is objects["plane"][0]
    glb = unlit_glb(textured(shown, tex))
    doc = _glb_json(glb)
    assert "KHR_materials_unlit" in doc["extensionsUsed"]
    assert all("KHR_materials_unlit" in m["extensions"] for m in doc["materials"])
    back = trimesh.load(io.BytesIO(glb), file_type="glb", force="mesh")  # still a valid GLB
    assert len(back.faces) == len(shown.faces)
    np.testing.assert_allclose(back.visual.uv, shown.visual.uv, atol=1e-6)


COUNT_REDRAWS = """(() => {  // counts the page's redraw requests: viser's client asks for 0.25 s of 3-D
  const m = window.__viserMutable;  // frames at every message window it cannot apply without one
  if (!m.__dvsCounted) {
    const request = m.requestRender;
    m.requestRender = () => { window.__redraws += 1; request(); };
    m.__dvsCounted = true;
  }
  window.__redraws = 0;
  window.__panels = 0;  // and the image panels' new pictures (each update is a new blob URL)
  new MutationObserver(ms => { window.__panels += ms.length; })
    .observe(document.body, {subtree: true, attributes: true, attributeFilter: ['src']});
  return true;
})()"""


def _watch(b: Browser, viewer: Viewer, seconds: float) -> tuple[int, int, dict[str, int], float]:
    """3-D redraws the page asked for, panel pictures it received, the updates the view sent, and
    the seconds that took (``seconds`` and the DevTools round trips)."""
    b.evaluate(COUNT_REDRAWS)
    n0, t0 = dict(viewer.sent), time.perf_counter()
    time.sleep(seconds)
    n1, t1 = dict(viewer.sent), time.perf_counter()
    redraws, panels = b.evaluate("window.__redraws"), b.evaluate("window.__panels")
    return redraws, panels, {k: n1[k] - n0[k] for k in n1}, t1 - t0


def _until(condition: Callable[[], bool], *, timeout: float) -> None:
    """Poll ``condition`` every 20 ms until it holds (AssertionError after ``timeout`` seconds): the
    view's thread sends at its own ticks, later than the engine's steps on a loaded machine."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"not within {timeout} s"
        time.sleep(0.02)


LASTING_HZ = 20.0  # a new step for every tick of the view (10 Hz); the budget then lasts 650 s
LASTING_STEPS = 13_000  # 320×240 pixels × steps within the served bound (1e9)
WATCH_PERIOD_S = 0.5  # the view's tick while the GUI-only updates are watched


@pytest.mark.skipif(available() is None, reason="chromium is not installed")
def test_while_playing_the_panels_follow_and_only_3d_updates_make_the_page_redraw(api, demo):
    """In a real Chromium: while the run plays, the status, the image panels and the charts (at
    ``view_hz``) change on the page without a 3-D redraw; the 3-D updates (at ``scene_hz``) ask for
    them."""
    viewer, eng = demo.viewer, demo.engine
    stop, period = eng.snapshot.scenario.stop, viewer.period
    with Browser(timeout=60) as b:
        b.open(demo.viewer_url)
        b.wait_for("document.body.innerText.includes('plane ·')")
        try:
            # the runs outlast the watches by construction: tolerances no run reaches, a budget at the
            # served bound, and at most LASTING_HZ steps a second (a run that ends sends every part at
            # once, the scene too)
            eng.call("update", {"stop.tol_v": 1e-12, "stop.tol_w": 1e-12, "stop.max_steps": LASTING_STEPS})
            eng.rate = LASTING_HZ
            viewer.scene_period = 3600.0  # the new run's scene goes at once, then none while playing
            api.post("/run/reset")
            api.post("/run/start")
            snap = eng.wait(lambda s: s.k >= 2, timeout=60)
            # the view has drawn the playing run up to that step (its scene went with its first tick)
            _until(lambda: (viewer._drawn_run, viewer._drawn_version) >= (snap.run, snap.version), timeout=30)
            # the view's ticks spaced so that the page applies each window before the next comes,
            # however loaded the machine: a page that falls behind drains its whole queue on a 3-D
            # frame (viser's client), and that redraw would say nothing of the GUI-only path
            viewer.period = WATCH_PERIOD_S
            time.sleep(WATCH_PERIOD_S)
            redraws, panels, sent, _ = _watch(b, viewer, 8 * WATCH_PERIOD_S)
            viewer.period = period
            assert eng.snapshot.playing, eng.snapshot.reason
            assert sent["scene"] == 0 and sent["images"] >= 3 and sent["plots"] >= 3, sent
            assert panels >= 3  # the I and error panels went on changing on the page …
            assert redraws == 0  # … and no window of it asked the 3-D view to redraw
            viewer.scene_period = 0.5  # from the next run on
            api.post("/run/reset")
            api.post("/run/start")
            redraws, _, sent, seconds = _watch(b, viewer, 3.0)
            assert eng.snapshot.playing, eng.snapshot.reason
            assert 3 <= sent["scene"] <= seconds / 0.5 + 1, (sent, seconds)
            assert redraws >= sent["scene"] - 1  # each 3-D update asks (its image, when decoded, too)
        finally:
            api.post("/run/pause")
            eng.rate = 0
            eng.call("update", {f"stop.{k}": v for k, v in stop.model_dump().items()})
            viewer.scene_period = 1.0 / SCENE_HZ
            viewer.period = period
