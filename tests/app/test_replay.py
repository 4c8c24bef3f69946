"""The live run replayed from its telemetry: the view's Replay folder driven over
the real websocket shows a past step (its pose, its image rendered again, the paths up to it) and
gives way to the live run when that changes; ``GET /video.mp4`` is the run as a video."""

from __future__ import annotations

import imageio_ffmpeg
import numpy as np
from test_viewer_messages import send, until, viewer_socket

from app import replay_view
from dvs_core.sim.replay import frame_steps, pose_at
from dvs_core.sim.video import HOLD_S

STEPS = 12


def steps(api, n: int = STEPS) -> None:
    for _ in range(n):
        assert api.post("/run/step").status_code == 200


def test_the_video_of_the_live_run_is_its_telemetry_frame_by_frame(api, demo, tmp_path, monkeypatch):
    r = api.get("/video.mp4")
    assert (r.status_code, r.json()["detail"]) == (409, "the run has no step yet: start it first")
    steps(api)
    r = api.get("/video.mp4", params={"fps": 20})
    assert r.status_code == 200 and r.headers["content-type"] == "video/mp4"
    (tmp_path / "run.mp4").write_bytes(r.content)
    frames = imageio_ffmpeg.read_frames(str(tmp_path / "run.mp4"))
    meta = next(frames)
    t = demo.engine.snapshot.telemetry()["t"]
    assert sum(1 for _ in frames) == len(frame_steps(t, 20)) + round(HOLD_S * 20)
    assert meta["size"][0] % 16 == 0
    gif = api.get("/video.gif", params={"fps": 10})
    assert gif.status_code == 200 and gif.content[:6] == b"GIF89a"
    bad = api.get("/video.mp4", params={"fps": 0})
    assert bad.status_code == 422 and "fps" in str(bad.json())
    monkeypatch.setattr(replay_view, "MAX_FRAMES", 5)  # a long run, without stepping one
    long = api.get("/video.mp4", params={"fps": 60})
    assert long.status_code == 422 and "at most 5: fps ≤" in long.json()["detail"][0]["msg"]


def test_a_playing_run_is_not_replayed(api, demo, lasting):
    assert api.post("/run/start").status_code == 200
    demo.engine.wait(lambda s: s.k > 2 and s.playing, timeout=60)
    r = api.get("/video.mp4")
    playing = "the run is playing: pause it (or let it end) to replay it"
    assert (r.status_code, r.json()["detail"]) == (409, playing)


def test_the_replay_slider_shows_a_past_step_until_the_run_changes(api, demo):
    viewer, engine = demo.viewer, demo.engine
    panel = viewer.replay
    steps(api)
    viewer.refresh()
    assert not panel.slider.disabled and panel.slider.max == STEPS - 1
    k = 4
    with viewer_socket(demo) as ws:
        send(ws, "GuiUpdateMessage", uuid=panel.slider._impl.uuid, updates={"value": k})  # the user drags
        until(lambda: panel.snapshot is not None and panel.snapshot.k == k, "step 4 replayed")
        viewer.refresh()
        T = engine.replay(lambda sim: pose_at(sim, k))
        np.testing.assert_allclose(viewer.frustum.position, T[:3, 3])  # the camera where it was
        assert f"replay of step {k} of {STEPS - 1}" in viewer.controls.status.content
        assert len(viewer.trajectory.points) == k + 1  # the path up to step 4, then the camera
        send(ws, "GuiUpdateMessage", uuid=panel.buttons._impl.uuid, updates={"value": "▶"})
        until(lambda: panel.snapshot is not None and panel.snapshot.k == k + 1, "one step forward")
        send(ws, "GuiUpdateMessage", uuid=panel.buttons._impl.uuid, updates={"value": "Play"})
        until(lambda: panel.snapshot is not None and panel.snapshot.k == STEPS - 1, "Play reaches the end")
        until(lambda: not panel.playing, "Play stops at the last step")
        steps(api, 1)  # the live run moves on: the view shows it again
        viewer.refresh()
        assert panel.snapshot is None and f"step {STEPS + 1}" in viewer.controls.status.content
        np.testing.assert_allclose(viewer.frustum.position, engine.snapshot.T_wc[:3, 3])
