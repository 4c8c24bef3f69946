"""``dvs run … --video``: the run's own images, with the view's overlays, written as MP4 (H.264) or
GIF and read back frame by frame; bad video options are one line and exit 2."""

from __future__ import annotations

from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pytest
from PIL import Image
from test_cli import dvs

from dvs_core.scenarios import load_scenario, small_images
from dvs_core.sim import Simulation
from dvs_core.sim.overlay import shrink, to_rgb8
from dvs_core.sim.replay import frame_steps, image_at, pose_at, replay_video
from dvs_core.sim.video import HOLD_S, PANEL_WIDTH, VideoRecorder

QUICK = {**small_images(275.0, 260.0), "stop.max_steps": 40}


def read_mp4(path: Path) -> tuple[tuple[int, int], float, list[np.ndarray]]:
    frames = imageio_ffmpeg.read_frames(str(path))
    meta = next(frames)
    w, h = meta["size"]
    return (w, h), meta["fps"], [np.frombuffer(f, np.uint8).reshape(h, w, 3) for f in frames]


def test_an_mp4_holds_the_runs_own_images_one_frame_per_period(tmp_path):
    sim = Simulation(load_scenario("plane").with_overrides(QUICK))
    fps = 20.0
    with VideoRecorder(sim, tmp_path / "run.mp4", fps=fps) as video:
        sim.run(progress=video)
    size, rate, frames = read_mp4(tmp_path / "run.mp4")
    assert size == video.size and size[0] % 16 == 0 and size[1] % 16 == 0
    assert rate == fps and len(frames) == video.frames
    # the first step of each 1/fps of simulated time, the last step, and the last frame held
    assert len(frames) == len(frame_steps(sim.telemetry.arrays()["t"], fps)) + round(HOLD_S * fps)
    last_image = shrink(to_rgb8(sim.current_frame.image), PANEL_WIDTH)[0]
    ph, pw = last_image.shape[:2]
    current_panel = frames[-1][:ph, pw : 2 * pw].astype(float)
    # the current panel is the last image (H.264 is lossy; the overlays cover a few per cent)
    assert np.median(np.abs(current_panel - last_image)) < 4
    first_ref = frames[0][:ph, :pw].astype(float)
    assert np.median(np.abs(first_ref - shrink(to_rgb8(sim.reference_frame.image), PANEL_WIDTH)[0])) < 4


def test_dvs_run_writes_a_gif_and_refuses_bad_video_options(tmp_path):
    sets = [a for k, v in QUICK.items() for a in ("--set", f"{k}={v}")]
    gif = tmp_path / "clips" / "run.gif"
    proc = dvs("run", "plane", *sets, "--quiet", "--out", str(tmp_path / "run"), "--video", str(gif))
    assert proc.returncode in (0, 1), proc.stderr  # converged or not within 40 steps: a video either way
    assert f"video: {gif} (" in proc.stdout
    with Image.open(gif) as im:
        assert im.size[0] == 3 * PANEL_WIDTH and im.n_frames > round(HOLD_S * 25)
    for args, message in (
        (["--video", str(tmp_path / "run.avi")], "the file must end in .mp4 or .gif"),
        (["--video", str(tmp_path / "a.mp4"), "--fps", "0"], "--fps must be in (0, 60]"),
        (["--video", str(tmp_path / "clips")], "is a folder"),
    ):
        proc = dvs("run", "plane", *sets, "--quiet", *args)
        assert proc.returncode == 2 and message in proc.stderr, proc.stderr
        assert proc.stderr.count("\n") == 1
    assert not (tmp_path / "a.mp4").exists()


def test_a_replay_renders_each_step_again_from_its_recorded_pose(tmp_path):
    sc = load_scenario("plane").with_overrides({**QUICK, "world.noise_sigma": 0.0, "stop.max_steps": 12})
    sim = Simulation(sc)
    poses, images = [], []
    while sim.active:
        poses.append(sim.robot.T_wc.copy())
        sim.step()
        images.append(sim.current_frame.image.copy())
    for k in (0, len(poses) // 2, len(poses) - 1):
        np.testing.assert_allclose(pose_at(sim, k), poses[k], atol=1e-9)  # T_wc* T_c*c, from θu and t
        again = image_at(sim, k)
        # the same pose up to the round trip through θu (float64 ulps): the same image but for a
        # few pixels whose rounding to a grey level flips
        diff = np.abs(np.asarray(again, float) - np.asarray(images[k], float))
        assert np.mean(diff > 0.5) < 0.02 and diff.max() <= 2.0, (k, np.mean(diff > 0.5), diff.max())
    with pytest.raises(ValueError, match=r"step 12 is not in the run \(steps 0 to 11\)"):
        pose_at(sim, 12)
    encoder = replay_video(sim, tmp_path / "replay.mp4", fps=20.0)
    _, _, frames = read_mp4(tmp_path / "replay.mp4")
    steps = frame_steps(sim.telemetry.arrays()["t"], 20.0)
    assert len(frames) == encoder.frames == len(steps) + round(HOLD_S * 20.0)
