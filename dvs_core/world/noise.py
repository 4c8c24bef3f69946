"""The camera's last stage: Gaussian noise, clipping to [0, 255] and 8-bit rounding, in one pass per part.

The noise of image element n depends only on the frame's seed and n, not on how the image is split
between the threads (:mod:`dvs_core.world.parallel`): element n takes the outputs n·256 + j (j = 0, 1, …)
of one SplitMix64 stream (Steele, Lea & Flood 2014) started at the seed, and turns them into a standard
normal with the 256-layer ziggurat of Marsaglia & Tsang (2000), as numpy's generator does (52-bit
mantissa, sign bit, wedge and tail tests; one draw suffices 99 % of the time).  The seed is drawn from the
caller's generator once per frame, so a seeded run renders the same noisy images every time.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from dvs_core.world.parallel import BAND, run_parts

__all__ = ["finish", "finish_rows", "standard_normal"]

_R = 3.6541528853610088
"""Start of the ziggurat's tail (its base layer ends there)."""


def _tables() -> tuple[NDArray[np.uint64], NDArray[np.float64], NDArray[np.float64]]:
    """Marsaglia & Tsang's tables for 256 layers of area 0.00492867323399 and 52-bit mantissas:
    ki (acceptance bounds), wi (scales to x) and fi (the density at the layers' edges)."""
    m1, vn = 2.0**52, 0.00492867323399
    dn = tn = _R
    q = vn / np.exp(-0.5 * dn * dn)
    ki, wi, fi = np.zeros(256, np.uint64), np.zeros(256), np.zeros(256)
    ki[0], wi[0], wi[255] = np.uint64(dn / q * m1), q / m1, dn / m1
    fi[0], fi[255] = 1.0, np.exp(-0.5 * dn * dn)
    for i in range(254, 0, -1):
        dn = np.sqrt(-2.0 * np.log(vn / dn + np.exp(-0.5 * dn * dn)))
        ki[i + 1] = np.uint64(dn / tn * m1)
        tn = dn
        fi[i], wi[i] = np.exp(-0.5 * dn * dn), dn / m1
    return ki, wi, fi


_KI, _WI, _FI = _tables()
_GAMMA = np.uint64(0x9E3779B97F4A7C15)


@numba.njit(cache=True, inline="always")
def _draw(seed, k):  # type: ignore[no-untyped-def]
    """Output k of the SplitMix64 stream that starts at ``seed`` (uint64 arithmetic wraps)."""
    z = seed + (k + np.uint64(1)) * _GAMMA
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@numba.njit(cache=True, inline="always")
def _uniform(seed, k):  # type: ignore[no-untyped-def]
    """A double in [0, 1) from output k."""
    return np.float64(np.int64(_draw(seed, k) >> np.uint64(11))) * 2.0**-53


@numba.njit(cache=True)
def _normal(seed, n):  # type: ignore[no-untyped-def]
    """The standard normal of element n: the first draw's rectangle test here, the rest in :func:`_slow`."""
    k = np.uint64(n) * np.uint64(256)
    u = _draw(seed, k)
    idx = np.intp(u & np.uint64(0xFF))
    rabs = (u >> np.uint64(9)) & np.uint64(0x000FFFFFFFFFFFFF)
    if rabs < _KI[idx]:  # inside the layer's rectangle; the sign bit without a branch
        sign = 1.0 - 2.0 * np.float64(np.int64((u >> np.uint64(8)) & np.uint64(1)))
        return np.float64(np.int64(rabs)) * _WI[idx] * sign
    return _slow(seed, k)


@numba.njit(cache=True)
def _slow(seed, k):  # type: ignore[no-untyped-def]
    """The ziggurat on the outputs k, k + 1, … of the stream (numpy's random_standard_normal)."""
    while True:
        u = _draw(seed, k)
        k += np.uint64(1)
        idx = np.intp(u & np.uint64(0xFF))
        u >>= np.uint64(8)
        negative = (u & np.uint64(1)) != np.uint64(0)
        rabs = (u >> np.uint64(1)) & np.uint64(0x000FFFFFFFFFFFFF)
        x = np.float64(np.int64(rabs)) * _WI[idx]
        if negative:
            x = -x
        if rabs < _KI[idx]:
            return x  # inside the layer's rectangle
        if idx == 0:  # the tail beyond _R (Marsaglia 1964)
            while True:
                xx = -np.log1p(-_uniform(seed, k)) / _R
                yy = -np.log1p(-_uniform(seed, k + np.uint64(1)))
                k += np.uint64(2)
                if yy + yy > xx * xx:
                    return -(_R + xx) if negative else _R + xx
        elif _FI[idx] + _uniform(seed, k) * (_FI[idx - 1] - _FI[idx]) < np.exp(-0.5 * x * x):
            return x  # in the wedge under the density
        k += np.uint64(1)


@numba.njit(cache=True, nogil=True)
def finish_rows(image, sigma, seed, quantise, r0, r1):  # type: ignore[no-untyped-def]
    """Rows r0 … r1 − 1 of image (H, M) float32 in place: + σ·noise (as float32, as the previous renderer
    added numpy's), clip to [0, 255], round when ``quantise``."""
    m = image.shape[1]
    for r in range(r0, r1):
        for c in range(m):
            v = image[r, c]
            if sigma > 0.0:
                v += np.float32(sigma * _normal(seed, r * m + c))
            if v < 0.0:
                v = np.float32(0.0)
            elif v > 255.0:
                v = np.float32(255.0)
            image[r, c] = np.rint(v) if quantise else v


@numba.njit(cache=True, nogil=True)
def _finish(image, sigma, seed, quantise, part, parts):  # type: ignore[no-untyped-def]
    """:func:`finish_rows` over bands of :data:`BAND` rows (band b ≡ part mod parts)."""
    height = image.shape[0]
    for b in range(part, (height + BAND - 1) // BAND, parts):
        finish_rows(image, sigma, seed, quantise, b * BAND, min((b + 1) * BAND, height))


def finish(image: NDArray[np.float32], sigma: float, seed: int, quantise: bool) -> None:
    """Noise (σ grey levels, element n's from ``seed`` and n alone), clipping and rounding of a
    C-contiguous float32 image (H, W) or (H, W, 3), in place, on both cores."""
    if image.dtype != np.float32 or not image.flags.c_contiguous:
        raise ValueError("finish needs a C-contiguous float32 image")
    flat = image.reshape(image.shape[0], -1)
    run_parts(_finish, flat, float(sigma), np.uint64(seed), bool(quantise))


def standard_normal(seed: int, n: int) -> NDArray[np.float64]:
    """The first n standard normals :func:`finish` adds (element k's is the k-th), for the tests."""
    return _normals(np.uint64(seed), n)


@numba.njit(cache=True)
def _normals(seed, n):  # type: ignore[no-untyped-def]
    out = np.empty(n)
    for i in range(n):
        out[i] = _normal(seed, i)
    return out
