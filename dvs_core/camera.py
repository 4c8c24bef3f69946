"""Pinhole cameras: the TRUE camera that renders and the ASSUMED one (K̂) given to the controller.

A run's K̂ has ONE owner, a :class:`SharedCamera`: the estimator's twist predictor and the controller
hold that object and read K̂ from it at call time, so a live change of the calibration reaches all of
them at once and no cached copy can go stale.

Camera frame: x right, y down, z forward (OpenCV).  Pixel (u, v): the centre of the top-left pixel is
(0, 0).  The estimator and the controller only ever receive an *assumed* camera; the true one stays
inside the simulated world (renderer) and the ground-truth helpers.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]

__all__ = ["Camera", "SharedCamera"]


@dataclass(frozen=True)
class Camera:
    """Pinhole intrinsics and image size.

    K = [[αu, s, u0], [0, αv, v0], [0, 0, 1]] (the paper's K in (2)).
    """

    width: int
    height: int
    au: float
    av: float
    u0: float
    v0: float
    skew: float = 0.0

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}×{self.height}")
        if not (self.au > 0 and self.av > 0):
            raise ValueError(f"focal lengths must be positive, got αu={self.au}, αv={self.av}")
        vals = (self.au, self.av, self.u0, self.v0, self.skew)
        if not all(np.isfinite(v) for v in vals):
            raise ValueError("intrinsics must be finite")

    @classmethod
    def centred(cls, width: int, height: int, focal: float, focal_v: float | None = None) -> Camera:
        """Camera with the principal point at the image centre ((w−1)/2, (h−1)/2)."""
        return cls(
            width=width,
            height=height,
            au=float(focal),
            av=float(focal if focal_v is None else focal_v),
            u0=(width - 1) / 2.0,
            v0=(height - 1) / 2.0,
        )

    @property
    def K(self) -> F64:
        return np.array([[self.au, self.skew, self.u0], [0.0, self.av, self.v0], [0.0, 0.0, 1.0]])

    @property
    def K_inv(self) -> F64:
        return np.asarray(np.linalg.inv(self.K), dtype=np.float64)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height)."""
        return self.width, self.height

    def with_intrinsics(
        self,
        *,
        au: float | None = None,
        av: float | None = None,
        u0: float | None = None,
        v0: float | None = None,
        skew: float | None = None,
    ) -> Camera:
        """A copy with some intrinsics replaced, e.g. the assumed K̂ (au=900, av=800); the size is kept."""
        return replace(
            self,
            au=self.au if au is None else au,
            av=self.av if av is None else av,
            u0=self.u0 if u0 is None else u0,
            v0=self.v0 if v0 is None else v0,
            skew=self.skew if skew is None else skew,
        )

    def scaled(self, factor: float) -> Camera:
        """The same camera for an image resized by ``factor`` (pixel-centre convention kept)."""
        w = round(self.width * factor)
        h = round(self.height * factor)
        return Camera(
            width=w,
            height=h,
            au=self.au * factor,
            av=self.av * factor,
            u0=(self.u0 + 0.5) * factor - 0.5,
            v0=(self.v0 + 0.5) * factor - 0.5,
            skew=self.skew * factor,
        )

    def project(self, points: ArrayLike) -> F64:
        """Pixels (N, 2) of camera-frame points (N, 3); points must have z > 0."""
        P = np.asarray(points, dtype=float).reshape(-1, 3)
        z = P[:, 2]
        x, y = P[:, 0] / z, P[:, 1] / z
        return np.stack([self.au * x + self.skew * y + self.u0, self.av * y + self.v0], axis=1)

    def rays(self, pixels: ArrayLike) -> F64:
        """Camera-frame directions K⁻¹ p (N, 3) with z = 1 for pixels (N, 2)."""
        p = np.asarray(pixels, dtype=float).reshape(-1, 2)
        y = (p[:, 1] - self.v0) / self.av
        x = (p[:, 0] - self.u0 - self.skew * y) / self.au
        return np.stack([x, y, np.ones_like(x)], axis=1)

    def backproject(self, pixels: ArrayLike, depth: ArrayLike) -> F64:
        """Camera-frame points (N, 3) of pixels (N, 2) at depth z (N,)."""
        return self.rays(pixels) * np.asarray(depth, dtype=float).reshape(-1, 1)

    def pixel_grid(self) -> F64:
        """All pixel centres (H·W, 2) in row-major order."""
        u, v = np.meshgrid(np.arange(self.width, dtype=float), np.arange(self.height, dtype=float))
        return np.stack([u.ravel(), v.ravel()], axis=1)

    def in_image(self, pixels: ArrayLike, margin: float = 0.0) -> NDArray[np.bool_]:
        p = np.asarray(pixels, dtype=float).reshape(-1, 2)
        return (
            (p[:, 0] >= -0.5 + margin)
            & (p[:, 0] <= self.width - 0.5 - margin)
            & (p[:, 1] >= -0.5 + margin)
            & (p[:, 1] <= self.height - 0.5 - margin)
        )


class SharedCamera:
    """The one mutable owner of a run's assumed intrinsics K̂ (the paper's K̂ of (11)).

    The twist predictor, the estimators and the controller of one run hold the same SharedCamera and
    read ``K`` / ``K_inv`` when they use them.  Assigning ``camera`` is the live calibration change;
    ``version`` counts the changes (assigning an equal camera is not a change), so a reader that
    keeps statistics gathered under the old K̂ (the predictor's κ) knows when to restart them.
    """

    def __init__(self, camera: Camera) -> None:
        self.version = 0
        self._camera: Camera | None = None
        self.camera = camera

    @classmethod
    def of(cls, K_hat: Camera | SharedCamera) -> SharedCamera:
        """``K_hat`` itself if shared, else a new private owner of that Camera."""
        return K_hat if isinstance(K_hat, SharedCamera) else cls(K_hat)

    @property
    def camera(self) -> Camera:
        assert self._camera is not None
        return self._camera

    @camera.setter
    def camera(self, camera: Camera) -> None:
        if not isinstance(camera, Camera):
            raise ValueError("K_hat must be a dvs_core.camera.Camera (the assumed intrinsics)")
        if camera == self._camera:
            return
        self._camera = camera
        self._K = camera.K
        self._K_inv = camera.K_inv
        self._K.flags.writeable = False
        self._K_inv.flags.writeable = False
        self.version += 1

    @property
    def K(self) -> F64:
        """K̂ (3×3, read-only)."""
        return self._K

    @property
    def K_inv(self) -> F64:
        """K̂⁻¹ (3×3, read-only)."""
        return self._K_inv
