"""The self-check's tiles over a template level (tests 3–4 of :mod:`dvs_core.estimation.check`).

The template is cut into :data:`TILES` × :data:`TILES` tiles of its normalised square [-1, 1]².  Per
tile, over its pixels and their channels, with the regressors f = (g_u, g_v, 1, I*) (g = ∇I* in level
pixels), the moments are A = Σ f fᵀ, b = Σ f r, the count of (pixel, channel) terms and Σ p_n.  All
but b depend on the template alone: :class:`TileSums` holds them over every pixel of a level (computed
once, cached on the level), so that a tracked frame's check sums b over its pixels and subtracts A and
the count of the few it leaves out, instead of summing f fᵀ over the many it keeps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]

__all__ = ["TILES", "TileSums", "add_residual", "add_terms", "tile_moments", "tile_of", "tile_sums"]

TILES = 16


@dataclass(frozen=True)
class TileSums:
    """The template-only part of the tile moments of a level of N pixels and C channels."""

    tile: NDArray[np.int64]
    """Tile of each pixel (N,): row-major over the k × k grid, the border tiles hold the rest."""
    energy: F64
    """Σ_channels |∇I*|² per pixel (N,), normalised units: the information about a shift (test 2)."""
    grad_norm: F64
    """|∇I*| per channel and pixel (C, N), level pixels (the slack of test 2's inliers)."""
    A: F64
    """Σ f fᵀ over every pixel of each tile (k², 4, 4)."""
    count: F64
    """(pixel, channel) terms of each tile (k²)."""
    centre: F64
    """Σ p_n over the pixels of each tile (k², 2)."""


def tile_sums(pn: F64, grad: F32, ref: F32, to_level: float, k: int = TILES) -> TileSums:
    """The :class:`TileSums` of a level: its pixels ``pn`` (N, 2), ∇I* ``grad`` (C, N, 2) in normalised
    units and I* ``ref`` (C, N)."""
    tl = np.float32(to_level)
    A, _, count, centre = tile_moments(pn, grad, ref, np.zeros_like(ref), np.ones(len(pn), np.bool_), tl, k)
    return TileSums(
        tile=_tiles_of(pn, k),
        energy=np.sum(grad.astype(np.float64) ** 2, axis=(0, 2)),
        grad_norm=np.sqrt(np.sum((grad / tl).astype(np.float64) ** 2, axis=2)),
        A=A,
        count=count,
        centre=centre,
    )


def _tiles_of(pn: F64, k: int) -> NDArray[np.int64]:
    """:func:`tile_of` of every pixel."""
    t = np.clip(((pn + 1.0) * 0.5 * k).astype(np.int64), 0, k - 1)
    return t[:, 1] * k + t[:, 0]


@numba.njit(cache=True, nogil=True, inline="always")
def tile_of(pn, n, k):  # type: ignore[no-untyped-def]  # pragma: no cover - jitted
    """Index of the tile of the k × k grid over [-1, 1]² holding p_n (the border tiles hold the rest)."""
    tu = min(max(int((pn[n, 0] + 1.0) * 0.5 * k), 0), k - 1)
    tv = min(max(int((pn[n, 1] + 1.0) * 0.5 * k), 0), k - 1)
    return tv * k + tu


@numba.njit(cache=True, nogil=True, inline="always")
def add_terms(A, count, t, grad, ref, n, to_level, sign, f):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Add (``sign`` 1) or remove (−1) pixel n's terms, one per channel, to tile t's A = Σ f fᵀ,
    f = (g_u, g_v, 1, I*) (``f`` a buffer of 4), and count."""
    for ch in range(ref.shape[0]):
        f[0] = grad[ch, n, 0] / to_level
        f[1] = grad[ch, n, 1] / to_level
        f[2] = 1.0
        f[3] = ref[ch, n]
        for i in range(4):
            for j in range(4):
                A[t, i, j] += sign * f[i] * f[j]
        count[t] += sign


@numba.njit(cache=True, nogil=True, inline="always")
def add_residual(b, t, grad, ref, r, n, to_level):  # type: ignore[no-untyped-def]  # pragma: no cover - jitted
    """b += f r for pixel n's channels in tile t (a non-finite residual counts as 0)."""
    for ch in range(ref.shape[0]):
        rr = r[ch, n]
        rr = rr if np.isfinite(rr) else 0.0
        b[t, 0] += grad[ch, n, 0] / to_level * rr
        b[t, 1] += grad[ch, n, 1] / to_level * rr
        b[t, 2] += rr
        b[t, 3] += ref[ch, n] * rr


@numba.njit(cache=True, nogil=True)
def tile_moments(pn, grad, ref, r, sel, to_level, k):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Per tile of the k × k grid over the template, over its selected pixels and their channels:
    A = Σ f fᵀ (k², 4, 4), b = Σ f r (k², 4), the count of (pixel, channel) terms (k²) and Σ p_n over
    the pixels (k², 2)."""
    N = pn.shape[0]
    A = np.zeros((k * k, 4, 4))
    b = np.zeros((k * k, 4))
    count = np.zeros(k * k)
    centre = np.zeros((k * k, 2))
    f = np.empty(4)
    for n in range(N):
        if not sel[n]:
            continue
        t = tile_of(pn, n, k)
        centre[t, 0] += pn[n, 0]
        centre[t, 1] += pn[n, 1]
        add_terms(A, count, t, grad, ref, n, to_level, 1.0, f)
        add_residual(b, t, grad, ref, r, n, to_level)
    return A, b, count, centre
