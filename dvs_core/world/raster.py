"""Numba z-buffer rasteriser equivalent to casting each pixel's ray and taking the first hit.

For a camera-frame triangle (v0, v1, v2) and the ray d = K⁻¹ p (d_z = 1) through pixel p, the hit's
barycentrics are b_i = dᵀc_i / dᵀn with c_0 = v1 × v2, c_1 = v2 × v0, c_2 = v0 × v1 and
n = (v1 − v0) × (v2 − v0), and its depth is z = v0ᵀn / dᵀn.  All four dot products are affine in the
pixel coordinates (u, v), so each triangle is scanned over the bounding box of its projection
(clipped against the near plane z = near) with exact, perspective-correct barycentrics and depth.
Both windings are drawn (surfaces are two-sided); ties on shared edges go to the first triangle.

Two passes, each split over both cores (:mod:`dvs_core.world.parallel`): the set-up of every face
(near-plane clipping, screen box, the affine coefficients) over parts of the faces, then the scan over
bands of rows.  Between them the faces are binned by band (:func:`bins`), in face order, so a band
draws only the faces whose box meets it, in order (the ties stay the same), instead of every part
visiting every face's box.  Faces whose box misses the screen are culled in the set-up.  Within a row
the scan starts and ends at the columns where the edge functions dᵀc_i change sign (one pixel of margin
for rounding), not at the box, and each pixel runs the same arithmetic as a full per-pixel test: the
images do not change.
"""

from __future__ import annotations

import time

import numba
import numpy as np
from numpy.typing import NDArray

from dvs_core.world.parallel import BAND, run_parts

__all__ = ["barycentrics", "bins", "rasterise", "scan", "scan_band", "warm_up"]

_SPAN_MIN = 6
"""Boxes at most this many columns wide are scanned whole (finding the span would cost more)."""


@numba.njit(cache=True, inline="always")
def _cross(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float) -> tuple[float, float, float]:
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@numba.njit(cache=True)
def _affine(c0: float, c1: float, c2: float, kinv: NDArray[np.float64]) -> tuple[float, float, float]:
    """Coefficients (A, B, C) with cᵀ K⁻¹ [u, v, 1]ᵀ = A u + B v + C."""
    A = c0 * kinv[0, 0] + c1 * kinv[1, 0] + c2 * kinv[2, 0]
    B = c0 * kinv[0, 1] + c1 * kinv[1, 1] + c2 * kinv[2, 1]
    C = c0 * kinv[0, 2] + c1 * kinv[1, 2] + c2 * kinv[2, 2]
    return A, B, C


# The set-up and the scan are compiled with error_model="numpy", without Python's test of every division
# for a zero divisor (5-8 % of the scan's time, the same bits): none can be zero there (a clipped vertex
# has z ≥ near > 0, an edge is cut only between z on either side of near, _span divides by A ≠ 0, a
# depth by a dᵀn of the hit's sign).
@numba.njit(cache=True, nogil=True, error_model="numpy")
def _setup(verts, faces, K, kinv, width, height, near, coef, box, part, parts):  # type: ignore[no-untyped-def]
    """Per face: box = (c0, c1, r0, r1) of its clipped projection (c0 > c1: culled) and
    coef = (edge functions 0, 1, 2, dᵀn as (A, B, C) each, v0ᵀn)."""
    poly = np.empty((6, 3))
    n_faces = faces.shape[0]
    for f in range(n_faces * part // parts, n_faces * (part + 1) // parts):
        box[f, 0], box[f, 1] = 1, 0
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
        if c0 > c1 or r0 > r1:  # outside the view frustum
            continue
        ax, ay, az = verts[i0, 0], verts[i0, 1], verts[i0, 2]
        bx, by, bz = verts[i1, 0], verts[i1, 1], verts[i1, 2]
        cx, cy, cz = verts[i2, 0], verts[i2, 1], verts[i2, 2]
        nx, ny, nz = _cross(bx - ax, by - ay, bz - az, cx - ax, cy - ay, cz - az)
        num = ax * nx + ay * ny + az * nz
        if num == 0.0:  # the triangle's plane passes through the camera centre
            continue
        coef[f, 0:3] = _affine(*_cross(bx, by, bz, cx, cy, cz), kinv)
        coef[f, 3:6] = _affine(*_cross(cx, cy, cz, ax, ay, az), kinv)
        coef[f, 6:9] = _affine(*_cross(ax, ay, az, bx, by, bz), kinv)
        coef[f, 9:12] = _affine(nx, ny, nz, kinv)
        coef[f, 12] = num
        box[f, 0], box[f, 1], box[f, 2], box[f, 3] = c0, c1, r0, r1


@numba.njit(cache=True, inline="always", error_model="numpy")
def _span(e, s, r, c0, c1):  # type: ignore[no-untyped-def]
    """Columns [lo, hi] of row r where s·(A c + B r + C) ≥ 0 for the three edge functions in ``e``,
    widened by one pixel, within [c0, c1] (lo > hi: none)."""
    lo, hi = float(c0), float(c1)
    for i in range(0, 9, 3):
        A, rest = s * e[i], s * (e[i + 1] * r + e[i + 2])
        if A > 0.0:
            lo = max(lo, np.floor(-rest / A) - 1.0)
        elif A < 0.0:
            hi = min(hi, np.ceil(-rest / A) + 1.0)
        elif rest < 0.0:
            return 1, 0
    if lo > hi:
        return 1, 0
    return int(lo), int(hi)


@numba.njit(cache=True)
def bins(box, height):  # type: ignore[no-untyped-def]
    """The faces of each band of :data:`BAND` rows, in face order: band b's are
    ``order[start[b]:start[b + 1]]`` (a face whose box spans several bands is in each of them)."""
    n_bands = (height + BAND - 1) // BAND
    start = np.zeros(n_bands + 1, np.int64)
    for f in range(box.shape[0]):
        if box[f, 0] <= box[f, 1]:
            for b in range(box[f, 2] // BAND, box[f, 3] // BAND + 1):
                start[b + 1] += 1
    for b in range(n_bands):
        start[b + 1] += start[b]
    order = np.empty(start[n_bands], np.int64)
    fill = start[:n_bands].copy()
    for f in range(box.shape[0]):
        if box[f, 0] <= box[f, 1]:
            for b in range(box[f, 2] // BAND, box[f, 3] // BAND + 1):
                order[fill[b]] = f
                fill[b] += 1
    return start, order


@numba.njit(cache=True, nogil=True, error_model="numpy")
def scan_band(coef, box, start, order, near, zbuf, tri, b):  # type: ignore[no-untyped-def]
    """Z-buffer band b's faces (:func:`bins`) in order over its rows: depth and face per pixel."""
    height, width = zbuf.shape
    top, bottom = b * BAND, min((b + 1) * BAND, height) - 1
    for r in range(top, bottom + 1):
        for c in range(width):
            zbuf[r, c] = np.inf
            tri[r, c] = -1
    for i in range(start[b], start[b + 1]):
        f = order[i]
        c0, c1 = box[f, 0], box[f, 1]
        e = coef[f]
        num = e[12]
        s = 1.0 if num > 0.0 else -1.0  # a hit in front (z > 0) has sign(dᵀn) = sign(num)
        for r in range(max(box[f, 2], top), min(box[f, 3], bottom) + 1):
            lo, hi = (c0, c1) if c1 - c0 < _SPAN_MIN else _span(e, s, r, c0, c1)
            for c in range(lo, hi + 1):
                den = e[9] * c + e[10] * r + e[11]
                if not s * den > 0.0:
                    continue
                n0 = e[0] * c + e[1] * r + e[2]
                n1 = e[3] * c + e[4] * r + e[5]
                n2 = e[6] * c + e[7] * r + e[8]
                if s * n0 < 0.0 or s * n1 < 0.0 or s * n2 < 0.0:  # a barycentric b_i = n_i/den < 0
                    continue
                z = num / den
                if z < near or z >= zbuf[r, c]:
                    continue
                zbuf[r, c] = z
                tri[r, c] = f


@numba.njit(cache=True, nogil=True)
def _scan(coef, box, start, order, near, zbuf, tri, part, parts):  # type: ignore[no-untyped-def]
    """:func:`scan_band` over this part's bands (b ≡ part mod parts)."""
    for b in range(part, start.size - 1, parts):
        scan_band(coef, box, start, order, near, zbuf, tri, b)


@numba.njit(cache=True, nogil=True)
def _barycentrics(coef, tri, bary, part, parts):  # type: ignore[no-untyped-def]
    """bary[r, c] = (b1, b2) = (n1, n2) / dᵀn of the pixel's face, with :func:`_scan`'s arithmetic."""
    height, width = tri.shape
    for b in range(part, (height + BAND - 1) // BAND, parts):
        for r in range(b * BAND, min((b + 1) * BAND, height)):
            for c in range(width):
                f = tri[r, c]
                if f < 0:
                    continue
                e = coef[f]
                den = e[9] * c + e[10] * r + e[11]
                bary[r, c, 0] = (e[3] * c + e[4] * r + e[5]) / den
                bary[r, c, 1] = (e[6] * c + e[7] * r + e[8]) / den


def rasterise(
    verts_cam: NDArray[np.float64],
    faces: NDArray[np.int32],
    K: NDArray[np.float64],
    width: int,
    height: int,
    near: float = 1e-3,
) -> tuple[NDArray[np.float64], NDArray[np.int32], NDArray[np.float64]]:
    """Per pixel: depth z (np.inf where empty) and nearest triangle index (−1); per face: the
    coefficients (F, 13) of the scan (edge functions n_0, n_1, n_2 and dᵀn as (A, B, C) in the pixel
    coordinates, then v0ᵀn), from which the barycentrics b_i = n_i / dᵀn of any pixel follow
    (:func:`barycentrics`; rows of faces that were culled are undefined).

    ``verts_cam`` are camera-frame vertices (V, 3); the hit point is b0 v0 + b1 v1 + b2 v2 with
    b0 = 1 − b1 − b2, and equals z · K⁻¹ [u, v, 1]ᵀ (ray casting through the pixel centre).
    The barycentrics are not stored per pixel: the texture pass and :func:`barycentrics` recompute
    them from the coefficients with the scan's arithmetic, so they are the same bits.
    """
    width, height = int(width), int(height)
    K = np.ascontiguousarray(K, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int32)
    coef = np.empty((len(faces), 13))
    box = np.empty((len(faces), 4), np.int64)
    run_parts(
        _setup, np.ascontiguousarray(verts_cam, dtype=np.float64), faces, K, np.linalg.inv(K),
        width, height, float(near), coef, box,
    )  # fmt: skip
    return (*scan(coef, box, width, height, near), coef)


def scan(
    coef: NDArray[np.float64], box: NDArray[np.int64], width: int, height: int, near: float
) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
    """The z-buffer (depth, np.inf where empty) and triangle per pixel (−1) of faces set up by
    :func:`_setup` (``coef`` may carry more columns after its 13)."""
    zbuf = np.empty((height, width))
    tri = np.empty((height, width), dtype=np.int32)
    run_parts(_scan, coef, box, *bins(box, height), float(near), zbuf, tri)
    return zbuf, tri


def barycentrics(coef: NDArray[np.float64], tri: NDArray[np.int32]) -> NDArray[np.float64]:
    """(H, W, 2): the barycentrics (b1, b2) of each pixel's hit, from :func:`rasterise`'s face
    coefficients and triangle indices, bit for bit those of the z-buffer's test (undefined where
    ``tri`` is −1)."""
    bary = np.empty((*tri.shape, 2))
    run_parts(_barycentrics, coef, tri, bary)
    return bary


def warm_up() -> float:
    """Compile (or load from the numba cache) the rasteriser; returns the seconds it took."""
    t0 = time.perf_counter()
    verts = np.array([[-1.0, -1.0, 2.0], [1.0, -1.0, 2.0], [0.0, 1.0, 2.0]])
    _, tri, coef = rasterise(verts, np.array([[0, 1, 2]], dtype=np.int32), np.diag([4.0, 4.0, 1.0]), 4, 4)
    barycentrics(coef, tri)
    return time.perf_counter() - t0
