"""A run as a video: the browser view's panels and the camera's 3-D path, frame by frame.

Each frame shows, as the live view does (:mod:`dvs_core.sim.overlay`), the reference image I* with
the template (yellow), the whole planned path (24) of p* (thin green) and p* (red); the current
image I with the planned path so far (green) and the actual one (blue), as in Fig. 2; the
photometric error of the registration (32); below them the camera's path around c* seen from above
(x, z) and from the front (x, y), and the step's figures (the pose error is ground truth, shown as
the telemetry shows it).  :class:`VideoRecorder` records the run's own images as it steps, with the
registration's error: a frame for the first step of each 1/fps of simulated time and for the last
step, which is held for a second; :mod:`dvs_core.sim.replay` makes the same frames after a run.

MP4 is H.264 (yuv420p, which browsers, slides and players read) and GIF a palette fitted to the
frames, both through the ffmpeg binary that imageio-ffmpeg ships in its wheel (OpenCV's own has no
H.264 encoder).  ``dvs run SCENARIO --video run.mp4`` records one.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from .overlay import BLUE, GREEN, U8, annotate, error_panel, shrink, to_rgb8, whole_planned_path

if TYPE_CHECKING:
    from .loop import ClosedLoop, StepInfo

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


@dataclass(frozen=True)
class Layout:
    """What every frame of one run shares: the reference panel, its scale to full-resolution pixels,
    the template's box, p* and the law (for the planned path), the path views' half width (m)."""

    reference: U8
    scale: float
    box: tuple[int, int, int, int]
    p_star: tuple[float, float] | None
    law: str
    half: float
    name: str

    @classmethod
    def of(cls, sim: ClosedLoop, first_position: np.ndarray) -> Layout:
        """The layout of ``sim``'s run, whose camera started at ``first_position`` (m, in c*)."""
        reference, scale = shrink(to_rgb8(sim.reference_frame.image), PANEL_WIDTH)
        p_star = tuple(sim.controller.p_star) if sim.controller is not None else None
        half = 1.2 * float(np.nanmax(np.abs(first_position))) + 0.02  # the start and some margin
        return cls(
            reference, scale, sim.feature_box, p_star, sim.scenario.control.law, half, sim.scenario.name
        )

    @property
    def panel(self) -> tuple[int, int]:
        h, w = self.reference.shape[:2]
        return w, h

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of a frame: three panels by two, padded to whole macro blocks."""
        w, h = self.panel
        return -(-3 * w // BLOCK) * BLOCK, -(-2 * h // BLOCK) * BLOCK


def compose(
    layout: Layout,
    image: np.ndarray,
    error: U8 | None,
    tel: dict[str, np.ndarray],
    status: list[str],
    error_title: str = "photometric error (32)",
) -> U8:
    """One frame: I* (template, whole planned path, p*), ``image`` with the paths so far (``tel``:
    the telemetry up to this step, the fields of HISTORY), the full-size ``error`` image (black if
    None, titled ``error_title``), the camera path from above and from the front, and ``status``
    lines under the figures."""
    s, (pw, ph) = layout.scale, layout.panel
    plan = whole_planned_path(tel, layout.p_star, layout.law)
    reference = annotate(layout.reference, box=layout.box, plan=plan, p_star=layout.p_star, scale=s)
    current, _ = shrink(to_rgb8(image), PANEL_WIDTH)
    current = annotate(
        current, plan=plan, planned=tel["cp_planned"], actual=tel["cp_actual"], p_star=layout.p_star, scale=s
    )
    err = np.zeros_like(current) if error is None else shrink(error, PANEL_WIDTH)[0]
    frame = np.full((layout.size[1], layout.size[0], 3), 255, np.uint8)
    for i, panel in enumerate((reference, current, err)):
        frame[:ph, i * pw : (i + 1) * pw] = panel[:ph, :pw]
    side = f"±{layout.half:.2f} m around c* (+)"
    views = ((0, 2, f"camera path from above (x, z), {side}"), (0, 1, f"from the front (x, y), {side}"))
    for i, (a, b, title) in enumerate(views):
        frame[ph : 2 * ph, i * pw : (i + 1) * pw] = path_view(
            tel["t_err"], (a, b), layout.half, (pw, ph), title
        )
    figures = [
        layout.name,
        f"step {len(tel['t']) - 1}   t = {tel['t'][-1]:.2f} s",
        f"|t| = {1e3 * tel['t_err_norm'][-1]:.2f} mm",
        f"|theta u| = {tel['r_err_deg'][-1]:.3f} deg",
        f"RMS = {tel['rms'][-1]:.2f} grey",
    ]
    _text(frame, figures + status, 2 * pw + 10, ph + 22)
    for i, title in enumerate(("reference I*", "current I", error_title)):
        _text(frame, [title], i * pw + 6, ph - 8, 0.4, boxed=True)
    return frame


class Encoder:
    """Frames into an MP4 (H.264, yuv420p) or a GIF (one fitted palette) through imageio-ffmpeg."""

    def __init__(self, path: Path, size: tuple[int, int], fps: float) -> None:
        import imageio_ffmpeg

        self.path, self.fps, self.frames = check_video_path(Path(path), fps), fps, 0
        gif = self.path.suffix.lower() == ".gif"
        options: dict[str, Any] = (
            {"codec": "gif", "pix_fmt_out": "pal8", "output_params": ["-vf", PALETTE, "-loop", "0"]}
            if gif
            else {"codec": "libx264", "pix_fmt_out": "yuv420p", "quality": 8}
        )
        self._writer = imageio_ffmpeg.write_frames(
            str(self.path), size, fps=fps, macro_block_size=1, ffmpeg_log_level="error", **options
        )
        self._writer.send(None)  # start ffmpeg
        self._last: U8 | None = None

    def send(self, frame: U8) -> None:
        self._writer.send(np.ascontiguousarray(frame))
        self._last, self.frames = frame, self.frames + 1

    def close(self) -> Path:
        """Hold the last frame for HOLD_S, finish the file; the path written."""
        if self._last is not None:
            for _ in range(max(1, round(HOLD_S * self.fps))):
                self.send(self._last)
        self._writer.close()
        return self.path


def slot_of(t: float, fps: float) -> int:
    """The 1/fps slot of simulated time ``t`` (s): a video shows the first step of each slot."""
    return int(np.floor(t * fps + 1e-9))


def ending(phase: str, reason: str, active: bool) -> list[str]:
    """The status lines of a frame: the phase, and the reason once the run has ended."""
    return [phase, *(wrapped(reason) if not active and reason else [])]


class VideoRecorder:
    """Records a :class:`Simulation`'s run as a video as it steps, with the registration's error
    image (32); pass it as ``sim.run(progress=...)`` (or call it after each step), then
    :meth:`close`.

    >>> with VideoRecorder(sim, Path("run.mp4")) as video:
    ...     result = sim.run(progress=video)
    """

    def __init__(self, sim: ClosedLoop, path: Path, *, fps: float = 25.0) -> None:
        self.sim, self.fps = sim, fps
        self.path = check_video_path(Path(path), fps)
        self._encoder: Encoder | None = None  # opened at step 0, once p* is known
        self._layout: Layout | None = None
        self._slot = -1  # the 1/fps slot of simulated time of the last frame
        self._history = {name: _Series() for name in HISTORY}

    @property
    def frames(self) -> int:
        return self._encoder.frames if self._encoder is not None else 0

    @property
    def size(self) -> tuple[int, int]:
        assert self._layout is not None, "no step recorded yet"
        return self._layout.size

    # a callable for Simulation.run(progress=...)
    def __call__(self, k: int, info: StepInfo) -> None:
        sim = self.sim
        row = sim.telemetry.arrays(len(sim.telemetry) - 1)  # the step just taken
        for name, series in self._history.items():
            series.add(row[name][-1])
        slot = slot_of(float(row["t"][-1]), self.fps)
        if slot == self._slot and sim.active:
            return
        if self._layout is None:
            self._layout = Layout.of(sim, row["t_err"][-1])
            self._encoder = Encoder(self.path, self._layout.size, self.fps)
        assert sim.current_frame is not None and self._encoder is not None  # a step has been taken
        image = sim.current_frame.image
        error = None
        crop = sim.error_crop(image, info) if info.registration is None or info.registration.ok else None
        if crop is not None:
            error = error_panel(crop, sim.feature_box, image.shape)
        tel = {name: series.view() for name, series in self._history.items()}
        self._encoder.send(
            compose(self._layout, image, error, tel, ending(sim.phase, sim.reason, sim.active))
        )
        self._slot = slot

    def close(self) -> Path:
        """Finish the file (the last frame held for HOLD_S); the path written."""
        if self._encoder is None:
            raise ValueError("no step was recorded: the run did not start")
        return self._encoder.close()

    def __enter__(self) -> VideoRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._encoder is not None:
            self._encoder.close()


# one palette for the whole GIF, fitted to its frames (ffmpeg's two-pass filter, in one graph)
PALETTE = "split[a][b];[a]palettegen=stats_mode=diff[p];[b][p]paletteuse=dither=bayer:bayer_scale=4"
