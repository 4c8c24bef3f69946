"""A run shown again from its telemetry: the image the camera saw at a step, rendered anew, and the
run as a video made after it (the view's replay and its "Export video", ``GET /video.mp4``).

Display only, like the view's 3-D scene: the camera pose of step k is the telemetry's ground truth
T_c*c (T_wc = T_wc* T_c*c), rendered with the run's world and the lighting of step k; the estimator
is not involved.  What a run does not keep is said on screen rather than made up: the camera noise
is drawn anew (seeded by the step), and the error panel is the unregistered I − I* over the template
(the registration's error (32) needs that step's registration, which only :class:`VideoRecorder`,
recording as the run steps, has).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..geometry import make_pose, so3_exp
from .loop import ClosedLoop, render_at
from .overlay import U8, error_rgb
from .video import HISTORY, Encoder, Layout, compose, slot_of, wrapped

REPLAYED = "replayed: noise drawn anew, error I - I* unregistered"


def pose_at(sim: ClosedLoop, k: int) -> np.ndarray:
    """T_wc of step ``k`` (0 ≤ k < steps taken), from the telemetry's T_c*c (ground truth)."""
    steps = len(sim.telemetry)
    if not 0 <= k < steps:
        raise ValueError(f"step {k} is not in the run (steps 0 to {steps - 1})")
    row = sim.telemetry.arrays(k, k + 1)
    return sim.T_wc_ref @ make_pose(so3_exp(row["r_err"][0]), row["t_err"][0])


def image_at(sim: ClosedLoop, k: int) -> np.ndarray:
    """The image of step ``k`` rendered again from its recorded pose (noise seeded by ``k``)."""
    return render_at(sim.renderer, sim.scenario, pose_at(sim, k), k, np.random.default_rng(k)).image


def unregistered_error(sim: ClosedLoop, image: np.ndarray) -> U8:
    """I − I* over the template (its box and mask), unregistered, as an error image (black
    elsewhere): what the camera sees before, or without, a registration."""
    diff = np.asarray(image, np.float32) - np.asarray(sim.reference_frame.image, np.float32)
    inside = np.zeros(diff.shape[:2], dtype=bool)
    x0, y0, bw, bh = sim.feature_box
    inside[y0 : y0 + bh, x0 : x0 + bw] = sim.feature_mask()
    diff[~inside] = np.nan
    return error_rgb(diff)


def frame_steps(t: np.ndarray, fps: float) -> list[int]:
    """The steps a video at ``fps`` shows: the first step of each 1/fps slot of simulated time ``t``
    (s, :func:`slot_of`), and the last step."""
    slots = [slot_of(float(v), fps) for v in t]
    firsts = [k for k, slot in enumerate(slots) if k == 0 or slot != slots[k - 1]]
    return sorted({*firsts, len(t) - 1}) if len(t) else []


def replay_video(sim: ClosedLoop, path: Path, *, fps: float = 25.0) -> Encoder:
    """Write ``sim``'s run so far as a video (MP4 or GIF, :class:`Encoder`) from its telemetry;
    ValueError before step 0 or for a bad path or rate.  The encoder returned is closed."""
    tel = sim.telemetry.arrays()
    if not len(tel["t"]):
        raise ValueError("the run has no step yet: start it first")
    layout = Layout.of(sim, tel["t_err"][0])
    encoder = Encoder(path, layout.size, fps)
    steps = frame_steps(tel["t"], fps)
    try:
        for k in steps:
            image = image_at(sim, k)
            so_far = {name: tel[name][: k + 1] for name in HISTORY}
            last = k == steps[-1]
            status = [sim.phase if last else "running", *wrapped(REPLAYED)]
            error = unregistered_error(sim, image)
            encoder.send(compose(layout, image, error, so_far, status, error_title="I - I* (unregistered)"))
    finally:
        encoder.close()
    return encoder
