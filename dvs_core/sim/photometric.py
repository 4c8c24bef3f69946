"""The closed loop of photometric visual servoing (Collewet & Marchand 2011), the baseline of the
direct methods, run on a :class:`~dvs_core.scenarios.Scenario`'s world.

Each step: render (true camera, world) → grey image → the photometric law
(:mod:`dvs_core.control.photometric`, which sees only the images and K̂) → robot → integrate
T_wc ← T_wc · exp(ξ^ dt) (docs/design.md §2). The world is built from the scenario with the same
builders and fields as :class:`~dvs_core.sim.loop.Simulation` (scene, renderer, reference pose,
initial displacement T_c*c, robot, lighting, noise). Ground truth — the true pose and the object
mask — serves only the view check and the report.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..camera import SharedCamera
from ..control.photometric import PhotometricOptions, PhotometricServo, photometric_stop
from ..estimation.template import as_channels
from ..scenarios import Scenario
from ..world.groundtruth import pose_error
from ..world.renderer import Frame, Renderer
from ..world.robots import make_robot
from ..world.scene import reference_pose
from .loop import render_at, scene_of

F64 = NDArray[np.float64]

__all__ = ["PhotometricRun", "run_photometric"]


@dataclass(frozen=True)
class PhotometricRun:
    """How a photometric run ended.

    steps:        twists commanded.
    reason:       why it stopped ("converged: …", "budget: …", "diverged: …", "lost: …").
    converged:    the stop rule Σe² ≤ threshold was met.
    sse:          Σ (I − I*)² of every image seen (steps + 1 entries), grey².
    translation_mm, rotation_deg: the true pose error T_c*c at the end (ground truth, report only).
    twists:       (steps, 6) commanded ξ = (v, ω).
    """

    steps: int
    reason: str
    converged: bool
    sse: list[float]
    translation_mm: float
    rotation_deg: float
    twists: F64 = field(repr=False)


def _rising(sse: list[float], steps: int) -> bool:
    """Σe² grew at each of the last ``steps`` steps."""
    if len(sse) <= steps:
        return False
    tail = np.asarray(sse[-steps - 1 :])
    return bool(np.all(np.diff(tail) > 0))


def run_photometric(
    scenario: Scenario,
    options: PhotometricOptions | None = None,
    *,
    renderer: Renderer | None = None,
    diverge_steps: int = 20,
    min_visible: float | None = None,
    v_max: float = np.inf,
    w_max: float = np.inf,
) -> PhotometricRun:
    """Servo the camera of ``scenario`` from its initial pose to the reference image I* by the
    photometric law of ``options`` (its step budget and Σe² threshold are the stop rule).

    The images are converted to grey as the estimators take them
    (:func:`~dvs_core.estimation.template.as_channels`); the robot is the scenario's (``v_max``,
    ``w_max`` bound a free flyer's speeds: none by default, as ViSP's simulated camera). The run also
    stops when Σe² grew at each of ``diverge_steps`` steps in a row, or when less than ``min_visible``
    (default: the scenario's ``stop.min_visible``) of the feature pixels see the object. ``renderer``
    may be given to reuse one built for the same scenario's scene and camera.
    """
    s = scenario
    options = options if options is not None else PhotometricOptions()
    if isinstance(diverge_steps, bool) or not isinstance(diverge_steps, int) or diverge_steps < 1:
        raise ValueError(f"diverge_steps must be an integer >= 1, got {diverge_steps!r}")
    visible_floor = s.stop.min_visible if min_visible is None else float(min_visible)
    if not 0.0 <= visible_floor <= 1.0:
        raise ValueError(f"min_visible must lie in [0, 1], got {min_visible!r}")
    if renderer is None:
        renderer = Renderer(scene_of(s), s.camera.camera())
    rng = np.random.default_rng(s.world.seed)

    def render(T_wc: F64, k: int) -> Frame:
        return render_at(renderer, s, T_wc, k, rng)

    def grey(frame: Frame) -> F64:
        return np.asarray(as_channels(frame.image, False), dtype=np.float64)

    T_wc_ref = reference_pose(s.world.distance)
    servo = PhotometricServo(SharedCamera(s.assumed.camera(s.camera)), grey(render(T_wc_ref, 0)), options)
    robot_kw: dict[str, object] = {"v_max": v_max, "w_max": w_max} if s.robot.kind == "free" else {}
    robot = make_robot(s.robot.kind, T_wc_ref @ s.initial.pose(), **robot_kw)
    b = options.border
    sse: list[float] = []
    twists: list[F64] = []
    reason = ""
    converged = False
    for k in range(options.max_steps + 1):
        frame = render(robot.T_wc, k)
        visible = float(np.mean(frame.mask[b:-b, b:-b]))
        xi, e2 = servo.twist(grey(frame), k)
        sse.append(e2)
        stop = photometric_stop(e2, k, options)
        if stop is not None:
            reason, converged = stop, stop.startswith("converged")
            break
        if visible < visible_floor:
            reason = f"lost: {visible:.0%} of the feature pixels see the object (< {visible_floor:.0%})"
            break
        if _rising(sse, diverge_steps):
            reason = f"diverged: Σe² grew at each of the last {diverge_steps} steps, to {e2:.4g}"
            break
        twists.append(xi)
        robot.step(xi, s.dt)
    metres, deg = pose_error(robot.T_wc, T_wc_ref)
    return PhotometricRun(
        steps=len(twists),
        reason=reason,
        converged=converged,
        sse=sse,
        translation_mm=1000.0 * metres,
        rotation_deg=deg,
        twists=np.asarray(twists, dtype=np.float64).reshape(-1, 6),
    )
