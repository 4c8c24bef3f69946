"""The controller the closed loop calls once per image: error → (planned) law → saturation.

``Controller.command`` sees only the estimate g = {G, e, ρ*(p*)} and the assumed K̂ (plus the true
pose for the ORACLE error "pose" alone).  The returned twist ξ = (v, ω) is in the current camera
frame, to be integrated as T_wc ← T_wc · exp(ξ^ dt) (docs/design.md §2); the gain sign is positive
(Remark 3.4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dvs_core.camera import Camera, SharedCamera
from dvs_core.control.control_point import dehomogenise
from dvs_core.control.errors import CONTROL_ERRORS, Normalised, normalise_validated_k, translational_error
from dvs_core.control.inputs import as_intrinsics, as_pixel
from dvs_core.control.laws import proportional, saturate, time_varying, variable_gain
from dvs_core.control.options import ControllerOptions
from dvs_core.control.planning import PlannedPath

F64 = NDArray[np.float64]

__all__ = ["ControlOutput", "Controller", "converged"]

@dataclass(frozen=True)
class ControlOutput:
    """One control step.

    twist:      (6,) ξ = (v, ω) in the current camera frame, after saturation.
    eps:        (6,) the selected control error ε.
    eps_star:   (6,) desired signal ε*(t) (zero for the proportional law and for t ≥ T).
    eps_r:      (6,) ε^r = ε − ε* (22).
    lambda_w:   rotational gain used (λ_ω of (21), or λ exp(−γ‖ε_v‖) of (28)).
    planned_px: (2,) planned control-point pixel K̂(m*' + ε*_v): the linear path (24) of the nonmetric
                ε_v for law="planned" (the path tracked when error="nonmetric"), else p* itself.
    actual_px:  (2,) current control-point pixel K̂(m*' + ε_v) (nonmetric ε_v, = G p* + ρ* e).
    saturated:  whether the twist was scaled down by the velocity limits.
    """

    twist: F64
    eps: F64
    eps_star: F64
    eps_r: F64
    lambda_w: float
    planned_px: F64
    actual_px: F64
    saturated: bool


def converged(eps: ArrayLike, tol_v: float, tol_w: float) -> bool:
    """‖ε_v‖ < tol_v and ‖ε_ω‖ < tol_w (e.g. the paper's ‖ε_v‖ < 0.01 termination)."""
    eps = np.asarray(eps, dtype=float).reshape(6)
    return bool(np.linalg.norm(eps[:3]) < tol_v and np.linalg.norm(eps[3:]) < tol_w)


class Controller:
    """Direct visual servoing controller (Section III) for a fixed control point p* and K̂.

    >>> ctl = Controller(K_hat, p_star, options=ControllerOptions(law="planned", lam=10.0, dt=1 / 30))
    >>> out = ctl.command(G, e, rho_p, k)          # k = 0, 1, 2, ... image index
    The first call (k = 0) keeps the estimate g0 = {G, e, ρ*(p*)} (and the oracle's pose) of image 0;
    ``reset()`` forgets it.

    K̂ is read at call time: a :class:`~dvs_core.camera.SharedCamera` (the run's one owner of K̂,
    shared with the estimator's predictor) or a fixed Camera / 3×3 matrix.  The normalisation (11),
    m*' = K̂⁻¹ p* included, is evaluated with the current K̂ at every call, and so is the start of the
    planned path: ε*(0) = ε(g0; K̂) of (24), with its rotational part replanned by (26).  Hence, after
    any change of K̂ (or of any setting, :meth:`reconfigure`), ``command(g, k)`` returns exactly the
    twist of a fresh controller built with the new K̂ and settings, fed g0 at k = 0 and then g at k:
    the law (27) tracks the path the new calibration plans from the same image 0.
    """

    def __init__(
        self,
        K_hat: Camera | SharedCamera | ArrayLike,
        p_star: ArrayLike,
        *,
        options: ControllerOptions | None = None,
    ) -> None:
        """``options``: :class:`~dvs_core.control.ControllerOptions` (default: its defaults)."""
        self.options = _options(ControllerOptions() if options is None else options)
        self._K_source = _intrinsics_source(K_hat)
        self.p_star = as_pixel(p_star)[:2]
        self._spec = CONTROL_ERRORS[self.options.error]
        self.g0: tuple[F64, F64, float, tuple[F64, F64] | None] | None = None

    @property
    def K_hat(self) -> F64:
        """The assumed intrinsics K̂ (3×3) as they are now."""
        src = self._K_source
        return src.K if isinstance(src, SharedCamera) else src

    def reconfigure(
        self,
        *,
        K_hat: Camera | SharedCamera | ArrayLike | None = None,
        options: ControllerOptions | None = None,
    ) -> None:
        """Change K̂ and/or the options while running (validated first; a bad value changes nothing),
        e.g. ``reconfigure(options=dataclasses.replace(ctl.options, lam=5.0))``.

        The next ``command`` equals that of a fresh controller with the new values fed g0 at k = 0
        (see the class docstring).
        """
        new = self.options if options is None else _options(options)
        source = self._K_source if K_hat is None else _intrinsics_source(K_hat)
        self.options, self._K_source = new, source
        self._spec = CONTROL_ERRORS[new.error]

    def reset(self) -> None:
        """Forget g0 (the planned path's start); the next call must be k = 0."""
        self.g0 = None

    def _normalised(self, K: F64, K_inv: F64, g: tuple[ArrayLike, ArrayLike, float]) -> Normalised:
        return normalise_validated_k(K, K_inv, K_inv @ as_pixel(self.p_star), *g)

    def command(
        self,
        G: ArrayLike,
        e: ArrayLike,
        rho_p: float,
        k: int,
        pose_rt: tuple[ArrayLike, ArrayLike] | None = None,
    ) -> ControlOutput:
        """Twist for image k (time t = k·dt) from the estimate g = {G, e, ρ*(p*)}.

        ``pose_rt`` = (R, t), the TRUE pose, is read only by the oracle error "pose".
        """
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 0:
            raise ValueError(f"k must be an integer >= 0, got {k!r}")
        cfg = self.options
        K = self.K_hat
        K_inv = np.linalg.inv(K)
        n = self._normalised(K, K_inv, (G, e, rho_p))
        eps_v_nm = translational_error(n)
        eps = self._spec.evaluate(n, pose_rt)
        if k == 0:
            pose0 = None if pose_rt is None else tuple(np.array(x, dtype=float) for x in pose_rt)
            self.g0 = (np.array(G, dtype=float), np.array(e, dtype=float), n.rho, pose0)
        if self.g0 is None:
            raise ValueError(f"command(k={k}) before command(k=0): the first call fixes ε*(0)")
        G0, e0, rho0, pose0 = self.g0
        n0 = self._normalised(K, K_inv, (G0, e0, rho0))
        path = PlannedPath(self._spec.evaluate(n0, pose0), cfg.duration, cfg.geodesic)
        m_star_prime = n.m_star_prime
        t = k * cfg.dt
        if cfg.law == "proportional":
            eps_star = np.zeros(6)
            lambda_w = cfg.lambda_w
            raw = proportional(eps, cfg.lambda_v, lambda_w)
            planned_v = np.zeros(3)
        else:
            eps_star, deps_star = path.desired(t, eps)
            lambda_v, lambda_w = variable_gain(eps[:3], cfg.lam, cfg.gamma)
            raw = time_varying(eps - eps_star, deps_star, lambda_v, lambda_w)
            planned_v = translational_error(n0) * path.fraction_left(t)
        twist, saturated = saturate(raw, cfg.max_linear, cfg.max_angular)
        return ControlOutput(
            twist=twist,
            eps=eps,
            eps_star=eps_star,
            eps_r=eps - eps_star,
            lambda_w=lambda_w,
            planned_px=dehomogenise(K @ (m_star_prime + planned_v)),
            actual_px=dehomogenise(K @ (m_star_prime + eps_v_nm)),
            saturated=saturated,
        )


def _options(options: object) -> ControllerOptions:
    if not isinstance(options, ControllerOptions):
        raise ValueError(f"options must be a ControllerOptions, got {type(options).__name__}")
    return options


def _intrinsics_source(K_hat: Camera | SharedCamera | ArrayLike) -> SharedCamera | F64:
    """The shared owner itself, or the validated fixed K̂ matrix of a Camera / 3×3 array."""
    return K_hat if isinstance(K_hat, SharedCamera) else as_intrinsics(K_hat)
