"""One fused numba pass per ESM iteration of (32): warp (29), interpolation, (30), residual, Jacobian, JᵀWJ.

For each selected template pixel p* the pass computes q = G p* + ρ*(p*) e, samples the current image and
its gradient bilinearly at p = (q₁/q₃, q₂/q₃), applies the photometric model (30), forms the residual of
(32) and the ESM Jacobian row J = ½(∇I* + S•∇I_w)·M (Benhimane & Malis) and accumulates JᵀWJ (upper
triangle only) and JᵀWr.  No per-pixel Jacobian is stored: rows are buffered in blocks of ``_BLOCK``
(float32, vectorised dot products within a block, float64 across blocks).

The Jacobian never forms M = (∂p/∂p*)⁻¹ ∂p/∂x explicitly.  With A = J'[∂q/∂u*, ∂q/∂v*],
J' = [[1, 0, −u], [0, 1, −v]] and ∇I_w = ∇I(p) A/q₃ (chain rule), one has for every parameter x_k
    J_k = g·J' ∂q/∂x_k,  g = ½(∇I* A⁻¹ + S•∇I(p)/q₃),
with ∂q/∂x_G = G A_k p* (A_k of :data:`~dvs_core.geometry.SL3_GENERATORS`, the columns A_k p* written
out), ∂q/∂e = ρ* I and ∂q/∂c = e bᵀ, b the ρ* basis at p*: the pass accumulates the system in the
basis coefficients c themselves (nb columns); the solver projects it on the tangent basis T of the unit
sphere of c (∂q/∂c_T = e bᵀT), which saves the per-pixel product bᵀT (a quarter of the pass).
"""

from __future__ import annotations

import numba
import numpy as np

from dvs_core.geometry import SL3_GENERATORS

__all__ = ["esm_pass"]



def _generator_columns(u: float, v: float) -> np.ndarray:
    """[A_1 p*, …, A_8 p*] (3, 8) for p* = (u, v, 1), as written out in :func:`esm_pass`."""
    return np.array(
        [
            [1.0, 0.0, v, 0.0, u, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, u, -v, -v, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, 0.0, 1.0, u, v],
        ]
    )


if not np.allclose(SL3_GENERATORS @ np.array([0.3, -0.7, 1.0]), _generator_columns(0.3, -0.7).T):
    raise RuntimeError("esm_pass writes out A_k p* for dvs_core.geometry.SL3_GENERATORS, which changed")

_BLOCK = 256


@numba.njit(cache=True, fastmath=True, nogil=True)
def _flush(JT, WJ, wr, n, H, b):  # type: ignore[no-untyped-def]  # pragma: no cover - jitted
    """H[i, j] += Σ_t WJ[i, t] JT[j, t] (upper triangle i ≤ j) and b[i] += Σ_t JT[i, t] wr[t], t < n."""
    P = JT.shape[0]
    for i in range(P):
        sb = np.float32(0.0)
        for t in range(n):
            sb += JT[i, t] * wr[t]
        b[i] += sb
        for j in range(i, P):
            s = np.float32(0.0)
            for t in range(n):
                s += WJ[i, t] * JT[j, t]
            H[i, j] += s


@numba.njit(cache=True, fastmath=True, nogil=True, inline="always")
def _bilinear(stack, iy, ix, k, w00, w01, w10, w11):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Bilinear sample of channel k of a (H, W, K) array in the cell with top-left (ix, iy)."""
    return (
        w00 * stack[iy, ix, k] + w01 * stack[iy, ix + 1, k]
        + w10 * stack[iy + 1, ix, k] + w11 * stack[iy + 1, ix + 1, k]
    )


@numba.njit(cache=True, fastmath=True, nogil=True)
def esm_pass(  # type: ignore[no-untyped-def]  # pragma: no cover - jitted
    stack, to_level, ox, oy, G, e, c, parallax, e_free, c_free, sign,
    pn, B, Bu, Bv, ref, gref, phi, mix, a, beta, n_phot, robust, sigma, system, n0, n1, r_out, w_out, vis,
):
    """One evaluation of (32) with its Gauss–Newton system at (G, e, c, h).

    stack (H, W, 3C) float32: current level [I_c, ∂I_c/∂u, ∂I_c/∂v] per channel (level pixels); level
    pixel = p_n·to_level + (ox, oy).  pn (N, 2), B/Bu/Bv (N, nb): ρ* basis values and derivatives;
    ref (C, N), gref (C, N, 2) float32: I* and ∇I* (normalised units); phi (N, ≥1+len(a)) surface basis.
    Photometric (30): pred_c = s(p*) Σ_j mix[c, j] I_j + β_c, s = 1 + Σ a_k φ_{k+1}; ``n_phot`` = 0 when
    h is fixed ("none"), else its parameters are [vec mix, a, β].  robust: 0 least squares, 1 Huber,
    2 Tukey (scale sigma).  Pixels n0 ≤ n < n1 only: their residuals go to r_out (C, N) float32, the
    current image sampled at the warp, I(w(p*)) before (30), to w_out (C, N) float32 (both NaN when not
    visible) and their visibility to vis (N,) (so that disjoint ranges can run on two threads).
    Returns (H, b, Σρ(r), visible count) of the range, with ``c_free`` over the parameters
    [x_G (8), e (3 if ``e_free``), c (nb), h] (c in basis coefficients, see the module docstring).
    Without ``system`` the pass stops at the residuals (a robust scale, a sample at the warp: a third
    of the time) and H, b stay zero.
    """
    Hh, Ww = stack.shape[0], stack.shape[1]
    C = ref.shape[0]
    nb = B.shape[1]
    ns = a.shape[0]
    Pg = 8 + (3 if e_free else 0) + (nb if c_free else 0)
    P = Pg + n_phot
    H = np.zeros((P, P))
    b = np.zeros(P)
    JT = np.zeros((P, _BLOCK), np.float32)
    WJ = JT if robust == 0 else np.zeros((P, _BLOCK), np.float32)
    wr = np.empty(_BLOCK, np.float32)
    smp = np.empty(3 * C)
    cost = 0.0
    n_vis = 0
    fill = 0
    for n in range(n0, n1):
        us = pn[n, 0]
        vs = pn[n, 1]
        rho = 0.0
        rho_u = 0.0
        rho_v = 0.0
        if parallax:
            for m in range(nb):
                rho += B[n, m] * c[m]
                rho_u += Bu[n, m] * c[m]
                rho_v += Bv[n, m] * c[m]
        q0 = G[0, 0] * us + G[0, 1] * vs + G[0, 2] + rho * e[0]
        q1 = G[1, 0] * us + G[1, 1] * vs + G[1, 2] + rho * e[1]
        q2 = G[2, 0] * us + G[2, 1] * vs + G[2, 2] + rho * e[2]
        iq = 1.0 / q2 if q2 * sign > 1e-12 else 0.0
        u = q0 * iq
        v = q1 * iq
        x = u * to_level + ox
        y = v * to_level + oy
        if not (iq != 0.0 and x >= 1.0 and x <= Ww - 2.0 and y >= 1.0 and y <= Hh - 2.0):
            for ch in range(C):
                r_out[ch, n] = np.nan
                w_out[ch, n] = np.nan
            vis[n] = False
            continue
        vis[n] = True
        n_vis += 1
        ix = int(x)
        iy = int(y)
        fx = x - ix
        fy = y - iy
        w00 = (1.0 - fx) * (1.0 - fy)
        w01 = fx * (1.0 - fy)
        w10 = (1.0 - fx) * fy
        w11 = fx * fy
        if not system:  # the residuals alone: no gradient samples, no Jacobian
            s = 1.0
            for k in range(ns):
                s += a[k] * phi[n, 1 + k]
            for ch in range(C):
                smp[ch] = _bilinear(stack, iy, ix, ch, w00, w01, w10, w11)
            for ch in range(C):
                mixed = 0.0
                for j in range(C):
                    mixed += mix[ch, j] * smp[j]
                r_out[ch, n] = s * mixed + beta[ch] - ref[ch, n]
                w_out[ch, n] = smp[ch]
            continue
        if C == 1:  # grey: the three samples written out (a constant trip count, ~10 % faster)
            smp[0] = _bilinear(stack, iy, ix, 0, w00, w01, w10, w11)
            smp[1] = _bilinear(stack, iy, ix, 1, w00, w01, w10, w11)
            smp[2] = _bilinear(stack, iy, ix, 2, w00, w01, w10, w11)
        else:
            for k in range(3 * C):
                smp[k] = _bilinear(stack, iy, ix, k, w00, w01, w10, w11)
        # A = J'[∂q/∂u*, ∂q/∂v*] and 1/det A
        qa2 = G[2, 0] + rho_u * e[2]
        qb2 = G[2, 1] + rho_v * e[2]
        a11 = G[0, 0] + rho_u * e[0] - u * qa2
        a21 = G[1, 0] + rho_u * e[1] - v * qa2
        a12 = G[0, 1] + rho_v * e[0] - u * qb2
        a22 = G[1, 1] + rho_v * e[1] - v * qb2
        idet = 1.0 / (a11 * a22 - a12 * a21)
        s = 1.0
        for k in range(ns):
            s += a[k] * phi[n, 1 + k]
        k_cur = 0.5 * s * to_level * iq
        for ch in range(C):
            mixed = 0.0
            mgu = 0.0
            mgv = 0.0
            for j in range(C):
                mixed += mix[ch, j] * smp[j]
                mgu += mix[ch, j] * smp[C + j]
                mgv += mix[ch, j] * smp[2 * C + j]
            r = s * mixed + beta[ch] - ref[ch, n]
            r_out[ch, n] = r
            w_out[ch, n] = smp[ch]
            # ESM gradient (normalised units) g = ½(∇I* A⁻¹ + S•∇I(p)/q₃); h = gJ'; J_k = h·∂q/∂x_k
            gu0 = gref[ch, n, 0]
            gv0 = gref[ch, n, 1]
            h0 = 0.5 * (gu0 * a22 - gv0 * a21) * idet + k_cur * mgu
            h1 = 0.5 * (gv0 * a11 - gu0 * a12) * idet + k_cur * mgv
            h2 = -(h0 * u + h1 * v)
            hg0 = h0 * G[0, 0] + h1 * G[1, 0] + h2 * G[2, 0]
            hg1 = h0 * G[0, 1] + h1 * G[1, 1] + h2 * G[2, 1]
            hg2 = h0 * G[0, 2] + h1 * G[1, 2] + h2 * G[2, 2]
            JT[0, fill] = hg0  # (hᵀG)·A_k p*, A_k p* as in _generator_columns
            JT[1, fill] = hg1
            JT[2, fill] = hg0 * vs
            JT[3, fill] = hg1 * us
            JT[4, fill] = hg0 * us - hg1 * vs
            JT[5, fill] = hg2 - hg1 * vs
            JT[6, fill] = hg2 * us
            JT[7, fill] = hg2 * vs
            k = 8
            if e_free:
                JT[8, fill] = rho * h0
                JT[9, fill] = rho * h1
                JT[10, fill] = rho * h2
                k = 11
            if c_free:
                he = h0 * e[0] + h1 * e[1] + h2 * e[2]
                for j in range(nb):
                    JT[k + j, fill] = he * B[n, j]
            if n_phot > 0:
                for j in range(C):
                    JT[Pg + ch * C + j, fill] = s * smp[j]
                for j in range(ns):
                    JT[Pg + C * C + j, fill] = phi[n, 1 + j] * mixed
                JT[Pg + C * C + ns + ch, fill] = 1.0
            # M-estimator weight and cost
            wgt = 1.0
            if robust == 0:
                cost += 0.5 * r * r
            else:
                ar = abs(r) / sigma
                if robust == 1:
                    if ar <= 1.345:
                        cost += 0.5 * r * r
                    else:
                        wgt = 1.345 / ar
                        cost += sigma * sigma * (1.345 * ar - 0.5 * 1.345 * 1.345)
                elif ar < 4.685:
                    t2 = 1.0 - (ar / 4.685) ** 2
                    wgt = t2 * t2
                    cost += sigma * sigma * 4.685**2 / 6.0 * (1.0 - t2 * t2 * t2)
                else:
                    wgt = 0.0
                    cost += sigma * sigma * 4.685**2 / 6.0
                for j in range(P):
                    WJ[j, fill] = JT[j, fill] * wgt
            wr[fill] = wgt * r
            fill += 1
            if fill == _BLOCK:
                _flush(JT, WJ, wr, fill, H, b)
                fill = 0
            if n_phot > 0:  # clear this row's photometric entries (other channels write other columns)
                for j in range(Pg, P):
                    JT[j, fill] = 0.0
    if fill > 0:
        _flush(JT, WJ, wr, fill, H, b)
    for i in range(P):
        for j in range(i):
            H[i, j] = H[j, i]
    return H, b, cost, n_vis
