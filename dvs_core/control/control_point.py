"""The control point p* (Section III-B, Corollary 3.2) and its image positions (for the paths).

Corollary 3.2: a point with zero parallax always exists (the dominant plane crosses the object),
and for robustness to calibration errors p* should be as close as possible to the object's centre.

Image position of the control point: K̂⁻¹ p ∝ H m*' + ρ* e' = m*' + ε_v by (3), (11) and (12), so the
actual position is K̂ (m*' + ε_v) dehomogenised, and the planned one K̂ (m*' + ε*_v).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dvs_core.camera import Camera
from dvs_core.control.inputs import as_intrinsics, as_vector

F64 = NDArray[np.float64]

__all__ = ["choose_control_point", "image_position"]

RhoSource = Callable[[F64], ArrayLike] | ArrayLike


def _template_pixels(mask_or_region: ArrayLike | tuple[int, int, int, int]) -> F64:
    """Pixels (N, 2) = (u, v) of a boolean mask (H×W) or of an inclusive box (u_min, v_min, u_max, v_max)."""
    if isinstance(mask_or_region, tuple):
        if len(mask_or_region) != 4:
            raise ValueError(f"region must be (u_min, v_min, u_max, v_max), got {mask_or_region}")
        u0, v0, u1, v1 = (int(x) for x in mask_or_region)
        if u1 < u0 or v1 < v0 or min(u0, v0) < 0:
            raise ValueError(f"region needs 0 <= u_min <= u_max, 0 <= v_min <= v_max, got {mask_or_region}")
        u, v = (g.ravel() for g in np.meshgrid(np.arange(u0, u1 + 1), np.arange(v0, v1 + 1)))
    else:
        mask = np.asarray(mask_or_region)
        if mask.ndim != 2 or mask.dtype != bool:
            raise ValueError(f"mask must be a 2-D boolean array, got dtype {mask.dtype}, shape {mask.shape}")
        v, u = np.nonzero(mask)
        if u.size == 0:
            raise ValueError("mask selects no pixel")
    return np.stack([u.ravel(), v.ravel()], axis=1).astype(float)


def _parallax_at(rho_at: RhoSource, pixels: F64) -> F64:
    if callable(rho_at):
        rho = np.asarray(rho_at(pixels), dtype=float).reshape(-1)
    else:
        field = np.asarray(rho_at, dtype=float)
        idx = pixels.astype(int)
        if field.ndim != 2 or idx[:, 1].max() >= field.shape[0] or idx[:, 0].max() >= field.shape[1]:
            raise ValueError(f"rho_at array of shape {field.shape} does not cover the template pixels")
        rho = field[idx[:, 1], idx[:, 0]]
    if rho.shape != (len(pixels),) or not np.all(np.isfinite(rho)):
        raise ValueError("rho_at must give one finite parallax per template pixel")
    return rho


def choose_control_point(
    mask_or_region: ArrayLike | tuple[int, int, int, int],
    rho_at: RhoSource | None = None,
    *,
    weight: float = 0.25,
) -> F64:
    """Control point p* (2,) of a template: near its centre, with small parallax |ρ*| (Corollary 3.2).

    Minimises  |ρ*(p)| / max|ρ*| + weight · ‖p − c‖ / max‖p − c‖  over the template pixels, c being
    their centroid (both terms scaled to [0, 1]); the default weight 0.25 favours a small parallax
    (the stability condition of Theorem 3.2) over centrality.  Without ``rho_at`` this is the pixel
    nearest the centroid.  ``rho_at`` is an image-indexed array ρ*[v, u] or a callable mapping
    pixels (N, 2) to ρ* (N,).  ``mask_or_region`` is a boolean H×W mask or a box (u_min, v_min, u_max, v_max).
    """
    if not (np.isfinite(weight) and weight > 0):
        raise ValueError(f"weight must be > 0, got {weight}")
    pixels = _template_pixels(mask_or_region)
    dist = np.linalg.norm(pixels - pixels.mean(axis=0), axis=1)
    cost = dist / max(float(dist.max()), 1e-12) * weight
    if rho_at is not None:
        rho = np.abs(_parallax_at(rho_at, pixels))
        cost = cost + rho / max(float(rho.max()), 1e-300)
    return pixels[int(np.argmin(cost))].copy()


def image_position(K_hat: Camera | ArrayLike, m_star_prime: ArrayLike, eps_v: ArrayLike) -> F64:
    """Pixel (2,) of K̂ (m*' + ε_v) dehomogenised: the control point's image for the error ε_v."""
    m = as_vector(m_star_prime, 3, "m_star_prime") + as_vector(eps_v, 3, "eps_v")
    return dehomogenise(as_intrinsics(K_hat) @ m)


def dehomogenise(q: F64) -> F64:
    """(q₁/q₃, q₂/q₃); a ValueError if q₃ ≤ 0 (the point would be behind the camera)."""
    if not q[2] > 1e-12:
        raise ValueError(f"the control point maps behind the camera (third coordinate {q[2]:.3g})")
    return q[:2] / q[2]
