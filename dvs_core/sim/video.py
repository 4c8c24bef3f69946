"""A run as a video: the browser view's panels and the camera's 3-D path, frame by frame.

Each frame shows, as the live view does (:mod:`dvs_core.sim.overlay`), the reference image I* with
the template (yellow), the whole planned path (24) of p* (thin green) and p* (red); the current
image I with the planned path so far (green) and the actual one (blue), as in Fig. 2; the
photometric error of the registration (32); below them the camera's path around c* seen from above
(x, z) and from the front (x, y), and the step's figures (the pose error is ground truth, shown as
the telemetry shows it).  The images are the run's own, recorded as it steps (no re-rendering): a
frame per 1/fps of simulated time, and the last one held for a second.

MP4 is H.264 (yuv420p, which browsers, slides and players read) and GIF a palette fitted to the
frames, both through the ffmpeg binary that imageio-ffmpeg ships in its wheel (OpenCV's own has no
H.264 encoder).  ``dvs run SCENARIO --video run.mp4`` records one.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from .overlay import BLUE, GREEN, U8, annotate, error_panel, shrink, to_rgb8, whole_planned_path

if TYPE_CHECKING:
    from .loop import Simulation, StepInfo

FORMATS = (".mp4", ".gif")
PANEL_WIDTH = 320  # px of each of the three image panels
MAX_FPS = 60.0
HOLD_S = 1.0  # the last frame is held this long
BLOCK = 16  # H.264's macro block: the frame is padded to a multiple of it
INK = (40, 40, 40)
FONT = cv2.FONT_HERSHEY_SIMPLEX


# the telemetry a frame draws: the paths so far and the figures of the step
HISTORY = ("t", "cp_planned", "cp_actual", "t_err", "t_err_norm", "r_err_deg", "rms")


class _Series:
    """A growable array of per-step rows (amortised O(1) appends, a view without copying)."""

    def __init__(self) -> None:
        self._rows: np.ndarray | None = None
        self.n = 0

    def add(self, row: np.ndarray | float) -> None:
        r = np.atleast_1d(np.asarray(row, dtype=float))
        if self._rows is None:
            self._rows = np.empty((64, *r.shape))
        elif self.n == len(self._rows):
            self._rows = np.concatenate([self._rows, np.empty_like(self._rows)])
        self._rows[self.n] = r
        self.n += 1

    def view(self) -> np.ndarray:
        assert self._rows is not None
        rows = self._rows[: self.n]
        return rows[:, 0] if rows.shape[1:] == (1,) else rows


def check_video_path(path: Path, fps: float) -> Path:
    """``path`` if a video can be written there at ``fps``, else ValueError naming the problem."""
    if path.is_dir():
        raise ValueError(f"--video {path} is a folder")
    if path.suffix.lower() not in FORMATS:
        raise ValueError(f"--video {path}: the file must end in {' or '.join(FORMATS)}")
    if not (np.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise ValueError(f"--fps must be in (0, {MAX_FPS:g}], got {fps}")
    return path


# cv2's fonts are ASCII: the reasons' symbols spelled out
ASCII = str.maketrans(
    {
        "ε": "eps",
        "‖": "|",
        "θ": "theta",
        "ω": "w",
        "ρ": "rho",
        "λ": "lambda",
        "≤": "<=",
        "≥": ">=",
        "°": " deg",
        "×": "x",
        "−": "-",
        "–": "-",
        "…": "...",
        "→": "->",
        "±": "+/-",
    }
)


def _text(img: U8, lines: list[str], x: int, y: int, scale: float = 0.45, *, boxed: bool = False) -> None:
    """``lines`` from (x, y) down (ASCII only, see ASCII), on a white box if ``boxed``."""
    step = int(40 * scale)
    for i, line in enumerate(lines):
        text = line.translate(ASCII).encode("ascii", "replace").decode()
        origin = (x, y + i * step)
        if boxed:
            (w, h), base = cv2.getTextSize(text, FONT, scale, 1)
            cv2.rectangle(img, (x - 3, origin[1] - h - 3), (x + w + 3, origin[1] + base), (255, 255, 255), -1)
        cv2.putText(img, text, origin, FONT, scale, INK, 1, cv2.LINE_AA)


def wrapped(text: str, width: int = 34, lines: int = 4) -> list[str]:
    """``text`` in at most ``lines`` lines of about ``width`` characters, cut between words."""
    out: list[str] = []
    for word in text.split():
        if out and len(out[-1]) + 1 + len(word) <= width:
            out[-1] += " " + word
        else:
            out.append(word)
    return out[:lines]


def path_view(
    points: np.ndarray, axes: tuple[int, int], half: float, size: tuple[int, int], title: str
) -> U8:
    """The camera positions ``points`` (m, in c*'s frame) projected on ``axes`` (0 x, 1 y, 2 z),
    ``half`` metres either side of c* (green), the path blue and its last point a circle."""
    w, h = size
    img = np.full((h, w, 3), 255, np.uint8)
    scale = (min(w, h) / 2 - 12) / half
    centre = np.array([w / 2, h / 2])

    def px(p: np.ndarray) -> np.ndarray:
        a, b = p[..., axes[0]], p[..., axes[1]]
        return np.stack([centre[0] + a * scale, centre[1] - b * scale], axis=-1)  # up is +second axis

    cv2.drawMarker(img, tuple(int(v) for v in centre), GREEN, cv2.MARKER_CROSS, 14, 2, cv2.LINE_AA)
    ok = points[np.all(np.isfinite(points), axis=1)]
    if len(ok):
        ipts = np.round(px(ok) * 16).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(img, [ipts], False, BLUE, 2, cv2.LINE_AA, shift=4)
        cv2.circle(img, tuple(int(v) for v in ipts[-1, 0]), 5 * 16, BLUE, 2, cv2.LINE_AA, shift=4)
    _text(img, [title], 8, 18, 0.4)
    return img


class VideoRecorder:
    """Records a :class:`Simulation`'s run as a video; pass it as ``sim.run(progress=...)`` (or call
    it after each step), then :meth:`close`.

    >>> with VideoRecorder(sim, Path("run.mp4")) as video:
    ...     result = sim.run(progress=video)
    """

    def __init__(self, sim: Simulation, path: Path, *, fps: float = 25.0) -> None:
        import imageio_ffmpeg

        self.sim, self.path, self.fps = sim, check_video_path(Path(path), fps), fps
        ref = to_rgb8(sim.reference_frame.image)
        self._reference, self._scale = shrink(ref, PANEL_WIDTH)
        ph, pw = self._reference.shape[:2]
        self.size = (-(-3 * pw // BLOCK) * BLOCK, -(-2 * ph // BLOCK) * BLOCK)  # (w, h), padded
        self._panel = (pw, ph)
        gif = self.path.suffix.lower() == ".gif"
        options: dict[str, Any] = (
            {"codec": "gif", "pix_fmt_out": "pal8", "output_params": ["-vf", PALETTE, "-loop", "0"]}
            if gif
            else {"codec": "libx264", "pix_fmt_out": "yuv420p", "quality": 8}
        )
        self._writer = imageio_ffmpeg.write_frames(
            str(self.path), self.size, fps=fps, macro_block_size=1, ffmpeg_log_level="error", **options
        )
        self._writer.send(None)  # start ffmpeg
        self._due = 0.0  # simulated time of the next frame
        self._frame: U8 | None = None
        self._half: float | None = None  # half width of the path views, m (from the start)
        self.frames = 0
        self._history = {name: _Series() for name in HISTORY}

    # a callable for Simulation.run(progress=...)
    def __call__(self, k: int, info: StepInfo) -> None:
        row = self.sim.telemetry.arrays(len(self.sim.telemetry) - 1)  # the step just taken
        for name, series in self._history.items():
            series.add(row[name][-1])
        t = float(row["t"][-1])
        if t + 1e-9 < self._due and self.sim.active:
            return
        self._frame = self.compose(info, {name: series.view() for name, series in self._history.items()})
        self._send(self._frame)
        self._due = t + 1.0 / self.fps

    def _send(self, frame: U8) -> None:
        self._writer.send(np.ascontiguousarray(frame))
        self.frames += 1

    def compose(self, info: StepInfo, tel: dict[str, np.ndarray]) -> U8:
        """The frame of the step just taken (``info``: its registration; ``tel``: the telemetry
        so far, the fields of HISTORY)."""
        sim, s = self.sim, self._scale
        p_star = tuple(sim.controller.p_star) if sim.controller is not None else None
        plan = whole_planned_path(tel, p_star, sim.scenario.control.law)
        assert sim.current_frame is not None  # a step has been taken
        image = sim.current_frame.image
        reference = annotate(self._reference, box=sim.template_box, plan=plan, p_star=p_star, scale=s)
        current, _ = shrink(to_rgb8(image), PANEL_WIDTH)
        current = annotate(
            current, plan=plan, planned=tel["cp_planned"], actual=tel["cp_actual"], p_star=p_star, scale=s
        )
        if info.registration.ok:
            crop = sim.estimator.error_image(image, info.registration)
            error, _ = shrink(error_panel(crop, sim.template_box, image.shape), PANEL_WIDTH)
        else:
            error = np.zeros_like(current)
        positions = tel["t_err"]
        if self._half is None:
            self._half = 1.2 * float(np.nanmax(np.abs(positions[0]))) + 0.02
        pw, ph = self._panel
        frame = np.full((self.size[1], self.size[0], 3), 255, np.uint8)
        for i, panel in enumerate((reference, current, error)):
            frame[:ph, i * pw : (i + 1) * pw] = panel[:ph, :pw]
        side = f"±{self._half:.2f} m around c* (+)"
        views = ((0, 2, f"camera path from above (x, z), {side}"), (0, 1, f"from the front (x, y), {side}"))
        for i, (a, b, title) in enumerate(views):
            view = path_view(positions, (a, b), self._half, (pw, ph), title)
            frame[ph : 2 * ph, i * pw : (i + 1) * pw] = view
        _text(frame, self._lines(tel, info), 2 * pw + 10, ph + 22)
        for i, title in enumerate(("reference I*", "current I", "photometric error (32)")):
            _text(frame, [title], i * pw + 6, ph - 8, 0.4, boxed=True)
        return frame

    def _lines(self, tel: dict[str, np.ndarray], info: StepInfo) -> list[str]:
        sim = self.sim
        lines = [
            sim.scenario.name,
            f"step {info.k}   t = {tel['t'][-1]:.2f} s",
            f"|t| = {1e3 * tel['t_err_norm'][-1]:.2f} mm",
            f"|theta u| = {tel['r_err_deg'][-1]:.3f} deg",
            f"RMS = {tel['rms'][-1]:.2f} grey",
            f"{sim.phase}",
        ]
        if not sim.active and sim.reason:
            lines += wrapped(sim.reason)
        return lines

    def close(self) -> Path:
        """Hold the last frame for HOLD_S, finish the file; the path written."""
        if self._frame is not None:
            for _ in range(max(1, round(HOLD_S * self.fps))):
                self._send(self._frame)
        self._writer.close()
        return self.path

    def __enter__(self) -> VideoRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# one palette for the whole GIF, fitted to its frames (ffmpeg's two-pass filter, in one graph)
PALETTE = "split[a][b];[a]palettegen=stats_mode=diff[p];[b][p]paletteuse=dither=bayer:bayer_scale=4"
