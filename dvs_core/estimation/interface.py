"""What the closed loop asks of an estimator of the warp (29): the :class:`Estimator` protocol.

Two estimators implement it: :class:`~dvs_core.estimation.DirectEstimator`, the photogeometric direct
registration of Section IV, and :class:`~dvs_core.estimation.FeatureEstimator`, the feature-based
baseline with data association.  Both return a :class:`~dvs_core.estimation.Registration`
(g = {G, e, ρ*} in pixel coordinates, h = {S, β}, diagnostics and the verdict ``ok``).

Boundary (docs/design.md §1): an estimator is built from the reference image, the template region and
the assumed intrinsics K̂, and then sees only images and the commanded twist.  K̂ has one owner per run,
a :class:`~dvs_core.camera.SharedCamera`, which the estimator's twist predictor and the controller read
at call time; a live calibration change is made on that owner (``intrinsics.camera = ...``), never on
an estimator.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dvs_core.camera import SharedCamera
from dvs_core.estimation.result import Registration
from dvs_core.estimation.template import Template

__all__ = ["Estimator"]


class Estimator(Protocol):
    """An estimator of g = {G, e, ρ*} between the reference template and the current image.

    ``initialise(image)`` registers an image from scratch (global: features and RANSAC seeds);
    ``track(image, twist, dt)`` starts from the last estimate moved by the twist ξ = (v, ω) commanded
    over dt (current camera frame) and falls back to ``initialise`` when not initialised yet.  A failure
    is reported in the result (``ok`` False with a ``failure`` reason), never raised; bad input (a NaN
    image, a twist without dt) raises a ValueError.  ``error_image`` is the photometric error of a
    result over the template's bounding box (NaN outside the template).
    """

    @property
    def template(self) -> Template:
        """The reference template T* (its region ``mask``, ``bbox``, size ``n_pixels``)."""
        ...

    @property
    def intrinsics(self) -> SharedCamera:
        """The owner of K̂ the estimator reads (shared with the controller in a run)."""
        ...

    def initialise(self, image: ArrayLike) -> Registration: ...

    def track(
        self, image: ArrayLike, twist: ArrayLike | None = None, dt: float | None = None
    ) -> Registration: ...

    def error_image(self, image: ArrayLike, r: Registration) -> NDArray[np.float32]: ...
