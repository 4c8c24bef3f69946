"""Ground truth for tests and telemetry only — the estimator never sees any of this (docs/design.md §1).

Relations of docs/design.md §3 with the paper's (R, t) (m = R m* + t, [R|t] = T_cw · T_wc*, see
:func:`dvs_core.geometry.relative_rt`): p ∝ K R K⁻¹ p* + K t / z* (2), and for a plane Φ: n*ᵀm* = d*
in the reference frame, p ∝ G p* + ρ* e with G ∝ K (R + t n*ᵀ/d*) K⁻¹ (det G = 1), e = s K t with the
same scale s and ρ*(p*) = (d* − n*ᵀm*)/(d* z*), the warp (29).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dvs_core.camera import Camera
from dvs_core.geometry import inv_pose, relative_rt, rotation_angle_deg
from dvs_core.world.renderer import Frame, Renderer

F64 = NDArray[np.float64]

__all__ = ["dominant_plane", "pose_error", "true_correspondences", "true_parallax", "true_projective"]


def true_correspondences(
    ref: Frame, T_wc_cur: ArrayLike, *, renderer: Renderer | None = None, occlusion_tol: float = 0.01
) -> tuple[F64, NDArray[np.bool_]]:
    """Where each reference pixel's 3-D point lands in the current camera, by (2).

    Returns pixels (H·W, 2) in row-major reference order and a valid mask: finite reference depth and
    in front of the current camera; with ``renderer`` (the same scene and camera), also not occluded
    in the current view: the current depth at the nearest pixel agrees within ``occlusion_tol``
    (relative; the default 1 % covers the depth change across half a pixel on steep surfaces).
    Points that leave the image stay valid.
    """
    cam = ref.camera
    R, t = relative_rt(np.asarray(T_wc_cur, dtype=float), ref.T_wc)
    z_ref = ref.depth.ravel()
    finite = np.isfinite(z_ref)
    m_ref = cam.backproject(cam.pixel_grid(), np.where(finite, z_ref, 1.0))
    m = m_ref @ R.T + t
    valid = finite & (m[:, 2] > 0)
    pixels = np.full((m.shape[0], 2), np.nan)
    pixels[valid] = cam.project(m[valid])
    if renderer is not None:
        depth_cur, _ = renderer.depth(np.asarray(T_wc_cur, dtype=float))
        inside = valid & cam.in_image(np.nan_to_num(pixels, nan=-1e9))
        cols = np.clip(np.rint(pixels[inside, 0]).astype(int), 0, cam.width - 1)
        rows = np.clip(np.rint(pixels[inside, 1]).astype(int), 0, cam.height - 1)
        seen = depth_cur[rows, cols]
        ok = np.abs(seen - m[inside, 2]) <= occlusion_tol * m[inside, 2]
        valid[np.flatnonzero(inside)[~ok]] = False
    return pixels, valid


def true_projective(camera: Camera, R: ArrayLike, t: ArrayLike, n: ArrayLike, d: float) -> tuple[F64, F64]:
    """(G, e): G = s K (R + t nᵀ/d) K⁻¹ with s such that det G = 1, and e = s K t (docs/design.md §3)."""
    R = np.asarray(R, dtype=float).reshape(3, 3)
    t = np.asarray(t, dtype=float).reshape(3)
    n = np.asarray(n, dtype=float).reshape(3)
    if not (np.isfinite(d) and d != 0):
        raise ValueError(f"plane distance d must be finite and non-zero, got {d}")
    H = camera.K @ (R + np.outer(t, n) / d) @ camera.K_inv
    det = float(np.linalg.det(H))
    if not np.isfinite(det) or abs(det) < 1e-300:
        raise ValueError("R + t nᵀ/d is singular: the plane passes through the current camera centre")
    s = 1.0 / np.cbrt(det)
    return s * H, s * (camera.K @ t)


def true_parallax(camera: Camera, pixels: ArrayLike, depth: ArrayLike, n: ArrayLike, d: float) -> F64:
    """ρ*(p*) = (d − nᵀm*)/(d z*) for reference pixels (N, 2) at depths z* (N,); zero on the plane."""
    z = np.asarray(depth, dtype=float).ravel()
    if not np.all(np.isfinite(z)) or np.any(z <= 0):
        raise ValueError("depths must be finite and positive")
    if not (np.isfinite(d) and d != 0):
        raise ValueError(f"plane distance d must be finite and non-zero, got {d}")
    m = camera.backproject(pixels, z)
    return (d - m @ np.asarray(n, dtype=float).reshape(3)) / (d * z)


def dominant_plane(ref: Frame, region_mask: ArrayLike) -> tuple[F64, float]:
    """Least-squares plane nᵀm = d (‖n‖ = 1, d > 0) through the reference-frame points of a region.

    Total least squares: n is the direction of least spread of the back-projected points with finite
    depth inside ``region_mask`` (H, W); d = nᵀ(centroid).
    """
    mask = np.asarray(region_mask, dtype=bool)
    if mask.shape != ref.depth.shape:
        raise ValueError(f"region_mask shape {mask.shape} differs from the image {ref.depth.shape}")
    sel = (mask & np.isfinite(ref.depth)).ravel()
    if sel.sum() < 3:
        raise ValueError("the region holds fewer than 3 pixels with finite depth")
    m = ref.camera.backproject(ref.camera.pixel_grid()[sel], ref.depth.ravel()[sel])
    c = m.mean(axis=0)
    _, _, vt = np.linalg.svd(m - c, full_matrices=False)
    n = vt[-1]
    d = float(n @ c)
    if d < 0:
        n, d = -n, -d
    if d == 0:
        raise ValueError("the fitted plane passes through the camera centre")
    return n, d


def pose_error(T_wc: ArrayLike, T_wc_ref: ArrayLike) -> tuple[float, float]:
    """(translation error in m, rotation error in degrees) of the pose T_c*c = T_wc*⁻¹ T_wc."""
    T = inv_pose(np.asarray(T_wc_ref, dtype=float)) @ np.asarray(T_wc, dtype=float)
    return float(np.linalg.norm(T[:3, 3])), rotation_angle_deg(T[:3, :3])
