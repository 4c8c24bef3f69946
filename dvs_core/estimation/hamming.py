"""The two nearest binary descriptors (Hamming distance) of each query: ORB's ratio-test matching.

OpenCV's brute-force matcher (``cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(..., k=2)``) counts the bits of
the 256-bit ORB descriptors byte by byte: 20 ms for the Fig. 2 start pair's 1 813 × 2 000 descriptors,
the largest single cost of ``initialise``.  This kernel XORs them as four 64-bit words and counts each
with the CPU's population count, on the two cores (:func:`dvs_core.parallel.share`): 5 ms of CPU.

The ratio test reads the nearest descriptor only when its distance is below ``ratio`` times the second
(Lowe's test): then the nearest is unique and the result does not depend on how ties are broken, so the
matches are those of OpenCV's matcher (same query order, same train index, same distances).
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from dvs_core.parallel import share

__all__ = ["ratio_matches"]

I64 = NDArray[np.int64]
_PARTS = 8
"""Query ranges shared by the two threads (:func:`dvs_core.parallel.share`)."""


def ratio_matches(query: NDArray[np.uint8], train: NDArray[np.uint8], ratio: float) -> tuple[I64, I64]:
    """(query indices, train indices) of the queries whose nearest train descriptor (Hamming distance
    over rows of bytes) is nearer than ``ratio`` times the second nearest, in query order; ``train``
    needs at least two rows."""
    if query.ndim != 2 or train.ndim != 2 or query.shape[1] != train.shape[1] or query.shape[1] % 8:
        raise ValueError("descriptors must be rows of the same number of bytes, a multiple of 8")
    if len(train) < 2:
        raise ValueError("the ratio test needs at least two train descriptors")
    q = np.ascontiguousarray(query).view(np.uint64)
    t = np.ascontiguousarray(train).view(np.uint64)
    n = len(q)
    nearest = np.empty(n, np.int64)
    first = np.empty(n, np.int64)
    second = np.empty(n, np.int64)
    parts = max(1, min(_PARTS, n // 64))
    share(lambda k, m: _two_nearest(q, t, n * k // m, n * (k + 1) // m, nearest, first, second), parts)
    keep = first < ratio * second
    return np.flatnonzero(keep), nearest[keep]


@numba.njit(cache=True, nogil=True, inline="always")
def _popcount(x):  # type: ignore[no-untyped-def]  # pragma: no cover - jitted
    """Set bits of a 64-bit word by the SWAR sum, which LLVM compiles to the CPU's POPCNT instruction
    (a numba intrinsic calling LLVM's ctpop directly keeps the kernel out of numba's cache: 0.4 s of
    compiling at each process's first ``initialise``)."""
    x = x - ((x >> np.uint64(1)) & np.uint64(0x5555555555555555))
    x = (x & np.uint64(0x3333333333333333)) + ((x >> np.uint64(2)) & np.uint64(0x3333333333333333))
    x = (x + (x >> np.uint64(4))) & np.uint64(0x0F0F0F0F0F0F0F0F)
    return (x * np.uint64(0x0101010101010101)) >> np.uint64(56)


@numba.njit(cache=True, nogil=True)
def _two_nearest(q, t, lo, hi, nearest, first, second):  # type: ignore[no-untyped-def]  # pragma: no cover
    """For the queries lo … hi − 1: the nearest train row and the two smallest distances."""
    words = q.shape[1]
    for i in range(lo, hi):
        d1 = 1 << 30
        d2 = 1 << 30
        j1 = -1
        for j in range(t.shape[0]):
            d = 0
            for w in range(words):
                d += _popcount(q[i, w] ^ t[j, w])
            if d < d1:
                d2 = d1
                d1 = d
                j1 = j
            elif d < d2:
                d2 = d
        nearest[i] = j1
        first[i] = d1
        second[i] = d2
