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
    Jᵀ is formed column-contiguous so that the P(P+1)/2 dot products vectorise.
    """
    C, N = r.shape
    Pg = M.shape[2]
    Pp = Jp.shape[2]
    P = Pg + Pp
    R = 0
    for n in range(N):
        if vis[n]:
            R += C
    JT = np.empty((P, R), np.float32)
    WJ = np.empty((P, R), np.float32)
    wr = np.empty(R)
    row = 0
    for n in range(N):
        if not vis[n]:
            continue
        for c in range(C):
            gx = g[c, n, 0]
            gy = g[c, n, 1]
            wi = w[c, n]
            for k in range(Pg):
                a = gx * M[n, 0, k] + gy * M[n, 1, k]
                JT[k, row] = a
                WJ[k, row] = a * wi
            for k in range(Pp):
                a = Jp[c, n, k]
                JT[Pg + k, row] = a
                WJ[Pg + k, row] = a * wi
            wr[row] = wi * r[c, n]
            row += 1
    H = np.zeros((P, P))
    b = np.zeros(P)
    for i in range(P):
        acc = 0.0
        for t in range(R):
            acc += JT[i, t] * wr[t]
        b[i] = acc
        for j in range(i, P):
            s = 0.0
            for t0 in range(0, R, 512):  # float32 SIMD within blocks, float64 across blocks
                s32 = np.float32(0.0)
                for t in range(t0, min(t0 + 512, R)):
                    s32 += WJ[i, t] * JT[j, t]
                s += s32
            H[i, j] = s
            H[j, i] = s
    return H, b


@numba.njit(cache=True, fastmath=True, nogil=True)
def warp_jacobian_kernel(G, e, Ap, p, B, Bu, Bv, c, T, e_free, c_free):  # type: ignore[no-untyped-def]  # pragma: no cover
    """M = (∂p/∂p*)⁻¹ ∂p/∂x per pixel for the warp (29), (N, 2, P) float32 (see warp.warp_jacobian).

    Columns: G A_k p* (k = 1..8), then ρ* I (e, if free), then e bᵀT (tangent c, if free); each is
    projected with J' = [[1, 0, −u], [0, 1, −v]] and multiplied by the inverse of J'[∂q/∂u*, ∂q/∂v*].
    """
    N = p.shape[0]
    nb = B.shape[1]
    nt = T.shape[1]
    P = 8 + (3 if e_free else 0) + (nt if c_free else 0)
    M = np.empty((N, 2, P), np.float32)
    dq = np.empty(3)
    bt = np.empty(nt)
    for n in range(N):
        u = p[n, 0]
        v = p[n, 1]
        rho = 0.0
        rho_u = 0.0
        rho_v = 0.0
        for m in range(nb):
            rho += B[n, m] * c[m]
            rho_u += Bu[n, m] * c[m]
            rho_v += Bv[n, m] * c[m]
        if c_free:
            for j in range(nt):
                acc = 0.0
                for m in range(nb):
                    acc += B[n, m] * T[m, j]
                bt[j] = acc
        qa0 = G[0, 0] + rho_u * e[0]
        qa1 = G[1, 0] + rho_u * e[1]
        qa2 = G[2, 0] + rho_u * e[2]
        qb0 = G[0, 1] + rho_v * e[0]
        qb1 = G[1, 1] + rho_v * e[1]
        qb2 = G[2, 1] + rho_v * e[2]
        a11 = qa0 - u * qa2
        a21 = qa1 - v * qa2
        a12 = qb0 - u * qb2
        a22 = qb1 - v * qb2
        inv = 1.0 / (a11 * a22 - a12 * a21)
        for k in range(P):
            if k < 8:
                for i in range(3):
                    dq[i] = G[i, 0] * Ap[n, 0, k] + G[i, 1] * Ap[n, 1, k] + G[i, 2] * Ap[n, 2, k]
            elif e_free and k < 11:
                for i in range(3):
                    dq[i] = rho if i == k - 8 else 0.0
            else:
                col = k - (11 if e_free else 8)
                for i in range(3):
                    dq[i] = e[i] * bt[col]
            m1 = dq[0] - u * dq[2]
            m2 = dq[1] - v * dq[2]
            M[n, 0, k] = inv * (a22 * m1 - a12 * m2)
            M[n, 1, k] = inv * (a11 * m2 - a21 * m1)
    return M


@numba.njit(cache=True, fastmath=True, nogil=True)
def warp_maps(G, e, pn, B, c, parallax, to_level, ox, oy, sign):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Warp (29) of the patch pixels p_n (N, 2) to level-pixel maps for ``cv2.remap``.

    q = G p* + ρ*(p*) e with ρ* = B c when ``parallax``; p = (q₁/q₃, q₂/q₃)·to_level + origin.
    Returns float32 maps (N,), the warped normalised positions (N, 2) and a validity flag (q₃ of the
    expected ``sign``, i.e. in front of the camera).
    """
    N = pn.shape[0]
    nb = B.shape[1]
    mx = np.empty(N, np.float32)
    my = np.empty(N, np.float32)
    pw = np.empty((N, 2))
    ok = np.empty(N, np.bool_)
    for n in range(N):
        u = pn[n, 0]
        v = pn[n, 1]
        q0 = G[0, 0] * u + G[0, 1] * v + G[0, 2]
        q1 = G[1, 0] * u + G[1, 1] * v + G[1, 2]
        q2 = G[2, 0] * u + G[2, 1] * v + G[2, 2]
        if parallax:
            rho = 0.0
            for k in range(nb):
                rho += B[n, k] * c[k]
            q0 += rho * e[0]
            q1 += rho * e[1]
            q2 += rho * e[2]
        if q2 * sign > 1e-12:
            a = q0 / q2
            b = q1 / q2
            pw[n, 0] = a
            pw[n, 1] = b
            mx[n] = a * to_level + ox
            my[n] = b * to_level + oy
            ok[n] = True
        else:
            pw[n, 0] = np.nan
            pw[n, 1] = np.nan
            mx[n] = -1e4
            my[n] = -1e4
            ok[n] = False
    return mx, my, pw, ok
