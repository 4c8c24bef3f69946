"""The "Lessons" tab: a lesson chooser, the step's text, Back / Next, and a comparison view.

Reaching a step applies it through the engine's command queue (never touching the Simulation): the
settings the lesson's 'set' steps have made by then (:meth:`dvs_core.lessons.Lesson.settings_at`,
so going back restores them), then the step's action — start, pause, reset, or a side-by-side
comparison of the current task.  A comparison runs as scripted runs (:mod:`app.compare`); when it is
done the 3-D view shows each variant's camera trajectory in its own colour, and the tab shows a
table of the outcomes (status, steps, final errors and RMS, why each run ended), the control-point
paths on the initial image and the curves the lessons point at (:data:`COMPARISON_CHARTS`) with a
legend naming the variants.  Besides a lesson's own comparison steps, "Compare with the live
settings" runs the live task against the same task with one setting changed (:data:`PRESETS`).

While a lesson is open, its step's text is also shown over the 3-D view in every connected page (a
viser notification: the "lesson card"), so that the class reads it beside the images and charts of
the View tab, which the Lessons tab would hide.

A lesson owns its scenario: choosing it (again, or Restart) starts it over on a fresh run of its
scenario; a scenario switched by hand (GUI or REST) leaves the lesson, saying so, since its steps
would act on the wrong scene.  The tab's comparison belongs to the scene it was run on: leaving a
lesson or switching the scenario clears its drawings.
"""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np
import viser
from viser import uplot

from dvs_core.geometry import transform_points
from dvs_core.lessons import Lesson, list_lessons, load_lesson, scenario_value
from dvs_core.sim.compare import (
    COLOUR_NAMES,
    VARIANT_COLOURS,
    Comparison,
    ComparisonSpec,
    Variant,
    log_drawable,
)
from dvs_core.sim.overlay import shrink
from dvs_core.world.scene import reference_pose

from .compare import ComparisonManager, ComparisonRecord
from .engine import Engine, Snapshot
from .replay_view import PLAY_PERIOD_S, SliderPlay
from .runs import Busy

PANEL_WIDTH = 320
COMPARISON_SPEED = 0.25  # a comparison's Play: a quarter of simulated time
# The lesson card is a viser notification, i.e. a Mantine one, which viser caps at 200 px high and
# 20em wide (no option for either): a step's text would be cut off.  A page-wide style lifts the cap
# (Mantine's static class names are its documented styling API) and widens the card.  It must sit
# outside the tab group (Viewer), whose hidden tabs are not in the page.
CARD_STYLE = (
    "<style>.mantine-Notifications-root{--notifications-container-width:26em !important}"
    ".mantine-Notification-root{max-height:none !important}</style>"
)
POLL_S = 0.25
PRESETS: dict[str, dict[str, Any]] = {  # "compare the live task against …": one setting different
    "path planning off (20)": {"control.law": "proportional"},
    "plane-based error (9)": {"control.error": "plane"},
    "modified error (16)": {"control.error": "modified"},
    "pose oracle (4)": {"control.error": "pose"},
    "planar model (ρ* = 0)": {"estimator.parallax": "off"},
    "no photometric model (30)": {"estimator.photometric": "none"},
    "feature-based estimation": {"estimator.kind": "features"},
    "photometric visual servoing": {"method": "photometric"},
}
BUSY_WAIT_S = 30.0
HINTS = {
    "lesson": "A guided experiment: a scenario and a few steps, each saying what to look at and why, "
    "citing the paper's equations, e.g. the control error (12) or the planned path (24).",
    "nav": "Next applies the next step (its settings, a start or a comparison); Back restores the "
    "settings of the step before; Restart starts the lesson over from its first step on a fresh run. "
    "The text cites the equations involved, e.g. (12), (24), (30).",
    "against": "The one setting the comparison changes: path planning (24)/(26) off, the error (9), "
    "(16) or the pose oracle (4), the planar model (29), no photometric model (30), features, or "
    "photometric visual servoing (Collewet & Marchand 2011).",
    "compare": "Runs the live task and its variant side by side from the same start pose (2), as "
    "scripted runs; the trajectories, paths and the curves of |t|, |θu|, ε (12), the RMS of (32) "
    "and the velocities are drawn per variant, with each run's outcome and why it ended.",
}


def _rgb(hex_colour: str) -> tuple[int, int, int]:
    h = hex_colour.lstrip("#")
    return int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16)


def _segments(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    if len(p) < 2:
        p = np.vstack([p, p])
    return np.stack([p[:-1], p[1:]], axis=1)


def paths_image(cmp: Comparison, upto: int | None = None) -> np.ndarray:
    """The initial image (RGB, ≤ PANEL_WIDTH wide) with each variant's actual control-point path
    (up to step ``upto`` with a replay)."""
    img = cmp.results[0].initial
    rgb = np.repeat(img[..., None], 3, axis=2) if img.ndim == 2 else img
    small, s = shrink(np.clip(rgb, 0, 255).astype(np.uint8), PANEL_WIDTH)
    out = np.ascontiguousarray(small)
    for i, r in enumerate(cmp.results):
        p = r.arrays["cp_actual"][: None if upto is None else upto + 1]
        p = p[np.all(np.isfinite(p), axis=1)] * s
        if len(p) >= 2:
            pts = [np.round(p).astype(np.int32)]
            cv2.polylines(out, pts, False, _rgb(VARIANT_COLOURS[i]), 2, cv2.LINE_AA)
    return out


def _norm(
    key: str, scale: float = 1.0, cols: slice = slice(None)
) -> Callable[[dict[str, np.ndarray]], np.ndarray]:
    """The per-step norm of ``arrays[key][:, cols]`` (or the array itself if it has one column)."""

    def value(arrays: dict[str, np.ndarray]) -> np.ndarray:
        a = np.asarray(arrays[key], dtype=float)
        return scale * (np.linalg.norm(a[:, cols], axis=1) if a.ndim == 2 else a)

    return value


# The comparison's charts: (title, the per-step value, log scale).  The lessons point at these:
# the pose error (ground truth), the control error (12), the registration RMS of (32), the velocities.
# A photometric VS variant plots its law's step δ and the RMS of I − I* there (sim/photometric.py).
COMPARISON_CHARTS: tuple[tuple[str, Callable[[dict[str, np.ndarray]], np.ndarray], bool], ...] = (
    ("translation error |t| (mm, log)", _norm("t_err_norm", 1000.0), True),
    ("rotation error |θu| (deg, log)", _norm("r_err_deg"), True),
    ("control error ‖ε‖ of (12); photometric VS: its step ‖δ‖ (log)", _norm("eps"), True),
    ("RMS grey-level error of (32); photometric VS: of I − I* (log)", _norm("rms"), True),
    ("speed ‖v‖ (m/s)", _norm("twist", 1.0, slice(0, 3)), False),
    ("rotation speed ‖ω‖ (deg/s)", _norm("twist", float(np.degrees(1.0)), slice(3, 6)), False),
)


def aligned_curves(
    cmp: Comparison, value: Callable[[dict[str, np.ndarray]], np.ndarray]
) -> tuple[np.ndarray, ...]:
    """(t, y_1, …, y_n) of ``value(arrays)`` on the longest run's time axis; a finished run holds its
    final value (the robot has stopped)."""
    n = max(r.steps for r in cmp.results)
    longest = max(cmp.results, key=lambda r: r.steps)
    ys = []
    for r in cmp.results:
        y = value(r.arrays)
        ys.append(np.concatenate([y, np.full(n - len(y), y[-1] if len(y) else np.nan)]))
    return (np.asarray(longest.arrays["t"], dtype=float), *ys)


class LessonsTab:
    """Builds the tab on ``server.gui`` (call inside ``tabs.add_tab("Lessons")``)."""

    def __init__(self, server: viser.ViserServer, engine: Engine, comparisons: ComparisonManager) -> None:
        self.server, self.engine = server, engine
        self.manager = comparisons  # shared with the REST API's /comparisons
        self.lessons: dict[str, Lesson] = {n: load_lesson(n) for n in list_lessons()}
        self.lesson: Lesson | None = None
        self.index = 0
        self.comparison: ComparisonRecord | None = None
        self.message = ""
        self._base = engine.snapshot.scenario
        self._jobs: queue.Queue[tuple[str, Any]] = queue.Queue()
        self._echo: str | None = None  # a chooser value set by open(), whose callback is ignored
        self._drawn: list[Any] = []  # the comparison's scene nodes and charts
        self.replay_slider: viser.GuiSliderHandle | None = None  # the drawn comparison's step
        self.replay_player: SliderPlay | None = None  # and its ◀ / Play / ▶
        self._cards: dict[int, viser.NotificationHandle] = {}  # client id -> its lesson card
        self._cards_lock = threading.Lock()  # the worker and viser's connection callbacks
        self._scene = self._base.name  # the scenario the lesson and the comparison belong to
        self._leaving = False  # a "switched" job is queued (sync queues one at a time)
        gui = server.gui
        self._by_title = {lesson.title: name for name, lesson in self.lessons.items()}
        self.choice = gui.add_dropdown(
            "Lesson", ("—", *self._by_title), initial_value="—", hint=HINTS["lesson"]
        )
        self.text = gui.add_markdown("Choose a lesson: each is a scenario and a few steps to try.")
        self.nav = gui.add_button_group("Step", ("Back", "Next", "Restart"), hint=HINTS["nav"])
        self.status = gui.add_markdown("")
        self.folder = gui.add_folder("Comparison")
        with self.folder:
            self.against = gui.add_dropdown(
                "Against", tuple(PRESETS), initial_value=next(iter(PRESETS)), hint=HINTS["against"]
            )
            # a one-button group: viser 1.1 shows the hint of a button group, not of a lone button
            self.compare_button = gui.add_button_group(
                "Compare", ("with the live settings",), hint=HINTS["compare"]
            )
            self.cmp_text = gui.add_markdown("_no comparison yet_")
        self.compare_button.on_click(lambda _: self.compare_live(self.against.value))
        self.choice.on_update(lambda _: self._chosen())
        self.nav.on_click(lambda ev: self._navigate(ev.target.value))
        server.on_client_connect(lambda client: self._show_card(client))
        server.on_client_disconnect(lambda client: self._forget_card(client))
        threading.Thread(target=self._work, name="dvs-lessons", daemon=True).start()

    # ------------------------------------------------------------------ lesson navigation
    def _chosen(self) -> None:
        if self.choice.value == self._echo:  # our own assignment in open(), not a user's choice
            self._echo = None
            return
        name = self._by_title.get(self.choice.value)
        self._jobs.put(("open", self.lessons[name]) if name is not None else ("leave", ""))

    def _navigate(self, button: str) -> None:
        if button == "Restart":
            self.restart()
        else:
            self.move(1 if button == "Next" else -1)

    def open(self, name: str) -> None:
        """Select the lesson's scenario (a new run) and reach its first step; the chooser shows it.
        ``name`` must be a shipped lesson's (ValueError otherwise): the lessons are read once, from
        the shipped set, and a name is never looked up on disk."""
        lesson = self.lessons.get(name)
        if lesson is None:
            raise ValueError(f"unknown lesson {name!r:.64}; choose from {', '.join(self.lessons)}")
        if self.choice.value != lesson.title:
            self._echo = lesson.title
            self.choice.value = lesson.title  # type: ignore[misc]  # viser's setter, which mypy misses
        self._jobs.put(("open", lesson))

    def move(self, delta: int) -> None:
        """Go ``delta`` steps forward (Next: +1) or back (Back: −1), clamped to the lesson."""
        self._jobs.put(("move", delta))

    def restart(self) -> None:
        """Start the open lesson over: a fresh run of its scenario, its first step."""
        if self.lesson is not None:
            self._jobs.put(("open", self.lesson))

    def compare_live(self, preset: str) -> None:
        """Compare the live task (its current settings) with the same task changed by ``preset``."""
        variants = [Variant(name="live settings"), Variant(name=preset, overrides=PRESETS[preset])]
        self._jobs.put(("compare", ComparisonSpec(variants=variants)))

    def sync(self, snap: Snapshot) -> None:
        """Called at every view tick: a scenario other than the tab's (switched by hand) queues the
        job that leaves the lesson and clears the comparison (the worker checks again: a lesson's
        own select, still in its queue, is not a switch)."""
        if snap.scenario.name != self._scene and not self._leaving:
            self._leaving = True
            self._jobs.put(("switched", None))

    def wait(self, timeout: float = 60.0) -> None:
        """Block until every queued navigation has been applied (for tests and scripts)."""
        deadline = time.monotonic() + timeout
        while self._jobs.unfinished_tasks:
            if time.monotonic() > deadline:
                raise TimeoutError("the lesson's steps were not applied in time")
            time.sleep(0.05)

    def _work(self) -> None:
        """The tab's one worker: applies navigations in click order (engine commands block)."""
        while True:
            kind, arg = self._jobs.get()
            try:
                if kind == "compare":
                    self.message = ""
                    self._compare(arg)
                    self._show_status()
                elif kind == "open":
                    self._leave("", chooser=False)  # the chooser shows the lesson being opened
                    self._base = self.engine.call("select", (arg.scenario, arg.overrides)).scenario
                    self._scene, self.lesson = self._base.name, arg
                    self._reach(0)
                elif kind == "leave":
                    self._leave("")
                elif kind == "switched":
                    self._switched()
                elif self.lesson is not None:
                    self._reach(min(max(self.index + arg, 0), len(self.lesson.steps) - 1))
            except Exception as exc:  # a rejected command: say why, keep the tab usable
                self._fail(exc)
            finally:
                self._jobs.task_done()

    def _reach(self, index: int) -> None:
        lesson = self.lesson
        assert lesson is not None
        self.index = index
        step = lesson.steps[index]
        self.text.content = f"**{lesson.title}** · step {index + 1} of {len(lesson.steps)}\n\n{step.text}"
        for client in self.server.get_clients().values():
            self._show_card(client)
        self.message = ""
        current = self.engine.snapshot.scenario
        want = lesson.settings_at(index, self._base)
        diff = {k: v for k, v in want.items() if scenario_value(current, k) != v}
        if diff:
            self.engine.call("update", diff)
        action = step.action
        if action is not None and action.kind in ("start", "pause", "reset"):
            self.engine.call(action.kind)
        elif action is not None and action.kind == "compare":
            self._compare(action.comparison)
        self._show_status()

    def _switched(self) -> None:
        self._leaving = False
        name = self.engine.snapshot.scenario.name
        if name == self._scene:
            return
        title = self.lesson.title if self.lesson is not None else ""
        self._scene = name
        self._leave(f"Left the lesson “{title}”: the scenario was switched to {name}." if title else "")

    def card(self) -> tuple[str, str] | None:
        """(title, body) of the lesson card: the open lesson's step in plain text (a notification
        shows no markdown), or None when no lesson is open."""
        lesson = self.lesson
        if lesson is None:
            return None
        title = f"{lesson.title} · step {self.index + 1} of {len(lesson.steps)}"
        return title, plain(lesson.steps[self.index].text)

    def _show_card(self, client: viser.ClientHandle) -> None:
        """Show ``client`` the lesson card of the current step (none when no lesson is open).  A new
        card each time rather than an update: a card the user closed comes back at the next step."""
        card = self.card()
        with self._cards_lock:
            old = self._cards.pop(client.client_id, None)
            if old is not None:
                old.remove()
            if card is not None:
                self._cards[client.client_id] = client.add_notification(*card, color="blue")

    def _forget_card(self, client: viser.ClientHandle) -> None:
        with self._cards_lock:
            self._cards.pop(client.client_id, None)

    def _leave(self, why: str, *, chooser: bool = True) -> None:
        """Leave the lesson (if any; the chooser back to "—") and clear the comparison: its run and
        its drawings.  ``why`` replaces the lesson's text."""
        self.lesson, self.index = None, 0
        for client in self.server.get_clients().values():
            self._show_card(client)  # removed
        if chooser and self.choice.value != "—":
            self._echo = "—"
            self.choice.value = "—"  # type: ignore[misc]  # viser's setter, which mypy misses
        self.text.content = why or "Choose a lesson: each is a scenario and a few steps to try."
        self.message = ""
        self._show_status()
        self._clear_comparison()

    def _clear_comparison(self) -> None:
        if self.comparison is not None:
            with contextlib.suppress(KeyError):  # already deleted over REST
                self.manager.delete(self.comparison.id)
            self.comparison = None
        self._remove_drawings()
        self.cmp_text.content = "_no comparison yet_"

    def _remove_drawings(self) -> None:
        for handle in self._drawn:
            handle.remove()
        self._drawn, self.replay_slider, self.replay_player = [], None, None

    def _fail(self, exc: BaseException) -> None:
        self.message = f"{type(exc).__name__}: {exc}"
        self._show_status()

    def _show_status(self) -> None:
        self.status.content = f"_{self.message}_" if self.message else ""

    # ------------------------------------------------------------------ comparisons
    def _compare(self, spec: ComparisonSpec) -> None:
        """Run the variants of the live task (its current settings); the tab keeps one comparison."""
        base = self.engine.snapshot.scenario
        self._clear_comparison()
        deadline = time.monotonic() + BUSY_WAIT_S
        while True:
            try:
                rec = self.manager.submit(base, spec)
                break
            except Busy:  # the previous comparison's workers are still stopping
                if time.monotonic() > deadline:
                    raise
                time.sleep(POLL_S)
        self.comparison = rec
        threading.Thread(target=self._await, args=(rec,), daemon=True).start()

    def _await(self, rec: ComparisonRecord) -> None:
        while rec.status == "running":
            if self.comparison is not rec:
                return
            self.cmp_text.content = "running … " + " · ".join(
                f"{v.name} ({COLOUR_NAMES[i]}): step {r.step}"
                for i, (v, r) in enumerate(zip(rec.spec.variants, rec.runs, strict=True))
            )
            time.sleep(POLL_S)
        if self.comparison is rec:
            if rec.status == "done":
                self.show(rec.comparison())
            else:
                self.cmp_text.content = f"comparison {rec.status}: {rec.describe()['reason']}"

    def show(self, cmp: Comparison) -> None:
        """Draw a finished comparison: trajectories in the 3-D view, paths, curves with a legend."""
        self._remove_drawings()
        T = reference_pose(cmp.results[0].scenario["world"]["distance"])
        gui, scene = self.server.gui, self.server.scene
        rows = []
        for i, (name, r) in enumerate(zip(cmp.names, cmp.results, strict=True)):
            centres = transform_points(T, r.arrays["t_err"])  # T_wc* · t of each T_c*c
            self._drawn.append(
                scene.add_line_segments(
                    f"/comparison/{i}", _segments(centres), _rgb(VARIANT_COLOURS[i]), thickness=0.006
                )
            )
            rows.append(
                f"| {name} ({COLOUR_NAMES[i]}) | {r.status} | {r.steps} | "
                f"{r.final_translation_mm:.2f} mm | {r.final_rotation_deg:.3f}° | "
                f"{r.arrays['rms'][-1]:.2f} | {_cell(r.reason)} |"
            )
        table = (
            "| variant | outcome | steps | final \\|t\\| | final \\|θu\\| | final RMS | why it ended |\n"
            "|---|---|---|---|---|---|---|\n"
        )
        self.cmp_text.content = (
            f"Variants differ in `{', '.join(cmp.differs)}`; their camera trajectories are drawn in "
            "the 3-D view in these colours.\n\n" + table + "\n".join(rows)
        )
        variants: list[uplot.Series] = [
            {"label": n, "stroke": VARIANT_COLOURS[i], "width": 1.5} for i, n in enumerate(cmp.names)
        ]
        series: tuple[uplot.Series, ...] = ({"label": "t (s)"}, *variants)
        linear: dict[str, uplot.Scale] = {"x": {"time": False}}
        log: dict[str, uplot.Scale] = {**linear, "y": {"distr": 3}}
        with self.folder:
            # a replay of the comparison: every variant's trajectory and path cut at one step
            steps = max(r.steps for r in cmp.results)
            slider = gui.add_slider(
                "replay step", min=0, max=max(1, steps - 1), step=1, initial_value=steps - 1
            )
            dt = float(cmp.results[0].scenario["dt"])
            player = SliderPlay(gui, slider, lambda: max(1, round(COMPARISON_SPEED * PLAY_PERIOD_S / dt)))
            paths = gui.add_image(paths_image(cmp), label="control-point paths on I₀")
            lines = self._drawn[: len(cmp.results)]
            slider.on_update(lambda ev: self._cut(cmp, lines, paths, int(ev.target.value)))
            self._drawn += [slider, player, paths]
            self.replay_slider, self.replay_player = slider, player
            for title, value, on_log in COMPARISON_CHARTS:
                data = aligned_curves(cmp, value)
                if on_log:
                    data = (data[0], *(log_drawable(y) for y in data[1:]))
                self._drawn.append(
                    gui.add_uplot(data, series, title=title, scales=log if on_log else linear, aspect=1.6)
                )

    @staticmethod
    def _cut(cmp: Comparison, lines: list[Any], paths: viser.GuiImageHandle, k: int) -> None:
        """The comparison as it was at step ``k``: each variant's trajectory and control-point path
        up to it (a variant that ended earlier is whole)."""
        T = reference_pose(cmp.results[0].scenario["world"]["distance"])
        for line, r in zip(lines, cmp.results, strict=True):
            line.points = _segments(transform_points(T, r.arrays["t_err"][: k + 1]))
        paths.image = paths_image(cmp, upto=k)


def plain(markdown: str) -> str:
    """A step's markdown as one paragraph of plain text: no emphasis marks or escapes (an escaped
    star, as in p\\*, stays a star)."""
    kept = "\x00"
    text = markdown.replace("\\*", kept).replace("*", "").replace("\\", "").replace(kept, "*")
    return " ".join(text.split())


def _cell(text: str) -> str:
    """A markdown table cell: no pipes or line breaks."""
    return text.replace("|", "\\|").replace("\n", " ")
