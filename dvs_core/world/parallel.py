"""The renderer's kernels on two cores (:func:`dvs_core.parallel.share`).

Each kernel is compiled with ``nogil=True`` and takes ``(…, part, parts)``: it processes its share of
faces, or of image rows in bands of :data:`BAND` rows (band b goes to part b mod parts), so the parts
write disjoint memory, need no locks, and give the same image however they are split.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from dvs_core.parallel import share, two_cores

__all__ = ["BAND", "PARTS", "part_times", "run_parts"]

BAND = 8
"""Rows per band; bands go to the parts in turn, so every part gets a share of every image region."""

PARTS = 8
"""Parts per kernel call, taken in turn by the two threads: enough that one thread losing its core for
a while does not hold up the frame, few enough that a part's fixed cost (its scratch rows, taking it from
the counter) stays small; 4, 16 and 30 gave the same frame time (the scan visits only its bands' faces)."""


def run_parts(kernel: Callable[..., None], *args: object) -> None:
    """``kernel(*args, part, PARTS)`` for every part on two threads; ``kernel(*args, 0, 1)`` on one core."""
    if not two_cores():
        t0 = time.thread_time()
        kernel(*args, 0, 1)
        if _TIMES is not None:
            _TIMES.append((kernel.__name__, time.thread_time() - t0, 0.0))
        return
    cpu: list[tuple[float, float]] | None = [] if _TIMES is not None else None
    share(lambda part, parts: kernel(*args, part, parts), PARTS, cpu)
    if _TIMES is not None and cpu:
        _TIMES.append((kernel.__name__, *cpu[0]))


_TIMES: list[tuple[str, float, float]] | None = None


@contextmanager
def part_times() -> Iterator[list[tuple[str, float, float]]]:
    """Record (kernel name, thread CPU seconds of the calling thread, of the helper thread: 0 on one
    core) of every :func:`run_parts` call in the block.

    For benchmarks on a shared machine: with the main thread's own CPU time they give the critical path
    of a frame on two idle cores.  One recording at a time, from one thread.
    """
    global _TIMES
    times: list[tuple[str, float, float]] = []
    _TIMES = times
    try:
        yield times
    finally:
        _TIMES = None
