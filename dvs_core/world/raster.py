"""Numba z-buffer rasteriser equivalent to casting each pixel's ray and taking the first hit.

For a camera-frame triangle (v0, v1, v2) and the ray d = K⁻¹ p (d_z = 1) through pixel p, the hit's
barycentrics are b_i = dᵀc_i / dᵀn with c_0 = v1 × v2, c_1 = v2 × v0, c_2 = v0 × v1 and
n = (v1 − v0) × (v2 − v0), and its depth is z = v0ᵀn / dᵀn.  All four dot products are affine in the
pixel coordinates (u, v), so each triangle is scanned over the bounding box of its projection
(clipped against the near plane z = near) with exact, perspective-correct barycentrics and depth.
Both windings are drawn (surfaces are two-sided); ties on shared edges go to the first triangle.
"""

from __future__ import annotations

import time

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = ["rasterise", "warm_up"]


@numba.njit(cache=True, inline="always")
def _cross(a0, a1, a2, b0, b1, b2):  # type: ignore[no-untyped-def]
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@numba.njit(cache=True)
def _affine(c0, c1, c2, kinv):  # type: ignore[no-untyped-def]
    """Coefficients (A, B, C) with cᵀ K⁻¹ [u, v, 1]ᵀ = A u + B v + C."""
    A = c0 * kinv[0, 0] + c1 * kinv[1, 0] + c2 * kinv[2, 0]
    B = c0 * kinv[0, 1] + c1 * kinv[1, 1] + c2 * kinv[2, 1]
    C = c0 * kinv[0, 2] + c1 * kinv[1, 2] + c2 * kinv[2, 2]
    return A, B, C


@numba.njit(cache=True)
def _rasterise(verts, faces, K, kinv, width, height, near, zbuf, tri, bary):  # type: ignore[no-untyped-def]
    poly = np.empty((6, 3))
    for f in range(faces.shape[0]):
        i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
        zmax = max(verts[i0, 2], verts[i1, 2], verts[i2, 2])
        if zmax < near:
            continue
        # clip the triangle against z = near (Sutherland–Hodgman) for its screen bounding box
        m = 0
        idx = (i0, i1, i2)
        for k in range(3):
            a = idx[k]
            b = idx[(k + 1) % 3]
            za, zb = verts[a, 2], verts[b, 2]
            if za >= near:
                poly[m, 0], poly[m, 1], poly[m, 2] = verts[a, 0], verts[a, 1], za
                m += 1
            if (za >= near) != (zb >= near):
                s = (near - za) / (zb - za)
                poly[m, 0] = verts[a, 0] + s * (verts[b, 0] - verts[a, 0])
                poly[m, 1] = verts[a, 1] + s * (verts[b, 1] - verts[a, 1])
                poly[m, 2] = near
                m += 1
        umin, umax, vmin, vmax = np.inf, -np.inf, np.inf, -np.inf
        for k in range(m):
            x, y, z = poly[k, 0] / poly[k, 2], poly[k, 1] / poly[k, 2], 1.0
            pu = K[0, 0] * x + K[0, 1] * y + K[0, 2] * z
            pv = K[1, 1] * y + K[1, 2] * z
            umin, umax = min(umin, pu), max(umax, pu)
            vmin, vmax = min(vmin, pv), max(vmax, pv)
        c0 = max(0, int(np.ceil(umin)))
        c1 = min(width - 1, int(np.floor(umax)))
        r0 = max(0, int(np.ceil(vmin)))
        r1 = min(height - 1, int(np.floor(vmax)))
        if c0 > c1 or r0 > r1:
            continue
        ax, ay, az = verts[i0, 0], verts[i0, 1], verts[i0, 2]
        bx, by, bz = verts[i1, 0], verts[i1, 1], verts[i1, 2]
        cx, cy, cz = verts[i2, 0], verts[i2, 1], verts[i2, 2]
        nx, ny, nz = _cross(bx - ax, by - ay, bz - az, cx - ax, cy - ay, cz - az)
        num = ax * nx + ay * ny + az * nz
        if num == 0.0:  # the triangle's plane passes through the camera centre
            continue
        e0 = _affine(*_cross(bx, by, bz, cx, cy, cz), kinv)
        e1 = _affine(*_cross(cx, cy, cz, ax, ay, az), kinv)
        e2 = _affine(*_cross(ax, ay, az, bx, by, bz), kinv)
        dn = _affine(nx, ny, nz, kinv)
        for r in range(r0, r1 + 1):
            for c in range(c0, c1 + 1):
                den = dn[0] * c + dn[1] * r + dn[2]
                if den == 0.0:
                    continue
                w0 = (e0[0] * c + e0[1] * r + e0[2]) / den
                w1 = (e1[0] * c + e1[1] * r + e1[2]) / den
                w2 = (e2[0] * c + e2[1] * r + e2[2]) / den
                if w0 < 0.0 or w1 < 0.0 or w2 < 0.0:
                    continue
                z = num / den
                if z < near or z >= zbuf[r, c]:
                    continue
                zbuf[r, c] = z
                tri[r, c] = f
                bary[r, c, 0] = w1
                bary[r, c, 1] = w2


def rasterise(
    verts_cam: NDArray[np.float64],
    faces: NDArray[np.int32],
    K: NDArray[np.float64],
    width: int,
    height: int,
    near: float = 1e-3,
) -> tuple[NDArray[np.float64], NDArray[np.int32], NDArray[np.float64]]:
    """Per pixel: depth z (np.inf where empty), nearest triangle index (−1) and barycentrics (b1, b2).

    ``verts_cam`` are camera-frame vertices (V, 3); the hit point is b0 v0 + b1 v1 + b2 v2 with
    b0 = 1 − b1 − b2, and equals z · K⁻¹ [u, v, 1]ᵀ (ray casting through the pixel centre).
    """
    zbuf = np.full((height, width), np.inf)
    tri = np.full((height, width), -1, dtype=np.int32)
    bary = np.zeros((height, width, 2))
    K = np.ascontiguousarray(K, dtype=np.float64)
    _rasterise(
        np.ascontiguousarray(verts_cam, dtype=np.float64),
        np.ascontiguousarray(faces, dtype=np.int32),
        K,
        np.linalg.inv(K),
        int(width),
        int(height),
        float(near),
        zbuf,
        tri,
        bary,
    )
    return zbuf, tri, bary


def warm_up() -> float:
    """Compile (or load from the numba cache) the rasteriser; returns the seconds it took."""
    t0 = time.perf_counter()
    verts = np.array([[-1.0, -1.0, 2.0], [1.0, -1.0, 2.0], [0.0, 1.0, 2.0]])
    rasterise(verts, np.array([[0, 1, 2]], dtype=np.int32), np.diag([4.0, 4.0, 1.0]), 4, 4)
    return time.perf_counter() - t0
