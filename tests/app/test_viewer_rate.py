"""The display does not cost the control loop: the engine publishes without making images, nobody
makes them while no browser is connected, and the 3-D scene is cheap for a software-WebGL client."""

from __future__ import annotations

import io
import json
import struct
import time

import numpy as np
import trimesh

from app.viewer import BACKGROUND_HALF, displayed, textured, unlit_glb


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
