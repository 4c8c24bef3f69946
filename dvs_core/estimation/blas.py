"""One BLAS thread for the process: the fused ESM pass (:mod:`dvs_core.estimation.solver`) needs the
second core of a 2-core machine for itself.

OpenBLAS's worker threads busy-wait for a while after every threaded call (a matrix-vector product over
the template, the template set-up), and the kernel then leaves the ESM helper thread on the busy core:
the two halves of the pass run one after the other.  Measured on the 2-core machine (46 656 px ×
19 parameters, 300 passes): 1.73 ms median and 3.34 ms at the 90th percentile with 2 OpenBLAS threads,
1.73 and 1.78 ms with one; in the registration bench the plane pair took 79.5 ms instead of 10.7 ms.
The estimator's own linear algebra is on matrices of at most a few hundred rows, where the extra BLAS
thread gains nothing.
"""

from __future__ import annotations

from functools import cache

__all__ = ["limit_blas_threads"]


@cache
def limit_blas_threads() -> None:
    """Limit every loaded BLAS (numpy's and scipy's OpenBLAS) to one thread, once per process.

    Undo with ``threadpoolctl.threadpool_limits(None, "blas")`` when the process needs threaded BLAS.
    """
    import scipy.linalg  # noqa: F401  (loads scipy's own OpenBLAS so that the limit covers it too)
    from threadpoolctl import threadpool_limits

    threadpool_limits(1, user_api="blas")
