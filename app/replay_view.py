"""The View tab's Replay folder: a paused or finished run shown again, step by step, from its
telemetry — a time slider, step back and forward, slow-motion play — and exported as a video.

A replayed step is drawn by the view's own code from a snapshot of that step
(:func:`replay_snapshot`): the current camera at the step's recorded pose, its image rendered again
(dvs_core.sim.replay: noise drawn anew, the error panel the unregistered I − I*), the trajectory,
the paths of p* and the charts up to the step.  The robot's links are not in the telemetry: the arm
is hidden while replaying.  The replay ends (the view shows the live run again) on "Live", and by
itself when the live run changes (Start, Step, Reset, a scenario).  "Export video" sends the run as
an MP4 to the page that asked (``GET /video.mp4`` gives the same file).
"""

from __future__ import annotations

import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import viser
from viser._gui_api import GuiApi

from dvs_core.sim import ClosedLoop
from dvs_core.sim.overlay import to_rgb8
from dvs_core.sim.replay import image_at, pose_at, replay_video, unregistered_error

from .engine import Engine, Snapshot, Views, ViewSource

SPEEDS = {"×0.1": 0.1, "×0.25": 0.25, "×0.5": 0.5, "×1": 1.0}  # of simulated time
PLAY_PERIOD_S = 0.1  # a replayed frame this often while playing
VIDEO_FPS = 25.0
MAX_FRAMES = 750  # a video's frames (30 s at 25 fps): its export holds the engine
HINT = (
    "Show the run again from its telemetry: drag the slider, step with ◀ ▶, Play in slow motion (Play "
    "again pauses). The images are rendered again at the recorded poses (new noise; the error panel "
    "is the unregistered I − I*). Live, or any change to the run, returns to the live view."
)


class SliderPlay:
    """◀ / Play / ▶ under a step slider whose own callback draws the step (a comparison's): ◀ ▶ move
    it one step, Play moves it ``steps_per_frame()`` steps every PLAY_PERIOD_S to its end (Play
    again pauses).  ``remove()`` stops it and removes the buttons."""

    def __init__(self, gui: viser.GuiApi, slider: viser.GuiSliderHandle, steps_per_frame: Callable[[], int]):
        self.slider, self._steps = slider, steps_per_frame
        self.buttons = gui.add_button_group("Replay", ("◀", "Play", "▶"))
        self._playing = threading.Event()
        self.buttons.on_click(lambda ev: self._press(ev.target.value))

    @property
    def playing(self) -> bool:
        return self._playing.is_set()

    def _move(self, k: int) -> None:
        # a value set here calls the slider's callback, which draws the step
        self.slider.value = min(max(k, int(self.slider.min)), int(self.slider.max))  # type: ignore[misc]

    def _press(self, button: str) -> None:
        if button != "Play":
            self._playing.clear()
            self._move(int(self.slider.value) + (1 if button == "▶" else -1))
        elif self._playing.is_set():
            self._playing.clear()
        else:
            self._playing.set()
            if int(self.slider.value) >= int(self.slider.max):
                self._move(0)  # from the start again
            threading.Thread(target=self._play, name="dvs-slider-play", daemon=True).start()

    def _play(self) -> None:
        while self._playing.is_set() and int(self.slider.value) < int(self.slider.max):
            t0 = time.perf_counter()
            self._move(int(self.slider.value) + self._steps())
            time.sleep(max(0.0, PLAY_PERIOD_S - (time.perf_counter() - t0)))
        self._playing.clear()

    def remove(self) -> None:
        self._playing.clear()
        self.buttons.remove()


class TooLong(ValueError):
    """A video that would exceed MAX_FRAMES: the message names the highest rate that fits."""


def video_bytes(engine: Engine, fmt: str = "mp4", fps: float = VIDEO_FPS) -> bytes:
    """The live run so far as a video (MP4 or GIF) made from its telemetry; ValueError before its
    first step or while it plays, :class:`TooLong` beyond MAX_FRAMES at ``fps``."""
    snap = engine.snapshot
    if snap.k == 0:
        raise ValueError("the run has no step yet: start it first")
    frames = int(np.floor(snap.t * fps)) + 2  # a frame per 1/fps slot, and the last step's
    if frames > MAX_FRAMES:
        top = np.floor(10 * (MAX_FRAMES - 2) / max(snap.t, 1e-9)) / 10
        raise TooLong(
            f"{fps:g} fps gives {frames} frames for {snap.t:.1f} s; at most {MAX_FRAMES}: fps ≤ {top:g}"
        )
    with tempfile.TemporaryDirectory(prefix="dvs-video-") as folder:
        path = Path(folder) / f"run.{fmt}"
        engine.replay(lambda sim: replay_video(sim, path, fps=fps))
        return path.read_bytes()


def replay_snapshot(
    snap: Snapshot, k: int, image: np.ndarray, T_wc: np.ndarray, error: np.ndarray
) -> Snapshot:
    """``snap`` (the live run) as it was at step ``k``: ``image`` and ``error`` its views, ``T_wc``
    the camera, the telemetry cut after step k, the arm hidden (a point at the camera)."""
    row = snap.telemetry(k, k + 1)
    views = Views(snap.views.reference, to_rgb8(image), error)
    return replace(
        snap,
        version=-1 - k,  # never a live version: the view draws it, then keeps it
        k=k,
        n=k + 1,
        playing=False,
        hz=0.0,
        eps=row["eps"][0],
        rms=float(row["rms"][0]),
        t=float(row["t"][0]),
        twist=row["twist"][0],
        t_err=row["t_err"][0],
        r_err=row["r_err"][0],
        T_wc=T_wc,
        links=np.repeat(T_wc[None, :3, 3], 2, axis=0),
        source=ViewSource(views, snap.feature_box),
        notice=f"replay of step {k} of {snap.k - 1}",
        reason="",
    )


class ReplayPanel:
    """The Replay folder's widgets; :meth:`shown` is what the view draws (the live snapshot, or the
    replayed step while a replay is on)."""

    def __init__(self, gui: GuiApi, engine: Engine, redraw: Callable[[], None]) -> None:
        self.engine, self._redraw = engine, redraw
        with gui.add_folder("Replay: step slider, slow motion, video", expand_by_default=False):
            self.slider = gui.add_slider(
                "step", min=0, max=1, step=1, initial_value=0, disabled=True, hint=HINT
            )
            # viser's button groups cannot be disabled: a press is ignored while there is nothing to replay
            self.buttons = gui.add_button_group("Replay", ("◀", "Play", "▶", "Live"))
            self.speed = gui.add_dropdown("speed", tuple(SPEEDS), initial_value="×0.25", disabled=True)
            self.export = gui.add_button("Export video (MP4)", disabled=True)
        self._lock = threading.Lock()
        self.snapshot: Snapshot | None = None  # the replayed step's, while a replay is on
        self._live_version = -1  # the live snapshot the replay was made from
        self._playing = threading.Event()  # Play's thread runs while set
        # the slider's own moves only: the view sets its value too, as a replay goes on
        self.slider.on_update(lambda ev: None if ev.client is None else self.show(int(ev.target.value)))
        self.buttons.on_click(lambda ev: self._press(ev.target.value))
        self.export.on_click(lambda ev: self._export(ev.client))

    @property
    def playing(self) -> bool:
        """Whether Play is showing the steps one after the other."""
        return self._playing.is_set()

    # ------------------------------------------------------------------------- what is drawn
    def shown(self, live: Snapshot) -> Snapshot:
        """The snapshot to draw: the replayed step while the live run is as the replay found it,
        else the live one (the replay ends)."""
        with self._lock:
            if self.snapshot is not None and live.version == self._live_version:
                return self.snapshot
            self.snapshot = None
        self._playing.clear()
        return live

    def sync(self, live: Snapshot) -> None:
        """Enable the folder for a paused or finished run with steps; the slider's range is its steps."""
        usable = not live.playing and live.k > 0
        for widget in (self.slider, self.speed, self.export):
            if widget.disabled == usable:
                widget.disabled = not usable
        last = max(1, live.k - 1)
        if usable and self.slider.max != last:
            self.slider.max = last
            if self.snapshot is None:
                self.slider.value = last  # type: ignore[misc]  # viser's setter, which mypy misses

    def show(self, k: int, *, playing: bool = False) -> None:
        """Replay step ``k`` of the live run (ignored while it plays or before its first step;
        ``playing``: a frame of Play, dropped if Play was stopped meanwhile)."""
        live = self.engine.snapshot
        if live.playing or live.k == 0:
            return
        k = min(max(k, 0), live.k - 1)

        def render(sim: ClosedLoop) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            image = image_at(sim, k)
            return image, pose_at(sim, k), unregistered_error(sim, image)

        try:
            image, T_wc, error = self.engine.replay(render)
        except ValueError:
            return  # the run started meanwhile: the live view goes on
        if playing and not self._playing.is_set():
            return  # Live, a step button or a change of the run stopped Play during the rendering
        with self._lock:
            self.snapshot = replay_snapshot(live, k, image, T_wc, error)
            self._live_version = live.version
        if int(self.slider.value) != k:
            self.slider.value = k  # type: ignore[misc]  # viser's setter, which mypy misses
        self._redraw()

    # ---------------------------------------------------------------------------- the buttons
    def _press(self, button: str) -> None:
        live = self.engine.snapshot
        if live.playing or live.k == 0:
            return  # nothing to replay
        current = self.snapshot.k if self.snapshot is not None else live.k - 1
        if button == "Live":
            with self._lock:
                self.snapshot = None
            self._playing.clear()
            self._redraw()
        elif button == "Play":
            if self._playing.is_set():
                self._playing.clear()
                return
            self._playing.set()
            start = 0 if current >= self.engine.snapshot.k - 1 else current
            threading.Thread(target=self._play, args=(start,), name="dvs-replay", daemon=True).start()
        else:
            self._playing.clear()
            self.show(current + (1 if button == "▶" else -1))

    def _play(self, k: int) -> None:
        """Show the steps from ``k`` on at the chosen speed of simulated time, until the last."""
        dt = self.engine.snapshot.scenario.dt
        while self._playing.is_set():
            t0 = time.perf_counter()
            self.show(k, playing=True)
            last = self.engine.snapshot.k - 1
            if k >= last or self.snapshot is None:
                break
            k = min(last, k + max(1, round(SPEEDS[self.speed.value] * PLAY_PERIOD_S / dt)))
            time.sleep(max(0.0, PLAY_PERIOD_S - (time.perf_counter() - t0)))
        self._playing.clear()

    def _export(self, client: viser.ClientHandle | None) -> None:
        if client is None:
            return
        try:
            data = video_bytes(self.engine)
        except ValueError as exc:
            client.add_notification("No video", str(exc), auto_close_seconds=8.0, color="red")
            return
        name = f"{self.engine.snapshot.scenario.name}-step{self.engine.snapshot.k - 1}.mp4"
        client.send_file_download(name, data, save_immediately=True)
