"""Numba kernel for the Gauss–Newton normal equations of (32) with the ESM Jacobian.

Fusing J = [g·M, J_h] with the accumulation of JᵀWJ and JᵀWr avoids forming J and keeps the work on
one thread (multi-threaded BLAS on a busy 2-core machine was 5–10× slower for these tall products).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["normal_equations"]


@numba.njit(cache=True, fastmath=True, nogil=True)
def normal_equations(g, M, Jp, r, w, vis):  # type: ignore[no-untyped-def]  # pragma: no cover - jitted
    """H = Σ wJᵀJ and b = Σ wJᵀr over visible pixels and all channels.

    g (C, N, 2): ESM mean gradient ½(∇I* + S•∇I_w); M (N, 2, Pg): warp derivatives pulled back to the
    reference; Jp (C, N, Pp): photometric derivatives; r, w (C, N): residuals and weights; vis (N,).
    """
    C, N = r.shape
    Pg = M.shape[2]
    Pp = Jp.shape[2]
    P = Pg + Pp
    H = np.zeros((P, P))
    b = np.zeros(P)
    row = np.empty(P)
    for n in range(N):
        if not vis[n]:
            continue
        for c in range(C):
            gx = g[c, n, 0]
            gy = g[c, n, 1]
            for k in range(Pg):
                row[k] = gx * M[n, 0, k] + gy * M[n, 1, k]
            for k in range(Pp):
                row[Pg + k] = Jp[c, n, k]
            wi = w[c, n]
            ri = r[c, n]
            for i in range(P):
                a = row[i] * wi
                b[i] += a * ri
                for j in range(i, P):
                    H[i, j] += a * row[j]
    for i in range(P):
        for j in range(i):
            H[i, j] = H[j, i]
    return H, b

