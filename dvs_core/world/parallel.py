"""The renderer's two-core split: part 0 of a numba kernel on the calling thread, part 1 on one helper.

Each kernel is compiled with ``nogil=True`` and takes ``(…, part, parts)``: it processes its share of
faces, or of image rows in bands of :data:`BAND` rows (band b goes to part b mod parts), so the parts
write disjoint memory and need no locks.

Why not numba's ``parallel=True`` / ``prange`` (measured here with numba 0.68, no TBB installed): the
default threading layer is GNU OpenMP, which aborts a process that forks after a parallel region
("fork() called from a process already using GNU OpenMP") — ``dvs sweep`` forks its process pool; the
workqueue layer aborts when two Python threads launch parallel kernels at once — the demonstrator renders
in its engine thread and in its scripted-run threads.  The helper thread waits on its queue without
spinning, so the ESM pass that follows the render in the closed loop gets both cores to itself (the
estimator splits its fused pass the same way, :mod:`dvs_core.estimation.solver`): the two take turns.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager

__all__ = ["BAND", "part_times", "run_parts"]

BAND = 8
"""Rows per band; bands go to the parts in turn, so both parts get a share of every image region."""


def _new_pool(name: str) -> ThreadPoolExecutor | None:
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return ThreadPoolExecutor(max_workers=1, thread_name_prefix=name) if cores >= 2 else None


_POOL = _new_pool("render")


def _reset_pool_in_child() -> None:
    global _POOL  # a forked child does not inherit the helper thread: give it its own
    _POOL = _new_pool("render")


os.register_at_fork(after_in_child=_reset_pool_in_child)


def run_parts(kernel: Callable[..., None], *args: object) -> None:
    """``kernel(*args, part, parts)`` for every part: two parts on two threads, or one on one core."""
    if _POOL is None:
        kernel(*args, 0, 1)
        return
    if _TIMES is not None:
        other_cpu = _POOL.submit(_thread_cpu, kernel, *args, 1, 2)
        mine = _thread_cpu(kernel, *args, 0, 2)
        _TIMES.append((kernel.__name__, mine, other_cpu.result()))
        return
    other = _POOL.submit(kernel, *args, 1, 2)
    kernel(*args, 0, 2)
    other.result()


_TIMES: list[tuple[str, float, float]] | None = None


def _thread_cpu(kernel: Callable[..., None], *args: object) -> float:
    t0 = time.thread_time()
    kernel(*args)
    return time.thread_time() - t0


@contextmanager
def part_times() -> Iterator[list[tuple[str, float, float]]]:
    """Record (kernel name, thread CPU seconds of part 0, of part 1) of every :func:`run_parts` call in
    the block.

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

