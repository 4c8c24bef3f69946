"""The closed loop of direct visual servoing (paper Sections III–V).

Each step:  render (true camera, world)  →  register (estimator: images + template + K̂ only)
→  control error (12) and law (20)/(27)  →  robot  →  integrate.

The boundary between what the method may know and ground truth is kept visible here: the estimator is
built from the reference *image*, the template box and the ASSUMED camera; the controller from K̂ and
the estimate.  The true camera, depth and poses are used by the renderer and by the telemetry only
(``_ground_truth_*`` methods).
"""

from __future__ import annotations

import copy
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from ..camera import Camera, SharedCamera
from ..control import Controller, ControlOutput, converged
from ..control.rate import MU_REF, RateBoost
from ..estimation import (
    DirectEstimator,
    Estimator,
    EstimatorOptions,
    FeatureEstimator,
    FeatureEstimatorOptions,
    Registration,
)
from ..geometry import inv_pose, relative_rt, so3_log
from ..scenarios import Scenario
from ..world.renderer import Frame, Renderer
from ..world.robots import Mounting, make_robot
from ..world.scene import Scene, make_scene, reference_pose
from .goal import GoalCheck, check_goal
from .lighting import lighting_at
from .telemetry import RunResult, Telemetry
from .watch import DIVERGE_STEPS, SETTLE, ErrorTrend, RmsWatch, SettledError

LIVE_PREFIXES = (
    "control.lambda_v",
    "control.lambda_w",
    "control.lam",
    "control.gamma",
    "control.max_linear",
    "control.max_angular",
    "assumed.",
    "world.lighting",
    "world.noise_sigma",
    "stop.",
    "photometric.gain",
    "photometric.mu",
)
"""What a running loop takes from the next step on, whatever its method (a method ignores the other
method's gains); anything else is a new run."""


_TREND_STEPS = 50
"""Steps over which the budget's reason measures whether ‖ε_v‖ is still falling."""
_MAX_JUMP = 0.05
"""Largest ‖Δε_v‖ or ‖Δε_ω‖ (rad) accepted in the step that widens the photometric model: one step moves
ε by about ‖ξ‖ dt (≤ 0.01–0.02 with the default saturation); a larger jump is another ρ*/G split."""
_REMEDY = (
    "if the lighting changed, remedy: start the run with the surface model (estimator.photometric="
    'surface, surface_degree=4: PUT /method {"photometric": "surface"}), robust weights '
    "(estimator.robust=true) to discount the pixels the model cannot explain, or a smaller change"
)


Phase = Literal["ready", "running", "converged", "suspect", "failed", "budget", "stopped"]
"""Where a run is: ready, running, or how it ended (only "converged" is a success)."""


@dataclass
class StepInfo:
    """What one step did (also kept in the telemetry)."""

    k: int
    phase: Phase
    reason: str
    rms: float  # the RMS grey-level error the method measured: (32)'s, or that of I − I*
    twist: np.ndarray
    eps: np.ndarray  # the control error (12) (or the selected one); photometric VS: its law's step δ
    registration: Registration | None = None  # the direct estimator's, for DVS


def scene_of(scenario: Scenario) -> Scene:
    """The world of ``scenario``: its object and background, textured (ground truth)."""
    w = scenario.world
    return make_scene(
        w.shape,
        size=w.size,
        curvature=w.curvature,
        texture=w.texture,
        background=w.background,
        background_texture=w.background_texture,
        seed=w.seed,
    )


def render_at(
    renderer: Renderer, scenario: Scenario, T_wc: np.ndarray, k: int, rng: np.random.Generator
) -> Frame:
    """The image of step ``k`` seen from ``T_wc``: the world's lighting at that step, its colour and
    its sensor noise (drawn from ``rng``)."""
    w = scenario.world
    return renderer.render(
        T_wc, lighting=lighting_at(w, k), color=w.color, noise_sigma=w.noise_sigma, rng=rng
    )


Box = tuple[int, int, int, int]
"""A pixel rectangle (x0, y0, width, height)."""


class ClosedLoop(ABC):
    """What the closed loop of every method shares, stepped by the caller: the world (ground truth:
    scene, true camera, renderer, reference pose), the robot, the assumed K̂'s one owner, the run's
    phase and its telemetry.  :class:`Simulation` is direct visual servoing;
    :class:`~dvs_core.sim.photometric.PhotometricSimulation` the photometric baseline.  Build either
    with :func:`~dvs_core.sim.make_simulation`, which reads ``scenario.method``.
    """

    controller: Controller | None = None
    """The DVS controller once built (None before step 0 and for methods without one)."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        s = scenario
        # ---- the world (ground truth lives here) -------------------------------------------------
        self.true_camera: Camera = s.camera.camera()
        self.scene = scene_of(s)
        self.renderer = Renderer(self.scene, self.true_camera)
        self.rng = np.random.default_rng(s.world.seed)
        self.T_wc_ref = reference_pose(s.world.distance)
        self.reference_frame = self._render(self.T_wc_ref, 0)
        self.template_box = self._template_box(self.reference_frame)
        self.feature_box: Box = self.template_box  # what the method compares: see error_crop
        self.T_wc_initial = self.T_wc_ref @ s.initial.pose()
        self.robot = make_robot(
            s.robot.kind,
            self.T_wc_initial,
            **self._robot_kwargs(),
        )
        # ---- what the method is given: images and K̂ ----------------------------------------------
        # K̂ has one owner, shared by everything of the method that reads it (read at call time)
        self.intrinsics = SharedCamera(s.assumed.camera(s.camera))
        self.notes: list[str] = []  # what the loop did on its own (e.g. widened the photometric model)
        self.telemetry = Telemetry()
        self.k = 0
        self.phase: Phase = "ready"
        self.reason = ""
        self.last: StepInfo | None = None
        self.current_frame: Frame | None = None
        self.initial_image: np.ndarray | None = None
        self._twist = np.zeros(6)
        self._t0 = time.perf_counter()

    @property
    def assumed_camera(self) -> Camera:
        """The assumed intrinsics K̂ as they are now (live changes included)."""
        return self.intrinsics.camera

    # ------------------------------------------------------------------ construction helpers
    def _robot_kwargs(self) -> dict:
        r = self.scenario.robot
        if r.kind != "unicycle":
            return {}
        true_offset = r.mounting_offset if r.true_mounting_offset is None else r.true_mounting_offset
        return {
            "assumed": Mounting(forward=r.mounting_offset, axle=r.axle_length),
            "mount": Mounting(forward=true_offset, axle=r.axle_length),
        }

    def _template_box(self, ref: Frame) -> Box:
        """The template rectangle: a central fraction of the object's box in the reference image.

        This plays the role of the paper's manually selected region (Section IV-C).
        """
        ys, xs = np.nonzero(ref.mask)
        if xs.size == 0:
            raise ValueError("the object is not visible from the reference pose")
        f = self.scenario.estimator.template_fraction
        cx, cy = 0.5 * (xs.min() + xs.max()), 0.5 * (ys.min() + ys.max())
        w, h = f * (xs.max() - xs.min() + 1), f * (ys.max() - ys.min() + 1)
        x0, y0 = int(round(cx - w / 2)), int(round(cy - h / 2))
        return x0, y0, int(round(w)), int(round(h))

    # ------------------------------------------------------------------ ground truth (telemetry only)
    def _render(self, T_wc: np.ndarray, k: int) -> Frame:
        return render_at(self.renderer, self.scenario, T_wc, k, self.rng)

    def ground_truth_pose_error(self) -> tuple[np.ndarray, np.ndarray]:
        """Translation (m) and θu (rad) of the current camera in the reference frame, T_c*c."""
        T = inv_pose(self.T_wc_ref) @ self.robot.T_wc
        return T[:3, 3].copy(), so3_log(T[:3, :3])

    def preview(self) -> Frame:
        """The image the next step will see, rendered now with a copy of the run's noise generator (so
        it is that very image) and without advancing the run: what a view shows before a step."""
        return render_at(self.renderer, self.scenario, self.robot.T_wc, self.k, copy.deepcopy(self.rng))

    def _ground_truth_pose(self) -> dict[str, np.ndarray | float]:
        """GROUND TRUTH for the telemetry: the pose error T_c*c, as vectors and magnitudes."""
        t_err, r_err = self.ground_truth_pose_error()
        return {
            "t_err": t_err,
            "r_err": r_err,
            "t_err_norm": float(np.linalg.norm(t_err)),
            "r_err_deg": float(np.degrees(np.linalg.norm(r_err))),
        }

    # ------------------------------------------------------------------ what the views show
    @abstractmethod
    def error_crop(self, image: np.ndarray, info: StepInfo) -> np.ndarray | None:
        """The method's error image for ``image`` of step ``info`` over :attr:`feature_box` (None if
        the step has none to show)."""
        raise NotImplementedError

    @abstractmethod
    def feature_mask(self) -> np.ndarray:
        """The pixels of :attr:`feature_box` the method compares, (h, w) bool: what an unregistered
        error image I − I* shows before the first step."""
        raise NotImplementedError

    # ------------------------------------------------------------------ stepping
    @property
    def active(self) -> bool:
        return self.phase in ("ready", "running")

    def stop(self, reason: str = "stopped by the user") -> None:
        if self.active:
            self._finish("stopped", reason)

    def _finish(self, phase: Phase, reason: str) -> None:
        self.phase, self.reason = phase, reason
        self._twist = np.zeros(6)  # the robot is stopped

    @abstractmethod
    def step(self) -> StepInfo:
        """Advance the loop by one control period (no-op once finished)."""
        raise NotImplementedError

    def _see(self) -> tuple[Frame, float, float]:
        """A step's start: a finished run refuses it, else the run is running and the image of the
        robot's pose is rendered; (frame, the step's start time from perf_counter, render ms)."""
        if not self.active:
            raise RuntimeError(f"the run has finished ({self.phase}: {self.reason})")
        t_loop = time.perf_counter()
        self.phase = "running"
        frame = self._render(self.robot.T_wc, self.k)
        return frame, t_loop, (time.perf_counter() - t_loop) * 1e3

    @abstractmethod
    def update(self, overrides: dict) -> Scenario:
        """Apply dotted-key overrides that can change while running (next step on)."""
        raise NotImplementedError

    def _take_live(self, overrides: dict) -> Scenario:
        """The scenario with ``overrides``, validated, made the run's, and K̂ set on its owner; a key
        outside :data:`LIVE_PREFIXES` raises ValueError naming it, and a bad value changes nothing."""
        new = self.scenario.with_overrides(overrides)
        for key in overrides:
            if not key.startswith(LIVE_PREFIXES):
                raise ValueError(f"{key}: cannot change during a run; start a new run (reset) instead")
        self.scenario = new
        self.intrinsics.camera = new.assumed.camera(new.camera)
        return new

    def run(self, *, progress: Callable[[int, StepInfo], None] | None = None) -> RunResult:
        """Step until converged, failed or out of budget; ``progress(k, info)`` is called per step."""
        while self.active:
            info = self.step()
            if progress is not None:
                progress(self.k, info)
        return self.result()

    def result(self) -> RunResult:
        ref = self.reference_frame.image
        return RunResult(
            scenario=self.scenario.model_dump(mode="json"),
            arrays=self.telemetry.arrays(),
            status=self.phase,
            reason=self.reason,
            steps=len(self.telemetry),
            wall_s=time.perf_counter() - self._t0,
            reference=ref,
            initial=self.initial_image if self.initial_image is not None else ref,
            final=self.current_frame.image if self.current_frame is not None else ref,
            template_box=self.feature_box,  # the region the method compares (the template for DVS)
            control_point=tuple(self.controller.p_star) if self.controller else (np.nan, np.nan),
            meta={
                "method": self.scenario.method,
                **({"estimator": self.scenario.estimator.kind} if self.scenario.method == "dvs" else {}),
                "robot": self.scenario.robot.kind,
                "notes": list(self.notes),
            },
        )


class Simulation(ClosedLoop):
    """One closed-loop run of direct visual servoing on a :class:`~dvs_core.scenarios.Scenario`,
    stepped by the caller.

    >>> sim = Simulation(load_scenario("paper-fig2-saddle"))
    >>> result = sim.run()          # or: while sim.active: sim.step()
    >>> result.plot()
    """

    def __init__(self, scenario: Scenario) -> None:
        super().__init__(scenario)
        # ---- what the method is given: images, the template and K̂ --------------------------------
        self.estimator: Estimator = self._build_estimator()
        self.controller: Controller | None = None  # built at k = 0, once ρ* is known (Corollary 3.2)
        self.watch = RmsWatch()  # the photometric floor and the checks against it (watch.py)
        self.trend = ErrorTrend()  # ε must decay under the regulation (20) (watch.py)
        self.boost = RateBoost()  # the slowest mode, measured, and the gain it calls for (control/rate.py)
        self.settled = SettledError()  # the mean ε the convergence test reads (watch.py)
        self._widened_from: str | None = None  # the gain/bias failure that made it widen
        self._widened_at = -1  # ... and at which step

    def _build_estimator(self) -> Estimator:
        """The scenario's estimator, given the reference image, the template box and K̂'s owner."""
        e = self.scenario.estimator
        if e.kind == "features":  # the feature-based baseline (Blanco et al. association)
            opts = FeatureEstimatorOptions(method=e.association, metric=e.association_metric)
            ref = self.reference_frame.image
            return FeatureEstimator(ref, self.template_box, self.intrinsics, options=opts)
        return self._direct_estimator()

    def _direct_estimator(self) -> DirectEstimator:
        s = self.scenario
        e = s.estimator
        opts = EstimatorOptions(
            parallax=e.parallax,
            photometric=e.photometric,
            surface_degree=e.surface_degree,
            color=s.world.color,
            robust=e.robust,
            pyramid_levels=e.pyramid_levels,
        )
        return DirectEstimator(self.reference_frame.image, self.template_box, self.intrinsics, options=opts)

    def _make_controller(self, reg: Registration) -> Controller:
        from ..control import choose_control_point

        c = self.scenario.control
        p_star = choose_control_point(self.estimator.template.mask, rho_at=reg.rho_at)
        options = c.options(self.scenario.dt)
        return Controller(self.intrinsics, p_star, options=options)

    # ------------------------------------------------------------------ ground truth (telemetry only)
    def _ground_truth_control_point(self, p_star: np.ndarray) -> np.ndarray:
        """Where the 3-D point seen at p* in the reference image projects now."""
        ref = self.reference_frame
        u, v = int(round(p_star[0])), int(round(p_star[1]))
        m_ref = ref.camera.backproject([[u, v]], [ref.depth[v, u]])[0]
        R, t = relative_rt(self.robot.T_wc, self.T_wc_ref)
        return self.true_camera.project(R @ m_ref + t)[0]

    # ------------------------------------------------------------------ live changes
    def update(self, overrides: dict) -> Scenario:
        """Apply dotted-key overrides that can change while running (next step on).

        Live (:data:`LIVE_PREFIXES`): control gains and saturation (``control.lambda_v|lambda_w|lam|
        gamma|max_linear|max_angular``), the assumed intrinsics K̂ (``assumed.*``), the lighting and noise
        (``world.lighting*``, ``world.noise_sigma``, ``world.lighting_changes``) and the stopping rules
        (``stop.*``).  Anything else defines a new run: raises ValueError naming the key (build a new
        Simulation).  Values are validated first; a bad value changes nothing.

        Exactness: the renderer, the stopping rules and the controller's gains read the scenario at
        each step; K̂ is set on its one owner (:class:`~dvs_core.camera.SharedCamera`), so the
        predictor restarts as a fresh one for the new K̂ and the controller gives the twists of a fresh
        controller built with it and fed the k = 0 estimate (see :class:`~dvs_core.control.Controller`).
        """
        new = self._take_live(overrides)
        if self.controller is not None:
            # only the live fields (LIVE_PREFIXES) can differ: the gains and the saturation
            self.controller.reconfigure(options=new.control.options(new.dt))
        self.trend.restart()  # K̂ and the gains move ε by themselves
        self.settled.restart()
        self.boost.restart()  # ... and change the rate (the controller has the scenario's gains again)
        if any(key.startswith("world.") for key in overrides):
            self.watch.rebase()  # new lighting or noise: a new photometric floor
        return new

    def _budget_reason(self, eps: np.ndarray) -> str:
        """The budget's reason, saying whether ‖ε_v‖ was still falling (then more steps help) and what the
        loop measured of its slowest mode (:meth:`RateBoost.describe`).

        The gain cannot be scaled from K̂: the loop's rate depends on K̂ relative to the TRUE K, which
        the method does not know.  An assumed focal length well below the true one (×0.5) makes the
        slowest mode slow (control/rate.py); the loop measures it and raises the gains once, by at most
        ×2 (:meth:`_boost_gain`).  A run that still ends here converging says so."""
        reason = f"step budget of {self.scenario.stop.max_steps} steps reached"
        n = _TREND_STEPS
        past = self.telemetry.arrays()["eps"][-n:, :3] if len(self.telemetry) >= n else None
        if past is None or not np.all(np.isfinite(eps)):
            return reason
        ratio = float(np.linalg.norm(eps[:3]) / max(float(np.linalg.norm(past[0])), 1e-300))
        if ratio < 0.8:
            reason = (
                f"{reason} while still converging (‖ε_v‖ ×{ratio:.2f} over the last {n} steps): raise "
                "stop.max_steps"
            )
        return f"{reason}; {self.boost.describe()}"

    # ------------------------------------------------------------------ recovery
    def _can_widen(self) -> bool:
        """The direct estimator under the gain/bias model (30) can widen to the gain surface."""
        gain_bias = self.scenario.estimator.photometric == "gain_bias"
        return isinstance(self.estimator, DirectEstimator) and gain_bias

    def _widen_photometric(self, image: np.ndarray, failed: Registration) -> Registration:
        """A registration failed under the global gain/bias model (a lighting change it cannot
        absorb, e.g. a spot): widen it to the gain surface (30) of degree ≥ 4 and register the current
        image again from the last tracked estimate (geometry, ρ* and its prior, the predictor's κ kept;
        the photometric parameters restart from the image).  A global re-initialisation instead can
        land on another ρ*/G split (ε_ω jumped by 0.25 rad on Fig. 2 with a spot of strength 1.5).
        The controller keeps p* and its k = 0 estimate."""
        old = self.estimator
        assert isinstance(old, DirectEstimator)  # _can_widen
        e = self.scenario.estimator
        self.scenario = self.scenario.with_overrides(
            {"estimator.photometric": "surface", "estimator.surface_degree": max(e.surface_degree, 4)}
        )
        new = self._direct_estimator()
        new.continue_from(old)  # same template, same gauge of G, e, ρ*
        self.estimator = new
        self.watch.rebase()
        self.settled.restart()  # the widened model's estimate moves ε by itself
        reg = new.track(image, twist=self._twist, dt=self.scenario.dt)
        self._widened_from, self._widened_at = failed.failure, self.k
        self.notes.append(
            f"step {self.k}: registration failed under the gain/bias model ({failed.failure}); widened "
            f"to the surface model (30), degree {self.scenario.estimator.surface_degree}, from the "
            f"tracked estimate: {'ok' if reg.ok else reg.failure}"
        )
        return reg

    def _regulating(self) -> bool:
        """The law is the regulation (20) (t ≥ T when planned) and the robot realises the commanded
        twist (the unicycle cannot: its ε may grow meanwhile)."""
        c = self.scenario.control
        return not ((c.law == "planned" and self.k < c.waypoints) or self.scenario.robot.kind == "unicycle")

    def _boost_gain(self, out: ControlOutput) -> None:
        """Feed the unsaturated regulation steps to RateBoost; when it decides a factor above 1, scale
        the controller's gains by it (once; a live change restores the scenario's gains)."""
        if not self._regulating() or out.saturated:
            return
        s = self.scenario
        c = s.control
        gain = c.lam if c.law == "planned" else max(c.lambda_v, c.lambda_w)
        b = self.boost.observe(out.eps, gain * s.dt, 10.0 * float(np.hypot(s.stop.tol_v, s.stop.tol_w)))
        if b is None or b <= 1.0:
            return
        assert self.controller is not None
        o = self.controller.options
        self.controller.reconfigure(
            options=replace(o, lam=c.lam * b, lambda_v=c.lambda_v * b, lambda_w=c.lambda_w * b)
        )
        self.notes.append(
            f"step {self.k}: the loop's slowest mode is slow (measured μ = {self.boost.mu:.3f} < "
            f"{MU_REF:.3f}, the rate with K̂ = K: the assumed focal length is probably too short); gains "
            f"×{b:.2f} (control/rate.py)"
        )

    def _error_growth(self, eps: np.ndarray) -> str | None:
        """ErrorTrend's reason to stop while :meth:`_regulating`."""
        if not self._regulating():
            return None
        if self._widened_at == self.k:
            self.trend.restart()  # the widened model's estimate moves ε by itself
        return self.trend.observe(eps, self.scenario.stop.tol_v, self.scenario.stop.tol_w)

    def _jump_after_widening(self, eps: np.ndarray) -> float:
        """max(‖Δε_v‖, ‖Δε_ω‖) from the last step, on the step the photometric model was widened."""
        if self._widened_at != self.k or self.last is None or not np.all(np.isfinite(self.last.eps)):
            return 0.0
        d = eps - self.last.eps
        return float(max(np.linalg.norm(d[:3]), np.linalg.norm(d[3:])))

    def _failure_reason(self, reg: Registration) -> str:
        first = self._widened_from
        if first is None:
            return f"registration failed: {reg.failure}"
        return (
            f"registration failed: {first} under the gain/bias model, and {reg.failure} after widening "
            f"to the surface model (30); {_REMEDY}"
        )

    # ------------------------------------------------------------------ stepping
    def step(self) -> StepInfo:
        """Advance the loop by one control period (no-op once finished): see (render, register),
        decide (the checks, the control error (12) and the law (20)/(27)), act, record."""
        frame, t_loop, render_ms = self._see()
        reg = self._register(frame)
        out = self._decide(reg)
        eps = out.eps if out is not None else np.full(6, np.nan)
        truth = self._ground_truth_now()  # where the camera was when it took the frame
        twist = self._act(out, eps)
        loop_ms = (time.perf_counter() - t_loop) * 1e3
        self._record(reg, out, twist, truth, render_ms=render_ms, loop_ms=loop_ms)
        info = StepInfo(self.k, self.phase, self.reason, reg.rms, twist, eps, reg)
        self.last = info
        self.k += 1
        return info

    def error_crop(self, image: np.ndarray, info: StepInfo) -> np.ndarray | None:
        """The estimator's error image (32) over the template's box, under the registration of
        ``info``."""
        if info.registration is None:
            return None
        return self.estimator.error_image(image, info.registration)

    def feature_mask(self) -> np.ndarray:
        """The template's mask over its box."""
        x0, y0, w, h = self.template_box
        return np.asarray(self.estimator.template.mask[y0 : y0 + h, x0 : x0 + w], dtype=bool)

    # ---- deciding
    def _register(self, frame: Frame) -> Registration:
        """Initialise on image 0, track afterwards (widening the photometric model on a failure it
        may explain); an accepted RMS feeds the photometric watch."""
        self.current_frame = frame
        if self.k == 0:
            self.initial_image = frame.image
            reg = self.estimator.initialise(frame.image)
        else:
            reg = self.estimator.track(frame.image, twist=self._twist, dt=self.scenario.dt)
            if not reg.ok and self._can_widen():
                reg = self._widen_photometric(frame.image, reg)
        if reg.ok:
            self.watch.observe(reg.rms)
        return reg

    def _decide(self, reg: Registration) -> ControlOutput | None:
        """The controller's output for this registration (None if the registration cannot be used);
        the run is finished here when a check says so (failed, suspect or converged)."""
        rejected = self._registration_rejected(reg)
        if rejected is not None:
            self._finish("failed", rejected)
            return None
        if self.controller is None:
            self.controller = self._make_controller(reg)
        rho_p = float(reg.rho_at(self.controller.p_star[None])[0])
        oracle = self.scenario.control.error == "pose"  # the pose error (4) reads the TRUE pose
        pose_rt = relative_rt(self.robot.T_wc, self.T_wc_ref) if oracle else None
        out = self.controller.command(reg.G, reg.e, rho_p, self.k, pose_rt=pose_rt)
        ending = self._control_ending(out, reg)
        if ending is not None:
            self._finish(*ending)
        else:
            self._boost_gain(out)  # the rate measured so far may raise the next commands' gains
        return out

    def _registration_rejected(self, reg: Registration) -> str | None:
        """Why the registration cannot drive the robot: it failed, it diverges from its photometric
        floor, or too little of the template is visible; None if it can."""
        if not reg.ok:
            return self._failure_reason(reg)
        if self.watch.diverging:
            return (
                f"the registration is diverging: {self.watch.describe(reg.rms)} for {DIVERGE_STEPS} "
                "steps; the estimate no longer explains the image, the robot is stopped"
            )
        if reg.visible_fraction < self.scenario.stop.min_visible:
            return f"the object left the view: {reg.visible_fraction:.0%} of the template visible"
        return None

    def _control_ending(self, out: ControlOutput, reg: Registration) -> tuple[Phase, str] | None:
        """(phase, reason) if the run ends on this command: a non-finite twist, a jump of ε when the
        photometric model was widened, a growing ε, or convergence of ε and of the mean ε of the last
        SETTLE commands (watch.py; suspect if the RMS disagrees)."""
        s = self.scenario
        eps = out.eps
        jump = self._jump_after_widening(eps)
        growing = self._error_growth(eps)  # observed on every command: the trend needs each step
        settled = self.settled.observe(eps)
        if not np.all(np.isfinite(out.twist)):
            return "failed", "the control law produced a non-finite twist"
        if jump > _MAX_JUMP:
            return "failed", (
                f"registration failed: {self._widened_from} under the gain/bias model; the estimate of "
                f"the widened surface model (30) jumped by ‖Δε‖ = {jump:.3f} > {_MAX_JUMP:g} in one step "
                f"and is not trusted; {_REMEDY}"
            )
        if growing is not None:
            return "failed", growing
        if not (
            converged(eps, s.stop.tol_v, s.stop.tol_w) and converged(settled, s.stop.tol_v, s.stop.tol_w)
        ):
            return None
        tol = f"‖ε_v‖ < {s.stop.tol_v:g} and ‖ε_ω‖ < {s.stop.tol_w:g}"
        tol += f" (ε and the mean ε of the last {SETTLE} steps)"
        if self.watch.suspect(reg.rms):
            return "suspect", (
                f"{tol}, but the {self.watch.describe(reg.rms)}: the estimate does not explain "
                "the image, the camera may not be at the goal"
            )
        goal = self.goal_check()
        if goal.agrees is False:
            return "suspect", f"{tol}, but {goal.describe()}"
        return "converged", tol

    def goal_check(self) -> GoalCheck:
        """The current image against the reference image I* around the template (goal.py): the goal
        is I = I*, not only a template warp at the identity."""
        assert self.current_frame is not None  # a step has been seen
        floor = self.watch.floor if self.watch.floor is not None else float("nan")
        return check_goal(self.current_frame.image, self.reference_frame.image, self.template_box, floor)

    def _act(self, out: ControlOutput | None, eps: np.ndarray) -> np.ndarray:
        """The twist sent to the robot: the law's while the run goes on, zero once it has ended or
        when this step spends the budget (then its reason is given)."""
        twist = out.twist if out is not None and self.active else np.zeros(6)
        if self.active and self.k + 1 >= self.scenario.stop.max_steps:
            self._finish("budget", self._budget_reason(eps))
            twist = np.zeros(6)
        self._twist = twist
        if np.any(twist):
            self.robot.step(twist, self.scenario.dt)
        return twist

    # ---- recording
    def _ground_truth_now(self) -> dict[str, np.ndarray | float]:
        """GROUND TRUTH for the telemetry: the pose error T_c*c and where p*'s 3-D point projects."""
        c = self.controller
        cp_true = self._ground_truth_control_point(c.p_star) if c is not None else np.full(2, np.nan)
        return {**self._ground_truth_pose(), "cp_true": cp_true}

    def _record(
        self,
        reg: Registration,
        out: ControlOutput | None,
        twist: np.ndarray,
        truth: dict[str, np.ndarray | float],
        *,
        render_ms: float,
        loop_ms: float,
    ) -> None:
        """One telemetry row: what the method saw and commanded, the ground truth, the timings (the
        control fields are NaN when no command was computed)."""
        control = (
            {}
            if out is None
            else {
                "eps": out.eps,
                "eps_star": out.eps_star,
                "cp_actual": out.actual_px,
                "cp_planned": out.planned_px,
                "lambda_w": out.lambda_w,
            }
        )
        self.telemetry.append(
            t=self.k * self.scenario.dt,
            twist=twist,
            rms=reg.rms,
            rms_floor=np.nan if self.watch.floor is None else self.watch.floor,
            reg_iterations=reg.iterations,
            reg_ms=reg.ms,
            render_ms=render_ms,
            loop_ms=loop_ms,
            visible=reg.visible_fraction,
            **control,
            **truth,
        )
