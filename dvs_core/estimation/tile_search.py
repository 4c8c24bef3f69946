"""Test 6 of the self-check: search each tile of the template for where its texture really is.

Test 3 of :mod:`dvs_core.estimation.check` reads a tile's misregistration δ from the first-order
expansion of (32), r ≈ ∇I*ᵀδ + α + γ(I* − Ī*): a lower bound, and none beyond about a pixel, where the
expansion no longer holds (on relief the polynomial ρ* cannot follow, a bump of the terrain seen at a
large motion was 3–7 px off where test 3 read 0.43 px RMS over the template).  This test measures the
shift instead of linearising: the current image sampled at the warp, I(w(p*)) on the finest level, is
moved by every integer shift d of the window [−R, R]² (template pixels) and each tile of the test-3
grid is compared with the template under its own gain and bias (the least-squares fit of I* on the
shifted patch, as the local α, γ of test 3).  The shift of the tile is the minimum of the fit's mean
squared residual, refined to subpixel by a parabola through its neighbours in each direction.

A tile is read only when it is textured (test 3's criterion) and its texture is found: the best fit
explains at least :data:`MIN_MATCH` of its variance (an occluded or saturated tile matches nothing;
test 4 covers it).  It moves to its best shift only when that shift at least halves the residual at
the warp (:data:`MIN_GAIN`).  :mod:`dvs_core.estimation.check` takes the RMS of the shifts over the
read tiles, in current-image pixels (times the warp's magnification), against the usable limit
itself: unlike test 3 the read is not a lower bound (a tile 0.7 px off reads 0.7 px).
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from dvs_core.estimation.template import Level
from dvs_core.parallel import share

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

__all__ = ["Search", "searched_misregistration"]

RADIUS = 4
"""Search window [−R, R]² in finest-level template pixels: shifts beyond read R (the RMS is then
already beyond the limit)."""
MIN_MATCH = 0.8
"""ρ² a tile's best fit must reach for the tile to be read: the template's texture found there (a tile
the edge of an occluder crosses reaches 0.4–0.7 by moving the edge out of it)."""
MIN_GAIN = 2.0
"""A tile moves to its best shift only if that halves the mean squared residual at the warp: a tile off
by d leaves |∇I*|²d² on top of the noise there, which the right shift removes; a shift that gains less
is the noise of a weakly textured tile choosing among 81 shifts."""
_PARTS = 4
"""Parts (bands of tile rows) the two threads share (:func:`dvs_core.parallel.share`)."""


class Search(NamedTuple):
    """What test 6 measured."""

    rms_px: float
    """RMS of the searched shifts of the read tiles (``magnification`` units; 0 when none is read)."""
    found: float
    """Share of the template's gradient energy, over the tiles seen, in tiles whose texture is found."""


def searched_misregistration(
    level: Level,
    warped: F32,
    textured: NDArray[np.bool_],
    energy: F64,
    tiles: int,
    min_count: float,
    magnification: float,
) -> Search:
    """The searched shifts of the ``tiles`` × ``tiles`` grid (module docstring): their RMS over the
    ``textured`` tiles whose texture is found (count-weighted, in ``magnification`` units per template
    pixel), and the share of ``energy`` (per tile) in the tiles whose texture is found, over the tiles
    seen in at least ``min_count`` (pixel, channel) terms; ``warped`` is I(w(p*)) (C, N) on the level's
    pixels, NaN where it says nothing (not visible, clipped)."""
    _, _, bw, bh = level.box
    C = warped.shape[0]
    T = np.full((C, bh * bw), np.nan, np.float32)
    B = np.full((C, bh * bw), np.nan, np.float32)
    T[:, level.sel] = level.ref
    B[:, level.sel] = warped
    k = tiles
    tu = np.clip(((level.pn[:, 0] + 1.0) * 0.5 * k).astype(np.int64), 0, k - 1)
    tv = np.clip(((level.pn[:, 1] + 1.0) * 0.5 * k).astype(np.int64), 0, k - 1)
    tile = np.full(bh * bw, -1, np.int64)
    tile[level.sel] = tv * k + tu
    grid = (C, bh, bw)
    mse, rho2, count = _shift_costs(T.reshape(grid), B.reshape(grid), tile.reshape(bh, bw), k, RADIUS)
    side = 2 * RADIUS + 1
    mse = mse.reshape(side, side, k * k)
    best = np.argmin(np.where(np.isfinite(mse), mse, np.inf).reshape(side * side, -1), axis=0)
    iy, ix = np.divmod(best, side)
    t = np.arange(k * k)
    seen = count >= min_count
    found = seen & (rho2.reshape(side, side, k * k)[iy, ix, t] >= MIN_MATCH)
    share = float(np.sum(energy[found]) / max(np.sum(energy[seen]), 1e-12))
    read = textured & found
    if not read.any():
        return Search(0.0, share)
    moved = mse[iy, ix, t] * MIN_GAIN <= mse[RADIUS, RADIUS]  # else the tile stays at the warp
    iy, ix = np.where(moved, iy, RADIUS), np.where(moved, ix, RADIUS)
    dx = (ix - RADIUS) + _vertex(mse, iy, ix, t, axis=1)
    dy = (iy - RADIUS) + _vertex(mse, iy, ix, t, axis=0)
    w = count[read]
    d2 = (dx[read] ** 2 + dy[read] ** 2) * magnification**2
    return Search(float(np.sqrt(np.sum(w * d2) / np.sum(w))), share)


def _vertex(mse: F64, iy: NDArray[np.int64], ix: NDArray[np.int64], t: NDArray[np.int64], axis: int) -> F64:
    """Subpixel offset of the parabola through the minimum and its two neighbours along ``axis`` (0 at the
    window's edge or where a neighbour is missing)."""
    side = mse.shape[0]
    i = iy if axis == 0 else ix
    lo, hi = np.maximum(i - 1, 0), np.minimum(i + 1, side - 1)
    m0 = mse[iy, ix, t]
    m_lo = mse[lo, ix, t] if axis == 0 else mse[iy, lo, t]
    m_hi = mse[hi, ix, t] if axis == 0 else mse[iy, hi, t]
    with np.errstate(invalid="ignore", divide="ignore"):  # a neighbour off the box: inf
        curv = m_lo - 2.0 * m0 + m_hi
        ok = (i > 0) & (i < side - 1) & np.isfinite(curv) & (curv > 0)
        off = np.where(ok, 0.5 * (m_lo - m_hi) / np.where(ok, curv, 1.0), 0.0)
    return np.clip(off, -0.5, 0.5)


def _shift_costs(T: F32, B: F32, tile: I64, k: int, R: int) -> tuple[F64, F64, F64]:
    """For every shift d of [−R, R]² (row-major, dy outer) and tile of the k × k grid: the mean squared
    residual of the least-squares fit I*(p) ≈ a + g·B(p + d) per channel, summed over the channels, ρ²
    of that fit (explained share of the template's variance), and the tile's count of (pixel, channel)
    terms at d = 0.  The rows of tiles are shared by the two threads (:func:`dvs_core.parallel.share`):
    a tile's sums are taken by one thread over its pixels in row-major order, so the result does not
    depend on the split."""
    side = 2 * R + 1
    if side % 3:
        raise ValueError(f"the search window's side must be a multiple of 3 (R = 1, 4, 7 …), got R = {R}")
    n_tiles = k * k
    sums = np.zeros((n_tiles, T.shape[0], 6, side * side))  # n, Σt, Σb, Σtt, Σbb, Σtb per shift
    mse = np.full((side * side, n_tiles), np.inf)
    rho2 = np.zeros((side * side, n_tiles))
    count = np.zeros(n_tiles)
    box = _tile_boxes(tile, n_tiles)
    parts = min(_PARTS, k)
    out = (sums, mse, rho2, count)
    share(lambda i, n: _part(T, B, tile, box, k, R, k * i // n, k * (i + 1) // n, *out), parts)
    return mse, rho2, count


@numba.njit(cache=True, nogil=True)
def _part(T, B, tile, box, k, R, row0, row1, s, mse, rho2, count):  # type: ignore[no-untyped-def]  # pragma: no cover
    """:func:`_shift_costs` for the tiles of the grid rows row0 … row1 − 1 (``box``: their bounding boxes,
    :func:`_tile_boxes`).  A tile's sums at a shift run
    over its pixels in row-major order, each pixel counted when both it and the shifted pixel are
    finite (products in float32 as the images, sums in float64).  Where the shifted images of the
    tile's bounding box are all inside and finite (most tiles), n, Σt and Σtt are the same at every
    shift: taken once, in the same order, so the same sums."""
    C = T.shape[0]
    side = 2 * R + 1
    for tt in range(row0 * k, row1 * k):
        y0, y1, x0, x1 = box[tt]
        if y1 <= y0:
            continue
        for ch in range(C):
            inside = _finite(B[ch], y0 - R, y1 + R, x0 - R, x1 + R)
            n = 0.0
            st = 0.0
            stt = 0.0
            if inside:
                for y in range(y0, y1):
                    for x in range(x0, x1):
                        tv = T[ch, y, x]
                        if tile[y, x] == tt and np.isfinite(tv):
                            n += 1.0
                            st += tv
                            stt += tv * tv
            for dy in range(-R, R + 1):
                for dx in range(-R, R + 1, 3):
                    j = (dy + R) * side + (dx + R)
                    if inside:
                        three = _shifted_sums(T[ch], B[ch], tile, tt, y0, y1, x0, x1, dy, dx)
                        for i in range(3):
                            s[tt, ch, 0, j + i], s[tt, ch, 1, j + i], s[tt, ch, 3, j + i] = n, st, stt
                            s[tt, ch, 2, j + i], s[tt, ch, 4, j + i], s[tt, ch, 5, j + i] = three[i]
                    else:
                        for i in range(3):
                            sums = _checked_sums(T[ch], B[ch], tile, tt, y0, y1, x0, x1, dy, dx + i)
                            for m in range(6):
                                s[tt, ch, m, j + i] = sums[m]
        for j in range(side * side):
            sse = 0.0
            var = 0.0
            n_all = 0.0
            for ch in range(C):
                n = s[tt, ch, 0, j]
                if n < 8:
                    continue
                stt = s[tt, ch, 3, j] - s[tt, ch, 1, j] ** 2 / n
                sbb = s[tt, ch, 4, j] - s[tt, ch, 2, j] ** 2 / n
                stb = s[tt, ch, 5, j] - s[tt, ch, 1, j] * s[tt, ch, 2, j] / n
                fit = stb * stb / sbb if sbb > 1e-9 else 0.0
                sse += (stt - fit) / n
                var += stt / n
                n_all += n
            if n_all == 0:
                continue
            mse[j, tt] = sse
            rho2[j, tt] = 1.0 - sse / var if var > 1e-9 else 0.0
            if j == R * side + R:
                count[tt] = n_all


@numba.njit(cache=True, nogil=True)
def _tile_boxes(tile, n_tiles):  # type: ignore[no-untyped-def]  # pragma: no cover - jitted
    """(y0, y1, x0, x1) bounding each tile's pixels (y1 = y0 = 0 for a tile without pixels)."""
    H, W = tile.shape
    box = np.zeros((n_tiles, 4), np.int64)
    box[:, 0] = H
    box[:, 2] = W
    for y in range(H):
        for x in range(W):
            tt = tile[y, x]
            if tt >= 0:
                box[tt, 0] = min(box[tt, 0], y)
                box[tt, 1] = max(box[tt, 1], y + 1)
                box[tt, 2] = min(box[tt, 2], x)
                box[tt, 3] = max(box[tt, 3], x + 1)
    for tt in range(n_tiles):
        if box[tt, 1] == 0:
            box[tt, 0] = 0
    return box


@numba.njit(cache=True, nogil=True, inline="always")
def _finite(img, y0, y1, x0, x1):  # type: ignore[no-untyped-def]  # pragma: no cover - jitted
    """Whether img[y0:y1, x0:x1] lies inside the image and is finite."""
    H, W = img.shape
    if y0 < 0 or x0 < 0 or y1 > H or x1 > W:
        return False
    for y in range(y0, y1):
        for x in range(x0, x1):
            if not np.isfinite(img[y, x]):
                return False
    return True


@numba.njit(cache=True, nogil=True, inline="always")
def _shifted_sums(T, B, tile, tt, y0, y1, x0, x1, dy, dx):  # type: ignore[no-untyped-def]  # pragma: no cover
    """(Σb, Σbb, Σtb) of tile ``tt`` at the shifts (dy, dx), (dy, dx + 1), (dy, dx + 2), the shifted box
    inside and finite: three shifts in one sweep (nine independent sums: the sweep is not bound by the
    latency of one sum's additions), each sum in the tiles's row-major order."""
    a0 = a1 = a2 = b0 = b1 = b2 = c0 = c1 = c2 = 0.0
    for y in range(y0, y1):
        row = B[y + dy]
        for x in range(x0, x1):
            tv = T[y, x]
            if tile[y, x] == tt and np.isfinite(tv):
                v0, v1, v2 = row[x + dx], row[x + dx + 1], row[x + dx + 2]
                a0 += v0
                a1 += v1
                a2 += v2
                b0 += v0 * v0
                b1 += v1 * v1
                b2 += v2 * v2
                c0 += tv * v0
                c1 += tv * v1
                c2 += tv * v2
    return (a0, b0, c0), (a1, b1, c1), (a2, b2, c2)


@numba.njit(cache=True, nogil=True, inline="always")
def _checked_sums(T, B, tile, tt, y0, y1, x0, x1, dy, dx):  # type: ignore[no-untyped-def]  # pragma: no cover
    """n, Σt, Σb, Σtt, Σbb, Σtb of tile ``tt`` at shift (dy, dx) over the pixels whose shifted pixel is
    inside the image and finite."""
    H, W = B.shape
    n = 0.0
    st = 0.0
    sb = 0.0
    stt = 0.0
    sbb = 0.0
    stb = 0.0
    for y in range(max(y0, -dy), min(y1, H - dy)):
        for x in range(max(x0, -dx), min(x1, W - dx)):
            tv = T[y, x]
            bv = B[y + dy, x + dx]
            if tile[y, x] == tt and np.isfinite(tv) and np.isfinite(bv):
                n += 1.0
                st += tv
                sb += bv
                stt += tv * tv
                sbb += bv * bv
                stb += tv * bv
    return n, st, sb, stt, sbb, stb
