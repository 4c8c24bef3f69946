"""The browser view (viser): 3-D scene, image panels, live plots and the control panel.

A refresh thread reads the engine's snapshots at ``view_hz`` (10 Hz by default, ``dvs serve
--view-hz``) and updates every handle in place — one trajectory node whose points are replaced, one
frustum per camera whose pose and image change — never a new node per step.  The display rate is
decoupled from the control rate, and nothing is sent while no browser is connected.  While playing,
the status line and the panels of I and of the photometric error (the snapshot's views, made here at
first use, not in the engine thread; at most MAX_DUTY of this thread's time) follow at most at
``view_hz``; the charts and the I* panel (whose paths alone change) at most every PLOT_PERIOD_S; the
3-D scene at most at ``scene_hz`` (1 Hz by default, ``dvs serve --scene-hz``).  Each tick is one
message window.  The split is what a software-WebGL browser can afford: viser's client redraws the
3-D scene continuously for 0.25 s after any window with a 3-D change (≈ 0.25 s of a core here, a
frame taking 50–90 ms on SwiftShader), and not at all for a window of GUI-only changes.  The
textured objects are sent once per world, unlit and with the background cropped to what the cameras
see, which a software-WebGL browser draws several times faster.  Nothing here touches the Simulation.

Scene (world frame of dvs_core.world.scene, y down): the textured object and the background (its
texture muted so that it does not dominate), world axes, the reference camera c* (green frustum with
I*) and the current camera c (blue frustum with I), the camera trajectory so far, the robot's links
and p* (the control point's surface point, red: ground truth, drawn from the true K and the mesh).
A legend at the top of the View tab names each.  Panels: the reference image with the template, the
current image and the photometric error, each with the control point's whole planned path (24)
(thin green, drawn from step 0), the planned point so far (green) and the actual path (blue) as in
Fig. 2; uPlot charts of v (m/s), ω (deg/s), ε of the chosen error, the pose error (mm and deg, log
scale) and the RMS grey-level error (log scale) — the units of the figures (dvs_core.sim.figures).
"""

from __future__ import annotations

import html
import json
import struct
import sys
import threading
import time
import traceback
from collections.abc import Callable
from contextlib import AbstractContextManager
from typing import TYPE_CHECKING, Any

import numpy as np
import trimesh
import viser
import viser.transforms as vtf
from PIL import Image
from viser import uplot
from viser._gui_api import GuiApi
from viser._scene_api import SceneApi

from dvs_core.geometry import transform_points
from dvs_core.sim.overlay import GREEN, annotate, shrink, whole_planned_path

from .compare import ComparisonManager
from .controls import Controls
from .engine import Engine, SceneInfo, Snapshot
from .gui_guard import guard_gui_updates
from .lessons_gui import CARD_STYLE, LessonsTab
from .page_keys import HELP as KEYS_HELP
from .page_keys import install_keys
from .presenter import Roles
from .replay_view import ReplayPanel
from .settings import ERROR_LABELS
from .shared_windows import install as share_windows

if TYPE_CHECKING:  # app.sandbox builds Views: imported for the type only
    from .sandbox import Seats

PANEL_WIDTH = 320  # display width of the panel images, px
FRUSTUM_WIDTH = 160  # width of the images shown on the frustums, px
JPEG_QUALITY = 75
MAX_POINTS = 600  # plot samples per series (decimated beyond)
PLOT_PERIOD_S = 0.5  # the plots and the I* panel are re-sent at most this often while playing
SCENE_HZ = 1.0  # default rate of the 3-D scene's updates while playing (each costs the client ~0.25 s)
MAX_DUTY = 0.25  # the heavy views take at most this fraction of the refresh thread's time
FRUSTUM_SCALE = 0.12
FRUSTUM_LINE = 0.004  # frustum edges, m (viser's 0.02 made fat lines, most of a software frame's fill)
BACKGROUND_HALF = 1.0  # the 3-D view draws the background's central 2 m square (the cameras see ≈ 1 m)
XYZ = ("x", "y", "z")
T_LABEL = "t (s, simulated)"  # the loop's real rate is in the status line
STATUS_HTML = (  # data-dvs-playing: what the space key does (app.page_keys)
    '<div data-dvs-playing="{playing}" style="font-size:0.875rem;line-height:1.55;padding:0 0.75rem 0.5rem">'
    "{lines}</div>"
)
COLOURS = ("#d62728", "#2ca02c", "#1f77b4", "#ff7f0e", "#9467bd", "#8c564b")
REFERENCE_RGB, CURRENT_RGB, ROBOT_RGB, P_STAR_RGB = (0, 170, 0), (40, 90, 255), (255, 140, 0), (230, 30, 30)
MUTE = 0.3  # the background's texture keeps this much of its contrast, blended into MUTE_GREY
MUTE_GREY = 225.0
LOG_FLOOR = {"mm": 1e-3, "deg": 1e-4, "grey": 1e-2}  # log charts: smaller values are drawn at the floor
CLEARED = {  # the charts' one sample before a run's first step (chart_data): zero, or the log floor
    "t": np.zeros(1),
    "twist": np.zeros((1, 6)),
    "eps": np.zeros((1, 6)),
    "t_err_norm": np.full(1, np.nan),
    "r_err_deg": np.full(1, np.nan),
    "rms": np.full(1, np.nan),
}
LEGEND = (
    (REFERENCE_RGB, "▭", "reference camera c* (frustum with I*): the goal"),
    (CURRENT_RGB, "▭", "current camera c (frustum with the current I)"),
    (CURRENT_RGB, "━", "camera trajectory so far (comparison runs: one colour per variant)"),
    (P_STAR_RGB, "●", "p*: the control point of (11) on the object, seen from c* (red + in the images)"),
    (ROBOT_RGB, "━", "robot links (arm)"),
    (GREEN, "━", "images: planned path (24) of p*, whole (thin) and so far; blue: actual path"),
)

PARTS = ("scene", "images", "reference", "plots")  # what the refresh sends, each at its own rate
NODES = ("/world/axes", "/cameras/reference", "/cameras/current", "/trajectory", "/robot", "/p_star")


def legend_html() -> str:
    """The 3-D view's legend (HTML: a coloured mark per item)."""
    rows = "".join(
        f'<div><span style="color:rgb{rgb};font-weight:bold">{mark}</span> {text}</div>'
        for rgb, mark, text in LEGEND
    )
    return f'<div class="dvs-legend" style="font-size:0.8em;line-height:1.35">{rows}</div>'


def muted(texture: np.ndarray) -> np.ndarray:
    """A texture toned down for display: grey, MUTE of its contrast around the light MUTE_GREY."""
    t = np.asarray(texture, dtype=np.float32)
    grey = t.mean(axis=2, keepdims=True) if t.ndim == 3 else t
    out = np.clip(MUTE_GREY + MUTE * (grey - grey.mean()), 0, 255).astype(np.uint8)
    return np.repeat(out, 3, axis=2) if t.ndim == 3 else out


def log_values(y: np.ndarray, unit: str) -> np.ndarray:
    """Values for a log chart: NaN and values below LOG_FLOOR[unit] are drawn at the floor."""
    return np.maximum(np.nan_to_num(np.asarray(y, dtype=float), nan=LOG_FLOOR[unit]), LOG_FLOOR[unit])


def _wxyz(T: np.ndarray) -> np.ndarray:
    return vtf.SO3.from_matrix(T[:3, :3]).wxyz


def textured(mesh: trimesh.Trimesh, texture: np.ndarray) -> trimesh.Trimesh:
    """A copy of ``mesh`` whose UV visual carries ``texture`` (for the glTF export viser sends)."""
    out = mesh.copy()
    assert isinstance(mesh.visual, trimesh.visual.TextureVisuals)  # scene objects are UV-mapped
    matte = trimesh.visual.material.PBRMaterial(
        baseColorTexture=Image.fromarray(texture), metallicFactor=0.0, roughnessFactor=1.0
    )
    out.visual = trimesh.visual.TextureVisuals(uv=np.asarray(mesh.visual.uv), material=matte)
    return out


def unlit_glb(mesh: trimesh.Trimesh) -> bytes:
    """The binary glTF of a textured mesh with its materials marked KHR_materials_unlit: the client
    shows the texture as it is (it already carries the renderer's shading) with a flat shader, which
    a software-WebGL browser fills several times faster than the lit PBR one."""
    glb = trimesh.exchange.gltf.export_glb(mesh)
    (n_json,) = struct.unpack_from("<I", glb, 12)
    doc = json.loads(glb[20 : 20 + n_json])
    for material in doc.get("materials", []):
        material.setdefault("extensions", {})["KHR_materials_unlit"] = {}
    doc["extensionsUsed"] = sorted({*doc.get("extensionsUsed", []), "KHR_materials_unlit"})
    body = json.dumps(doc, separators=(",", ":")).encode()
    body += b" " * (-len(body) % 4)  # chunks are 4-byte aligned, JSON padded with spaces
    rest = glb[20 + n_json :]  # the binary chunk, unchanged
    return (
        struct.pack("<4sII", b"glTF", 2, 12 + 8 + len(body) + len(rest))
        + struct.pack("<I4s", len(body), b"JSON")
        + body
        + rest
    )


def displayed(name: str, mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """The part of an object the 3-D view draws: all of it, but only the central square of half-side
    BACKGROUND_HALF of the background plane (6 m wide: its far parts only cost the client fill)."""
    if name != "background":
        return mesh
    corners = mesh.vertices[mesh.faces][:, :, :2]
    keep = np.nonzero((np.abs(corners) <= BACKGROUND_HALF + 1e-9).all(axis=(1, 2)))[0]
    if not len(keep):
        return mesh
    central = mesh.submesh([keep], append=True)
    assert isinstance(central, trimesh.Trimesh)  # append=True: one mesh, not a list
    return central


def _segments(points: np.ndarray) -> np.ndarray:
    """(N, 3) polyline → (max(N−1, 1), 2, 3) segments (a zero-length one for fewer than 2 points)."""
    p = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    if len(p) < 2:
        p = np.vstack([p, p]) if len(p) else np.zeros((2, 3), np.float32)
    return np.stack([p[:-1], p[1:]], axis=1)


def _decimate(n: int) -> slice:
    return slice(None, None, max(1, -(-n // MAX_POINTS)))


def chart_data(tel: dict[str, np.ndarray]) -> tuple[tuple[np.ndarray, ...], ...]:
    """The data of the charts v, ω, ε, pose error and RMS, in that order: (t, y₁, …) of each, decimated
    to MAX_POINTS samples, in the charts' units (m/s, deg/s, mm, deg, grey levels).

    Before the run's first step (no sample) each chart gets CLEARED's one sample at t = 0, never
    zero-length arrays: viser's client keeps a chart's x range relative to the extent of its x data,
    and the extent of no data (+∞ to −∞) makes that relative range NaN for good — the chart's x scale
    stays unset and no line is drawn after a reset or a new run until the page is reloaded.  One
    sample has a zero extent, which the client leaves alone."""
    if not len(tel["t"]):
        tel = CLEARED
    d = _decimate(len(tel["t"]))
    t = tel["t"][d]
    tw, eps = tel["twist"][d], tel["eps"][d]
    mm, deg = log_values(1000.0 * tel["t_err_norm"][d], "mm"), log_values(tel["r_err_deg"][d], "deg")
    return (
        (t, *tw[:, :3].T),
        (t, *np.degrees(tw[:, 3:]).T),
        (t, *eps.T),
        (t, mm, deg),
        (t, log_values(tel["rms"][d], "grey")),
    )


class View:
    """One engine drawn in one scope of a viser server: the panel (status, run buttons, the View and
    Settings tabs) on ``gui`` and the 3-D scene on ``scene``.  ``atomic`` makes one message window of
    a tick, ``looking`` says whether anyone sees the scope, ``aim`` points its camera at the scene.

    The presenter's view (:class:`Viewer`) draws in the server's scope, which every page shows; a
    student's own run (app.sandbox) in that student's client scope, whose widgets and scene nodes
    of the same names shadow the server's on that one page (viser's per-client ``ClientHandle.gui``
    and ``.scene``).  :meth:`refresh` and the refresh thread bring it up to the engine's snapshot."""

    def __init__(
        self,
        engine: Engine,
        gui: GuiApi,
        scene: SceneApi,
        *,
        atomic: Callable[[], AbstractContextManager[None]],
        looking: Callable[[], bool],
        aim: Callable[[np.ndarray, np.ndarray, np.ndarray], None],
        view_hz: float = 10.0,
        scene_hz: float = SCENE_HZ,
    ) -> None:
        for name, hz in (("view_hz", view_hz), ("scene_hz", scene_hz)):
            if not (np.isfinite(hz) and 0 < hz <= 60):
                raise ValueError(f"{name} must be in (0, 60], got {hz!r}")
        self.engine, self.gui, self.scene = engine, gui, scene
        self._atomic, self._looking, self._aim = atomic, looking, aim
        self.period = 1.0 / view_hz
        self.scene_period = 1.0 / scene_hz
        self.controls = Controls(gui, engine)
        gui.add_html(CARD_STYLE)  # the lesson cards' style, whichever tab is open
        self.tabs = gui.add_tab_group()
        with self.tabs.add_tab("View"):
            self.replay = ReplayPanel(gui, engine, redraw=self.refresh)  # first: beside the images
            with gui.add_folder("3-D view legend"):
                self.legend = gui.add_html(legend_html())
                gui.add_html(f'<div style="font-size:0.8em">{KEYS_HELP}</div>')
            self._build_panels(engine.snapshot)
        with self.tabs.add_tab("Settings"):
            self.controls.add_settings()
        self._drawn_run = -1
        self._drawn_world: str | None = None  # the world spec whose meshes are on screen
        self._meshes: list[viser.GlbHandle] = []  # the objects of that world
        self._p_star_run = -1  # the run whose p* is placed in the 3-D view
        self._drawn_version = -1
        self._due = dict.fromkeys(PARTS, -np.inf)  # next update of each part while playing
        self.sent = dict.fromkeys(PARTS, 0)  # updates sent so far, per part
        self._refresh_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="dvs-viewer", daemon=True)

    # ------------------------------------------------------------------ construction
    def _build_panels(self, snap: Snapshot) -> None:
        gui = self.gui
        blank, _ = shrink(snap.views.reference, PANEL_WIDTH)
        with gui.add_folder("Images (Fig. 2: planned path green, actual blue, p* red)"):
            self.img_reference = gui.add_image(
                blank, label="reference I* + template", format="jpeg", jpeg_quality=JPEG_QUALITY
            )
            self.img_current = gui.add_image(
                blank, label="current I", format="jpeg", jpeg_quality=JPEG_QUALITY
            )
            self.img_error = gui.add_image(
                blank, label="photometric error", format="jpeg", jpeg_quality=JPEG_QUALITY
            )
        v, w, eps, pose, rms = chart_data(snap.telemetry())
        x_axis: dict[str, uplot.Scale] = {"x": {"time": False}}
        with gui.add_folder("Plots"):
            self.plot_v = gui.add_uplot(
                v,
                self._series(T_LABEL, [f"v{a} m/s" for a in XYZ]),
                title="v",
                scales=x_axis,
                aspect=2.0,
            )
            self.plot_w = gui.add_uplot(
                w,
                self._series(T_LABEL, [f"ω{a} deg/s" for a in XYZ]),
                title="ω",
                scales=x_axis,
                aspect=2.0,
            )
            self.plot_eps = gui.add_uplot(
                eps,
                self._series(T_LABEL, [f"εv{a}" for a in XYZ] + [f"εω{a}" for a in XYZ]),
                title=self._eps_title(snap),
                scales=x_axis,
                aspect=2.0,
            )
            log: uplot.Scale = {"distr": 3, "log": 10}
            self.plot_pose = gui.add_uplot(
                pose,
                (
                    {"label": T_LABEL},
                    {"label": "|t| mm", "stroke": COLOURS[0], "scale": "mm"},
                    {"label": "|θu| deg", "stroke": COLOURS[2], "scale": "deg"},
                ),
                title="pose error (ground truth), log scale: |t| mm left, |θu| deg right",
                aspect=2.0,
                scales={**x_axis, "mm": log, "deg": log},
                axes=({}, {"scale": "mm", "side": 3}, {"scale": "deg", "side": 1, "grid": {"show": False}}),
            )
            self.plot_rms = gui.add_uplot(
                rms,
                self._series(T_LABEL, ["RMS grey levels"]),
                title=self._rms_title(snap),
                scales={**x_axis, "y": log},
                aspect=2.0,
            )
        self.charts = (self.plot_v, self.plot_w, self.plot_eps, self.plot_pose, self.plot_rms)

    @staticmethod
    def _eps_title(snap: Snapshot) -> str:
        if snap.scenario.method == "photometric":
            return "the photometric law's step δ = −ξ/λ (m, rad at the assumed depth)"
        return f"control error ε: {ERROR_LABELS[snap.scenario.control.error]}"

    @staticmethod
    def _rms_title(snap: Snapshot) -> str:
        what = "I − I* (photometric VS)" if snap.scenario.method == "photometric" else "(32)"
        return f"RMS grey-level error of {what}, log scale"

    @staticmethod
    def _series(x: str, labels: list[str]) -> tuple[uplot.Series, ...]:
        lines: list[uplot.Series] = [
            {"label": lab, "stroke": COLOURS[i], "width": 1.5} for i, lab in enumerate(labels)
        ]
        return ({"label": x}, *lines)

    def _draw_scene(self, info: SceneInfo, snap: Snapshot) -> None:
        """(Re)create the static part of the scene for a new run; names are fixed, so nodes are replaced.

        The textured meshes (a glTF export each) are re-sent only when the world's geometry or
        textures changed — a reset of the same scenario keeps them."""
        scene = self.scene
        world = snap.scenario.world.model_dump_json(exclude={"lighting", "lighting_changes", "noise_sigma"})
        if world != self._drawn_world:
            names = {f"/world/{name}" for name, *_ in info.objects}
            for handle in self._meshes:  # another object: the old one must not stay in the scene
                if handle.name not in names:  # (a node of the same name is replaced by its add)
                    handle.remove()
            self._meshes = [
                scene.add_glb(
                    f"/world/{name}",
                    unlit_glb(
                        textured(displayed(name, mesh), muted(texture) if name == "background" else texture)
                    ),
                    wxyz=_wxyz(T_wo),
                    position=T_wo[:3, 3],
                    cast_shadow=False,
                    receive_shadow=False,
                )
                for name, mesh, texture, T_wo in info.objects
            ]
            self._drawn_world = world
        scene.add_frame("/world/axes", axes_length=0.15, axes_radius=0.004)
        self._frame_view(info, snap)
        cam = info.camera
        fov, aspect = 2.0 * np.arctan2(cam.height / 2.0, cam.av), cam.width / cam.height
        ref, _ = shrink(snap.views.reference, FRUSTUM_WIDTH)
        initial, _ = shrink(snap.views.initial, FRUSTUM_WIDTH)
        scene.add_camera_frustum(
            "/cameras/reference",
            fov,
            aspect,
            scale=FRUSTUM_SCALE,
            thickness=FRUSTUM_LINE,
            color=REFERENCE_RGB,
            image=ref,
            wxyz=_wxyz(info.T_wc_ref),
            position=info.T_wc_ref[:3, 3],
        )
        self.frustum = scene.add_camera_frustum(
            "/cameras/current",
            fov,
            aspect,
            scale=FRUSTUM_SCALE,
            thickness=FRUSTUM_LINE,
            color=CURRENT_RGB,
            image=initial,
        )
        scene.add_label("/cameras/reference/label", "c*", anchor="bottom-center")
        scene.add_label("/cameras/current/label", "c", anchor="bottom-center")
        self.trajectory = scene.add_line_segments(
            "/trajectory", _segments(snap.T_wc[None, :3, 3]), CURRENT_RGB, thickness=0.004
        )
        self.robot = scene.add_line_segments("/robot", _segments(snap.links), ROBOT_RGB, thickness=0.012)
        # p*: placed once chosen at step 0 (_place_p_star); its ray runs from c* to it
        self.p_star = scene.add_icosphere(
            "/p_star", radius=0.012, color=P_STAR_RGB, cast_shadow=False, receive_shadow=False, visible=False
        )
        self.p_star_ray = scene.add_line_segments(
            "/p_star/ray", _segments(np.zeros((1, 3))), P_STAR_RGB, thickness=0.002
        )
        scene.add_label("/p_star/label", "p*", anchor="bottom-left")
        self._p_star_run = -1
        self.plot_eps.title = self._eps_title(snap)
        self.plot_rms.title = self._rms_title(snap)

    def _frame_view(self, info: SceneInfo, snap: Snapshot) -> None:
        """Point the initial viewpoint of new clients at the object, both cameras and the robot."""
        pts = np.vstack([np.zeros((1, 3)), info.T_wc_ref[None, :3, 3], snap.T_wc[None, :3, 3], snap.links])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        centre, extent = 0.5 * (lo + hi), float(np.linalg.norm(hi - lo))
        side = np.array([1.0, -0.7, -1.0]) / np.linalg.norm([1.0, -0.7, -1.0])  # right, above, behind
        up = np.array([0.0, -1.0, 0.0])
        right = np.cross(-side, up)  # screen-right of a camera looking along −side
        look_at = centre + right / np.linalg.norm(right) * 0.25 * extent  # content left of the panel
        self._aim(centre + side * (0.8 * extent + 0.35), look_at, up)

    # ------------------------------------------------------------------ refresh
    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        """End the refresh thread (the widgets and nodes stay: their scope removes them)."""
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(10.0)

    def _loop(self) -> None:
        while not self._stop.is_set():
            t = time.perf_counter()
            try:
                with self._refresh_lock:
                    self._refresh(self._shown(), force=False)
            except Exception:  # a display fault must not end the view: report it, try again next tick
                traceback.print_exc(file=sys.stderr)
            self._stop.wait(max(0.0, self.period - (time.perf_counter() - t)))

    def refresh(self) -> None:
        """Bring every handle up to the latest snapshot now (no-op if nothing changed)."""
        with self._refresh_lock:  # the refresh thread, or a caller that wants it done now
            self._refresh(self._shown(), force=True)

    def _shown(self) -> Snapshot:
        """What the view draws: the live run, or the step a replay shows (app.replay_view)."""
        live = self.engine.snapshot
        self.replay.sync(live)
        return self.replay.shown(live)

    def _refresh(self, snap: Snapshot, *, force: bool) -> None:
        if not force and not self._looking():
            return  # nobody is looking: even the status line would cost the loop for nothing
        with self._atomic():  # one message window per tick: the client applies it at once
            self._update(snap, force=force)

    def _update(self, snap: Snapshot, *, force: bool) -> None:
        # every tick: the settings (a rejected GUI edit is put back) and the status line
        self.sync(snap)
        status = status_line(snap, self.controls.error)
        if self.controls.status.content != status:
            self.controls.status.content = status
        if snap.version == self._drawn_version:
            return
        new_run = snap.run != self._drawn_run
        if new_run:
            self._draw_scene(snap.scene, snap)
            self._drawn_run = snap.run
        every = force or new_run or not snap.playing  # else each part when it is due
        t0 = time.perf_counter()
        due = {part: every or t0 >= when for part, when in self._due.items()}
        due["images"] |= due["scene"]  # the current frustum shows the current panel's image
        if not (due["images"] or due["plots"]):
            return
        self._drawn_version = snap.version
        tel = snap.telemetry()
        if due["scene"]:
            self._scene(snap, tel)
            self._due["scene"] = t0 + self.scene_period
        due["reference"] &= due["images"]
        if due["images"]:
            self._images(snap, tel, reference=due["reference"])  # makes the snapshot's views: costly
            self._due["images"] = t0 + max(self.period, (time.perf_counter() - t0) / MAX_DUTY)
            self._due["reference"] = t0 + PLOT_PERIOD_S if due["reference"] else self._due["reference"]
        if due["plots"]:
            self._plots(tel)
            self._due["plots"] = t0 + PLOT_PERIOD_S
        for part, sent in due.items():
            self.sent[part] += sent

    def sync(self, snap: Snapshot) -> None:
        """What follows the snapshot at every tick besides the drawing: the settings' widgets."""
        self.controls.sync(snap)

    def _scene(self, snap: Snapshot, tel: dict[str, np.ndarray]) -> None:
        """The 3-D nodes that follow the run: the current camera (pose and image), its trajectory,
        the robot's links, and p* once it is chosen."""
        if snap.p_star is not None and self._p_star_run != snap.run:
            self._place_p_star(snap, snap.p_star)
        self.frustum.wxyz, self.frustum.position = _wxyz(snap.T_wc), snap.T_wc[:3, 3]
        v = snap.views
        self.frustum.image = shrink(v.initial if v.current is None else v.current, FRUSTUM_WIDTH)[0]
        self.trajectory.points = _segments(self._trajectory(snap, tel["t_err"]))
        self.robot.points = _segments(snap.links)

    @staticmethod
    def _trajectory(snap: Snapshot, t_err: np.ndarray) -> np.ndarray:
        """Camera centres so far in the world: T_wc* · t of each T_c*c, then the current one."""
        return np.vstack([transform_points(snap.scene.T_wc_ref, t_err), snap.T_wc[None, :3, 3]])

    def _place_p_star(self, snap: Snapshot, p_star: tuple[float, float]) -> None:
        """Show p* in the 3-D view once it is chosen (step 0): where c*'s ray through it meets the
        object (ground truth: the true K and the mesh; display only), with that ray from c*."""
        self._p_star_run = snap.run
        hit = surface_point(snap.scene, p_star)
        if hit is not None:
            self.p_star.position = hit
            self.p_star_ray.points = _segments(np.vstack([snap.scene.T_wc_ref[:3, 3], hit]) - hit)
            self.p_star.visible = True

    def _images(self, snap: Snapshot, tel: dict[str, np.ndarray], *, reference: bool = True) -> None:
        """The image panels; I* (whose paths alone change) only with ``reference``."""
        v = snap.views
        paths: dict[str, Any] = {  # annotate's keyword arguments
            "plan": whole_planned_path(tel, snap.p_star, snap.scenario.control.law),
            "planned": tel["cp_planned"],
            "actual": tel["cp_actual"],
            "p_star": snap.p_star,
        }
        if reference:
            ref, s = shrink(v.reference, PANEL_WIDTH)
            self.img_reference.image = annotate(ref, box=snap.feature_box, scale=s, **paths)
        current = v.initial if v.current is None else v.current  # before step 0: what it will see
        error = v.initial_error if v.error is None else v.error
        cur, s = shrink(current, PANEL_WIDTH)
        self.img_current.image = annotate(cur, scale=s, **paths)
        err, s = shrink(error, PANEL_WIDTH)
        self.img_error.image = annotate(err, box=snap.feature_box, scale=s, **paths)

    def _plots(self, tel: dict[str, np.ndarray]) -> None:
        """Every chart from the telemetry (cleared before the run's first step: see chart_data)."""
        for chart, data in zip(self.charts, chart_data(tel), strict=True):
            chart.data = data


class Viewer(View):
    """The viser server of the demonstrator and the presenter's view on it (the server's scope:
    every page shows it), with the Lessons tab; ``start()`` launches its refresh thread.  With
    ``sandboxes`` (a presenter key, and own runs allowed), a watching student may take an own run
    (app.sandbox)."""

    def __init__(
        self,
        engine: Engine,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        view_hz: float = 10.0,
        scene_hz: float = SCENE_HZ,
        roles: Roles,
        comparisons: ComparisonManager,
        sandboxes: Seats | None = None,
    ) -> None:
        share_windows()  # before any viewer connects: caught-up viewers share each window's encoding
        server = viser.ViserServer(host=host, port=port, verbose=False)
        self.server = server
        self.roles = roles
        self.roles.attach(server)  # each connection's role, before any of its messages
        # before any widget exists: each GUI message is checked against its widget when it comes, so
        # the widgets built below and those added later are all covered
        guard_gui_updates(server, self.roles.drives)
        install_keys(server)
        server.scene.set_up_direction("-y")
        server.scene.add_light_ambient("/light", intensity=0.6)
        # no shadow maps: the 6 m background filling the shadow pass cost a software-WebGL client
        # ~0.6 s per frame (the textures carry the renderer's own shading anyway)
        server.scene.configure_default_lights(cast_shadow=False)
        server.scene.configure_environment_map(None)
        # no share button: the guard refuses its request (a public tunnel to the viewer)
        server.gui.configure_theme(control_width="large", show_share_button=False)
        super().__init__(
            engine,
            server.gui,
            server.scene,
            atomic=server.atomic,
            looking=lambda: bool(server.get_clients()),
            aim=self._aim_new_clients,
            view_hz=view_hz,
            scene_hz=scene_hz,
        )
        with self.tabs.add_tab("Lessons"):  # the lessons are the presenter's: an own run has none
            self.lessons = LessonsTab(server, engine, comparisons)
        self.seats = sandboxes
        if sandboxes is not None:
            sandboxes.attach(self)

    def _aim_new_clients(self, position: np.ndarray, look_at: np.ndarray, up: np.ndarray) -> None:
        cam = self.server.initial_camera
        cam.position, cam.look_at, cam.up = position, look_at, tuple(up)

    def sync(self, snap: Snapshot) -> None:
        super().sync(snap)
        self.lessons.sync(snap)  # a scenario switched by hand leaves the lesson

    def stop(self) -> None:
        if self.seats is not None:
            self.seats.close()
        super().stop()
        self.server.stop()


def surface_point(info: SceneInfo, p_star: tuple[float, float]) -> np.ndarray | None:
    """The first object point on the reference camera's ray through pixel p* (world frame), or None.
    Uses the TRUE camera and the meshes: for the display, never for the method."""
    K = info.camera
    d_c = np.array([(p_star[0] - K.u0) / K.au, (p_star[1] - K.v0) / K.av, 1.0])
    origin, direction = info.T_wc_ref[:3, 3], info.T_wc_ref[:3, :3] @ d_c
    best: tuple[float, np.ndarray] | None = None
    for _, mesh, _, T_wo in info.objects:
        R, t = T_wo[:3, :3], T_wo[:3, 3]
        hits, _, _ = mesh.ray.intersects_location([R.T @ (origin - t)], [R.T @ direction])
        for h in hits:
            w = R @ h + t
            dist = float(np.linalg.norm(w - origin))
            if best is None or dist < best[0]:
                best = (dist, w)
    return None if best is None else best[1]


def _fmt(value: float, spec: str, unit: str = "") -> str:
    """``value`` formatted (with its unit), or "—" when it is not known (NaN)."""
    return f"{value:{spec}}{unit}" if np.isfinite(value) else "—"


def status_line(snap: Snapshot, gui_error: str = "") -> str:
    """HTML (viser's HTML widget: a tenth of a markdown one's cost to the page at every tick): phase
    (the engine's notice instead while it has one, e.g. the estimator's warm-up: why nothing moves
    yet), step, simulated time and the loop's real rate, in steps/s and as simulated seconds per real
    second; what the method sees (‖ε_v‖, ‖ε_ω‖ of the control error, the RMS grey-level error of the
    registration (32)); the ground-truth pose error (final when done).  Unknown values (before step 0,
    a rate while paused) read "—"."""
    ev, ew = (float(np.linalg.norm(snap.eps[i : i + 3])) for i in (0, 3))
    sym = "δ" if snap.scenario.method == "photometric" else "ε"  # the law's step: its module docstring
    t_mm, r_deg = 1000.0 * float(np.linalg.norm(snap.t_err)), float(np.degrees(np.linalg.norm(snap.r_err)))
    final = "final " if snap.phase not in ("ready", "running") else ""
    name, phase = html.escape(snap.scenario.name), html.escape(snap.notice or snap.phase)
    head = f"<b>{name}</b> · <b>{phase}</b>{' (playing)' if snap.playing else ''}"
    rate = f"{snap.hz:.1f} steps/s ({snap.hz * snap.scenario.dt:.2f}× real time)" if snap.hz > 0 else "—"
    lines = [
        f"{head} · step {snap.k} · simulated t {_fmt(snap.t, '.2f', ' s')} · real rate {rate}",
        f"{final}method: ‖{sym}v‖ {_fmt(ev, '.2e')} · ‖{sym}ω‖ {_fmt(ew, '.2e')} · "
        f"RMS {_fmt(snap.rms, '.2f')} grey",
        f"{final}ground truth: pose error {t_mm:.2f} mm / {r_deg:.3f}°",
    ]
    lines += [f"<i>{html.escape(m)}</i>" for m in (snap.reason, snap.message, gui_error) if m]
    return STATUS_HTML.format(playing=int(snap.playing), lines="<br>".join(lines))
