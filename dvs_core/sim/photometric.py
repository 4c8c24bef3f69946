"""The closed loop of photometric visual servoing (Collewet & Marchand 2011), the baseline of the
direct methods, on a :class:`~dvs_core.scenarios.Scenario` whose ``method`` is "photometric".

Each step: render (true camera, world) → grey image → the photometric law
(:mod:`dvs_core.control.photometric`, which sees only the images and K̂) → robot → integrate
T_wc ← T_wc · exp(ξ^ dt) (docs/design.md §2).  The world, the robot, K̂'s owner, the run's phase and
its telemetry are those of every method (:class:`~dvs_core.sim.loop.ClosedLoop`).

The supervision, in the order it is applied to each image:

- **converged**, when the image also matches I* (below; else **suspect**): ViSP's rule
  Σe² ≤ ``photometric.sse_threshold`` when that is set; otherwise the law's
  step settles, as the DVS loop's ε does (:class:`~dvs_core.sim.watch.SettledError`).  The step read is
  δ = −ξ/λ = (H + μ diag H)⁻¹ Lᵀ e, the displacement (m, rad, at the assumed depth) the law estimates
  from the image error; the run has converged when δ and the mean δ of the last SETTLE steps are within
  ``stop.tol_v`` (m) and ``stop.tol_w`` (rad).  δ is what the telemetry's ε holds for this method.
  The step also settles where Σe² has a local minimum, or where the image error is one the law is
  blind to (Lᵀe ≈ 0), so at convergence the image is compared with I* over the feature pixels by the
  goal check of DVS (:mod:`~dvs_core.sim.goal`: ZNCC ≥ 0.5, the noise σ estimated from I* itself).
- **diverged**: Σe² grew at each of the last :data:`DIVERGE_STEPS` steps — the law has left its basin.
- **lost**: less than ``stop.min_visible`` of the object's surface seen in I* is still in view (inside
  the feature pixels, in front of the camera).  The photometric law has no model of the object, so this
  is the simulator's safety check and reads the ground truth (the reference depth and the true pose),
  as a real cell's workspace limits would stop a robot.
- **budget**: ``stop.max_steps`` images seen.
"""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import NDArray

from ..control import converged
from ..control.photometric import PhotometricServo
from ..estimation.template import as_channels
from ..geometry import relative_rt
from ..scenarios import Scenario
from .goal import MIN_ZNCC, GoalCheck, compare_region, noise_sigma
from .loop import ClosedLoop, Phase, StepInfo
from .watch import SETTLE, SettledError

F64 = NDArray[np.float64]

__all__ = ["DIVERGE_STEPS", "PhotometricSimulation"]

DIVERGE_STEPS = 20
"""Steps in a row of growing Σe² that stop the run: far from the goal the error of a converging run
still rises now and then for a few steps, as the law's linearisation swings the camera."""


_VIEW_STRIDE = 4
"""The view check samples every 4th feature pixel each way: a share needs no more."""


def _grey(frame_image: np.ndarray) -> F64:
    """The grey image the law compares, as the estimators take it."""
    return np.asarray(as_channels(frame_image, False), dtype=np.float64)


class PhotometricSimulation(ClosedLoop):
    """One closed-loop run of photometric visual servoing, stepped by the caller (module docstring).

    >>> sim = PhotometricSimulation(load_scenario("plane").with_overrides({"method": "photometric"}))
    >>> result = sim.run()
    """

    def __init__(self, scenario: Scenario) -> None:
        super().__init__(scenario)
        s = scenario
        self.servo = PhotometricServo(
            self.intrinsics, _grey(self.reference_frame.image), s.photometric.options(s.stop.max_steps)
        )
        b = s.photometric.border
        w, h = self.true_camera.size
        self.feature_box = (b, b, w - 2 * b, h - 2 * b)
        self.sse: list[float] = []  # Σe² of every image seen
        self.settled = SettledError()  # the mean step δ the convergence test reads (watch.py)
        self._object_points = self._reference_surface()  # ground truth: the view check
        self._noise = noise_sigma(self.servo.desired_image)  # I*'s own: the goal check's noise

    def _feature_pixels(self, stride: int = 1) -> np.ndarray:
        """The feature pixels (every ``stride``-th each way) as a mask of the whole image."""
        x0, y0, w, h = self.feature_box
        inside = np.zeros(self.reference_frame.mask.shape, dtype=bool)
        inside[y0 : y0 + h : stride, x0 : x0 + w : stride] = True
        return inside

    def _reference_surface(self) -> F64:
        """GROUND TRUTH for the view check: 3-D points (N, 3), reference camera frame, of the object
        seen in I* at the feature pixels (every :data:`_VIEW_STRIDE`-th pixel each way)."""
        ref = self.reference_frame
        vs, us = np.nonzero(self._feature_pixels(_VIEW_STRIDE) & ref.mask)
        return ref.camera.backproject(np.stack([us, vs], axis=1), ref.depth[vs, us])

    def object_in_view(self) -> float:
        """GROUND TRUTH: the share of the object's surface seen in I* that the camera sees now inside
        the feature pixels (occlusion aside)."""
        if len(self._object_points) == 0:
            return 0.0
        R, t = relative_rt(self.robot.T_wc, self.T_wc_ref)
        m = self._object_points @ R.T + t
        front = m[:, 2] > 1e-6
        uv = self.true_camera.project(m[front])
        seen = self.true_camera.in_image(uv, margin=self.scenario.photometric.border)  # the feature box
        return float(np.count_nonzero(seen)) / len(self._object_points)

    # ------------------------------------------------------------------ live changes
    def update(self, overrides: dict) -> Scenario:
        """Apply overrides of :data:`LIVE_PREFIXES` from the next step on: the law's gain and damping,
        K̂ (the servo rebuilds s* and L(I*) for it), the lighting and noise, the stopping rules.
        Anything else raises ValueError naming the key; a bad value changes nothing."""
        new = self._take_live(overrides)
        self.servo.options = new.photometric.options(new.stop.max_steps)
        self.settled.restart()  # a new gain or K̂ moves δ by itself
        return new

    # ------------------------------------------------------------------ what the views show
    def error_crop(self, image: np.ndarray, info: StepInfo) -> np.ndarray | None:
        """I − I* over the feature pixels: the error the law drives to zero."""
        x0, y0, w, h = self.feature_box
        diff = _grey(image) - self.servo.desired_image
        return np.asarray(diff[y0 : y0 + h, x0 : x0 + w], dtype=np.float32)

    def feature_mask(self) -> np.ndarray:
        """Every pixel of the feature box."""
        return np.ones((self.feature_box[3], self.feature_box[2]), dtype=bool)

    # ------------------------------------------------------------------ stepping
    def step(self) -> StepInfo:
        """Advance the loop by one control period: see (render), decide (the photometric law and the
        supervision of the module docstring), act, record."""
        frame, t_loop, render_ms = self._see()
        self.current_frame = frame
        if self.k == 0:
            self.initial_image = frame.image
        t_law = time.perf_counter()
        grey = _grey(frame.image)
        xi, sse = self.servo.twist(grey, self.k)
        law_ms = (time.perf_counter() - t_law) * 1e3
        self.sse.append(sse)
        delta = -xi / self.servo.options.gain  # the law's displacement estimate, m and rad
        cover = self.object_in_view()
        truth = self._ground_truth_pose()  # where the camera was when it took the frame
        ending = self._ending(xi, delta, sse, cover)
        if ending is not None and ending[0] == "converged":
            ending = self._verified(ending[1], grey)
        if ending is not None:
            self._finish(*ending)
        elif self.k + 1 >= self.scenario.stop.max_steps:
            budget = self.scenario.stop.max_steps
            self._finish("budget", f"step budget of {budget} steps reached, Σe² = {sse:.4g}")
        twist = xi if self.active else np.zeros(6)
        self._twist = twist
        if np.any(twist):
            self.robot.step(twist, self.scenario.dt)
        n = self.servo.desired()[0].intensity.size
        rms = float(np.sqrt(sse / n))
        self.telemetry.append(
            t=self.k * self.scenario.dt,
            twist=twist,
            eps=delta,
            rms=rms,
            reg_ms=law_ms,
            render_ms=render_ms,
            loop_ms=(time.perf_counter() - t_loop) * 1e3,
            visible=cover,
            **truth,
        )
        info = StepInfo(self.k, self.phase, self.reason, rms, twist, delta)
        self.last = info
        self.k += 1
        return info

    def goal_check(self, grey: F64) -> GoalCheck:
        """The grey image ``grey`` against I* over the feature pixels (:func:`~dvs_core.sim.goal.
        compare_region`, σ of the noise estimated from I*): the goal is I = I*."""
        return compare_region(grey, self.servo.desired_image, self._feature_pixels(), self._noise)

    def _verified(self, reason: str, grey: F64) -> tuple[Phase, str]:
        """"converged" when the image agrees with I*, else "suspect": the law's step also settles at a
        local minimum of Σe², or where the image error is blind to the law (Lᵀe ≈ 0)."""
        goal = self.goal_check(grey)
        if goal.agrees is False:
            return "suspect", (
                f"{reason}, but the image does not match I*: ZNCC {goal.zncc:.2f} < {MIN_ZNCC:g} over "
                f"{goal.pixels} feature pixels (texture {goal.texture:.1f} grey, noise {goal.noise:.1f}); "
                "the law stopped at a local minimum of Σe², the camera is not at the goal"
            )
        return "converged", reason

    def _ending(self, xi: F64, delta: F64, sse: float, cover: float) -> tuple[Phase, str] | None:
        """(phase, reason) if the run ends on this image (the supervision of the module docstring)."""
        s = self.scenario
        if not np.all(np.isfinite(xi)):
            return "failed", "the photometric law produced a non-finite twist"
        mean = self.settled.observe(delta)
        threshold = s.photometric.sse_threshold
        if threshold is not None:
            if sse <= threshold:
                return "converged", f"Σe² = {sse:.4g} ≤ {threshold:.4g} (ViSP's stop rule)"
        elif converged(delta, s.stop.tol_v, s.stop.tol_w) and converged(mean, s.stop.tol_v, s.stop.tol_w):
            return "converged", (
                f"the law's step δ = −ξ/λ settled: ‖δ_v‖ < {s.stop.tol_v:g} m and ‖δ_ω‖ < {s.stop.tol_w:g} "
                f"rad (δ and the mean δ of the last {SETTLE} steps), Σe² = {sse:.4g}"
            )
        if cover < s.stop.min_visible:
            return "failed", (
                f"the object left the view: {cover:.0%} of the surface seen in I* is in view "
                "(the simulator's view check, ground truth)"
            )
        tail = np.asarray(self.sse[-DIVERGE_STEPS - 1 :])
        if tail.size > DIVERGE_STEPS and np.all(np.diff(tail) > 0):
            return "failed", (
                f"diverged: Σe² grew at each of the last {DIVERGE_STEPS} steps, to {sse:.4g}; the "
                "photometric law left its basin, the robot is stopped"
            )
        return None
