"""Headless Chromium: the Replay folder of a paused run.  A real click on the slider's track shows
that step (the status line says so), ▶ steps forward, and "Export video (MP4)" downloads the run's
video into the browser's download folder."""

from __future__ import annotations

import time

import imageio_ffmpeg
import pytest

from app.browser import Browser, available

if available() is None:
    pytest.skip(
        "CHROMIUM IS NOT INSTALLED: the browser test did not run (apt-get install chromium; .ci/run does)",
        allow_module_level=True,
    )

STEPS = 30
FOLDER = "Replay: step slider, slow motion, video"
TRACK = "document.querySelector('.mantine-Slider-track')"


def test_the_replay_slider_and_the_video_export_in_the_browser(api, demo, tmp_path):
    for _ in range(STEPS):
        assert api.post("/run/step").status_code == 200
    panel = demo.viewer.replay
    with Browser(width=1400, height=900, timeout=120) as b:
        b.send("Browser.setDownloadBehavior", behavior="allow", downloadPath=str(tmp_path))
        b.open(demo.viewer_url)
        b.wait_for(f"document.body.innerText.includes('step {STEPS} ')")
        b.fold(FOLDER, "Export video (MP4)", shown=True)
        x0, y = b.centre(TRACK)
        width = b.evaluate(f"{TRACK}.getBoundingClientRect().width")
        left = x0 - width / 2
        x = left + width / 3  # a third of the way: step ≈ (STEPS - 1) / 3
        for kind in ("mousePressed", "mouseReleased"):
            b.send("Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left", clickCount=1)
        deadline = time.monotonic() + 60
        while panel.snapshot is None:
            assert time.monotonic() < deadline, "the click on the slider replayed no step"
            time.sleep(0.1)
        k = panel.snapshot.k
        assert abs(k - (STEPS - 1) / 3) <= 2, k
        b.wait_for(f"document.body.innerText.includes('replay of step {k} of {STEPS - 1}')", timeout=60)
        b.click_text("button", "▶")
        b.wait_for(f"document.body.innerText.includes('replay of step {k + 1} of {STEPS - 1}')", timeout=60)

        b.click_text("button", "Export video (MP4)")
        deadline = time.monotonic() + 120
        while not [p for p in tmp_path.glob("*.mp4")]:
            assert time.monotonic() < deadline, "no video was downloaded"
            time.sleep(0.2)
        (video,) = tmp_path.glob("*.mp4")
        assert video.name == f"plane-step{STEPS - 1}.mp4"
        time.sleep(0.5)  # the download is renamed from its temporary name once whole
        frames = imageio_ffmpeg.read_frames(str(video))
        assert next(frames)["fps"] == 25.0 and sum(1 for _ in frames) > 25
