"""Rendered test pairs (dvs_core.world) with exact correspondences, for the estimator's tests and bench.

True camera α = 500 px, 640×480; the estimator is given K̂ = (900, 800) as in the paper's Fig. 2.
Ground truth (depth, true K, pose) is used only to score: error = RMS over the template of
|r.warp(p*) − true p| (:func:`warp_error`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
from numpy.typing import NDArray

from dvs_core.camera import Camera
from dvs_core.geometry import make_pose, so3_exp
from dvs_core.scenarios import FIG2_INITIAL
from dvs_core.world.groundtruth import true_correspondences
from dvs_core.world.lighting import Lighting
from dvs_core.world.renderer import Frame, Renderer
from dvs_core.world.scene import make_scene, reference_pose

F64 = NDArray[np.float64]

TRUE_CAMERA = Camera.centred(640, 480, 500.0)
K_HAT = TRUE_CAMERA.with_intrinsics(au=900.0, av=800.0)
REGION = (212, 132, 216, 216)  # x0, y0, w, h: inside the 0.5 m object seen from 1 m
FIG2 = (FIG2_INITIAL.translation_cm, FIG2_INITIAL.rotation_deg)  # T_c*c: cm, θu degrees


@cache
def renderer(shape: str) -> Renderer:
    """Renderer of the 0.5 m ``shape`` ("plane" or "saddle", z = x² − y²) at the origin, 2×2 supersampled."""
    return Renderer(make_scene(shape, size=0.5, curvature=1.0), TRUE_CAMERA, supersample=2)


def displaced(t_cm: list[float], theta_u_deg: list[float]) -> F64:
    """T_wc = T_wc_ref · T_c*c for a displacement given in the reference camera frame (docs/design.md §2)."""
    return reference_pose() @ make_pose(so3_exp(np.radians(theta_u_deg)), np.asarray(t_cm, float) / 100.0)


@dataclass(frozen=True)
class Pair:
    ref: Frame
    cur: Frame
    shape: str

    def error(self, r: object, region: tuple[int, int, int, int] = REGION) -> float:
        """RMS over the template of |r.warp(p*) − true p| (pixels)."""
        pix, ok = true_correspondences(self.ref, self.cur.T_wc)
        x0, y0, w, h = region
        grid = np.zeros(self.ref.image.shape[:2], dtype=bool)
        grid[y0 : y0 + h, x0 : x0 + w] = True
        sel = grid.ravel() & ok
        p_star = TRUE_CAMERA.pixel_grid()[sel]
        d = r.warp(p_star) - pix[sel]  # type: ignore[attr-defined]
        return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


def pair(shape: str, T_wc: F64, lighting: Lighting | None = None, color: bool = False) -> Pair:
    rd = renderer(shape)
    ref = rd.render(reference_pose(), color=color)
    return Pair(ref, rd.render(T_wc, lighting=lighting, color=color), shape)
