"""Predictor for tracking between frames (Section IV-C): the commanded camera twist moves the estimate.

The twist ξ = (v, ω) is expressed in the current camera frame (docs/design.md §2) and integrated as
T_wc ← T_wc·exp(ξ^ dt), so reference coordinates move as (R, t) ← (exp(−[ω dt]×) R, exp(−[ω dt]×) t − v dt).
With the assumed K̂: G ← K̂ exp(−[ω dt]×) K̂⁻¹ G (the rotation part, exact for a pure rotation) and
e ∝ K̂ t ← K̂ exp(−[ω dt]×) K̂⁻¹ e − κ K̂ v dt, where κ (the unknown scale between metres and the gauge of
e) is learnt online from the observed changes of e.  Without κ the translation only seeds the direction
of e when e is still 0 (the saddle of the bilinear ρ* e term).

The registration's last correction of the predicted G is carried to the next prediction
(:meth:`TwistPredictor.carry`).

K̂ is read at call time from the run's :class:`~dvs_core.camera.SharedCamera`.  κ is fitted in the
pixel gauge of the K̂ it was observed under (its step is −K̂ v dt), so a change of K̂ restarts it: after a
live calibration change the predictor is exactly a fresh one built with the new K̂ (it relearns κ from
the next registration).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from dvs_core.camera import Camera, SharedCamera
from dvs_core.geometry import sl3_normalise, so3_exp

F64 = NDArray[np.float64]

__all__ = ["TwistPredictor"]


class TwistPredictor:
    """Predict (G, e) in pixel coordinates from the twist; learn κ from the registrations."""

    def __init__(self, K_hat: Camera | SharedCamera) -> None:
        self.intrinsics = SharedCamera.of(K_hat)
        self._restart()

    def _restart(self) -> None:
        """Forget κ, a pending prediction and the carried correction: a fresh predictor for the current K̂."""
        self._version = self.intrinsics.version
        self._num = 0.0
        self._den = 0.0
        self._pending: tuple[F64, F64] | None = None
        self._lag: F64 | None = None

    def _current(self) -> None:
        if self._version != self.intrinsics.version:
            self._restart()

    @property
    def K(self) -> F64:
        """The assumed K̂, read from the shared owner."""
        return self.intrinsics.K

    @property
    def K_inv(self) -> F64:
        return self.intrinsics.K_inv

    @property
    def kappa(self) -> float | None:
        self._current()
        return self._num / self._den if self._den > 1e-12 else None

    def predict(self, G: F64, e: F64, twist: F64, dt: float) -> tuple[F64, F64]:
        xi = np.asarray(twist, dtype=float).reshape(6)
        if not np.all(np.isfinite(xi)) or not (np.isfinite(dt) and dt > 0):
            raise ValueError("twist must be 6 finite numbers and dt a positive time step")
        self._current()
        Hw = self.K @ so3_exp(-xi[3:] * dt) @ self.K_inv
        G_new = sl3_normalise(Hw @ G)
        e_rot = Hw @ e
        step = -self.K @ xi[:3] * dt
        self._pending = (e_rot, step)
        k = self.kappa
        if k is not None:
            return G_new, e_rot + k * step
        return G_new, e_rot

    def carry(self, pair: tuple[F64, F64] | None) -> None:
        """Keep the correction G_fit·G_pred⁻¹ that the registration made to a predicted G, ``pair`` =
        (G_pred, G_fit) in pixel coordinates, for :meth:`carried` (None: forget it).

        The twist is mapped with the assumed K̂, whose error biases the predicted G steadily
        (paper-fig2-saddle at 640×480: 0.8–2.8 px a frame, changing by a few hundredths of a pixel from
        one frame to the next), so the last correction is a good start for the next.  G only: carrying
        the correction of e as well (e is weakly observable) fed the prediction into the estimate of e,
        and the slowest mode the gain-boost run measures from ε moved from 0.18 to 0.20 (theory 0.16).
        """
        self._current()
        self._lag = None if pair is None else sl3_normalise(pair[1] @ np.linalg.inv(pair[0]))

    def carried(self, G: F64) -> F64 | None:
        """A predicted G (pixel coordinates) moved by the carried correction, or None without one (a
        fresh predictor, a change of K̂, a frame whose fit a refit replaced)."""
        self._current()
        return None if self._lag is None else sl3_normalise(self._lag @ G)

    @property
    def translation_step(self) -> F64 | None:
        """−K̂ v dt of the last prediction (pixel units), or None before one: the translation's part."""
        return None if self._pending is None else self._pending[1]

    def observe(self, e_estimated: F64) -> None:
        """Accumulate κ from e_estimated − e_rotated ≈ κ · step (least squares over frames)."""
        self._current()
        if self._pending is None:
            return
        e_rot, step = self._pending
        self._pending = None
        if float(step @ step) > 0 and float(e_rot @ e_rot) > 0:
            self._num += float(step @ (e_estimated - e_rot))
            self._den += float(step @ step)
