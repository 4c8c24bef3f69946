"""Two cores for the numba kernels: the calling thread and one helper thread share a call's parts.

The renderer (:mod:`dvs_core.world.parallel`) and the ESM pass (:mod:`dvs_core.estimation.solver`)
split their work into parts that write disjoint memory; :func:`share` runs them on the calling thread
and on one helper thread, which take the parts in turn from one counter.  A thread that loses its core
for a while — to a browser drawing the demonstrator's 3-D view, to another process — then does fewer
parts, and the call does not wait on it as it would with one fixed half per thread.  The results come
back in part order whichever thread ran a part, so a call's result does not depend on the scheduling.

The renderer and the estimator take turns in the closed loop, so one helper serves both; a call that
finds the helper busy (a scripted run beside the live one) does its parts itself.  The helper waits on
its queue without spinning.  Why not numba's ``parallel=True``: the default threading layer is GNU
OpenMP, which aborts a process that forks after a parallel region (``dvs sweep`` forks its process
pool), and the workqueue layer aborts when two Python threads launch parallel kernels at once (the
demonstrator's engine and its scripted runs).
"""

from __future__ import annotations

import itertools
import os
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

__all__ = ["share", "two_cores"]

T = TypeVar("T")


def _cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _new_pool() -> ThreadPoolExecutor | None:
    return ThreadPoolExecutor(max_workers=1, thread_name_prefix="dvs-part") if _cores() >= 2 else None


_POOL = _new_pool()


def _reset_pool_in_child() -> None:
    global _POOL  # a forked child does not inherit the helper thread: give it its own
    _POOL = _new_pool()


os.register_at_fork(after_in_child=_reset_pool_in_child)


def two_cores() -> bool:
    """Whether :func:`share` has a helper thread (this process may use two cores or more)."""
    return _POOL is not None


def share(task: Callable[[int, int], T], parts: int, cpu: list[tuple[float, float]] | None = None) -> list[T]:
    """``[task(part, parts) for part in range(parts)]``, the parts taken in turn by the calling thread
    and the helper thread; with ``cpu``, append the two threads' CPU seconds (calling, helper)."""
    out: list[T | None] = [None] * parts
    take = itertools.count()

    def drain() -> float:
        t0 = time.thread_time()
        while (part := next(take)) < parts:  # next() on a count is atomic under the GIL
            out[part] = task(part, parts)
        return time.thread_time() - t0

    other = _POOL.submit(drain) if _POOL is not None and parts > 1 else None
    mine = drain()
    helper = 0.0
    if other is not None and not other.cancel():  # cancelled: the helper never started, nothing to wait on
        helper = other.result()
    if cpu is not None:
        cpu.append((mine, helper))
    return out  # type: ignore[return-value]  # every part was run
