"""Planar or parallax: the model choice of ``parallax="auto"`` by a penalised direct cost (BIC).

Both models are fitted by the direct cost (32).  On the finest level, over the pixels that both fits see
and both explain (residual within 4.685 σ + 0.5 px·|∇I*| under each, the self-check's inlier rule, σ =
1.4826·MAD of the parallax fit's residuals: without the gradient term, on a photograph with flat parts σ
sits near the quantisation floor and the textured pixels, where the parallax shows, drop out),
RSS_pl and RSS_par are the sums of squared residuals.  For Gaussian residuals the log-likelihood ratio
of the nested models is (n/2)·ln(RSS_pl / RSS_par), and Schwarz's criterion keeps the parallax model iff

    n_eff · ln(RSS_pl / RSS_par)  >  k · ln(n_eff),

with k = 3 + (n_b − 1) the parameters the parallax model adds: e, and the n_b coefficients of ρ* on the
unit sphere of the scale gauge.  Image residuals are not independent per pixel (interpolation, blur and
rendering correlate them over a few pixels), so n is replaced by the effective number of samples
n_eff = n / f, f = m·Var(block mean)/Var(r) ∈ [1, m] the variance inflation of the means of the
parallax fit's residuals over blocks of m = 8×8 pixels: f = 1 for white residuals, and the number of
pixels per independent sample when they are correlated over less than a block.  The threshold is
derived, not tuned: on a plane the parallax model only fits noise and the test keeps the plane; on a
curved surface the planar fit leaves the parallax in its residuals and the ratio grows with it.

The likelihood ratio compares the two models' least-squares minima over the same pixels.  With robust
weights the fits minimise a weighted cost instead, and the solver stops them where their steps get
short, not where their RSS over the common pixels is least: on planes, the RSS ratio of the robust fits
can then exceed 1 by far more than noise does, and the test chose the parallax model for planes.  So
with robust weights both fits are first refitted by least squares over the common pixels (from the
robust estimates, on the finest level), and the test reads their residuals there (ratios within
noise of 1 on those planes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dvs_core.estimation.check import inlier_mask, robust_scale, shift_slack
from dvs_core.estimation.template import Level

F32 = NDArray[np.float32]

__all__ = ["ModelChoice", "choose_parallax", "common_inliers"]

_BLOCK = 8


@dataclass(frozen=True)
class ModelChoice:
    parallax: bool
    statistic: float
    """n_eff · ln(RSS_pl / RSS_par)."""
    threshold: float
    """k · ln(n_eff)."""
    n_eff: float
    rss_ratio: float


def common_inliers(level: Level, r_planar: F32, r_parallax: F32) -> NDArray[np.bool_]:
    """The pixels (N,) both fits see and explain, by the rule of the module docstring (σ of the
    parallax fit's residuals (C, N))."""
    sigma = robust_scale(r_parallax)
    slack = shift_slack(level, 2.0**level.index)
    return inlier_mask(r_parallax, sigma, slack) & inlier_mask(r_planar, sigma, slack)


def choose_parallax(
    level: Level, r_planar: F32, r_parallax: F32, extra_params: int, both: NDArray[np.bool_] | None = None
) -> ModelChoice:
    """Schwarz's test of the module docstring on the finest-level residuals (C, N) of both fits, over the
    pixels ``both`` (default :func:`common_inliers`)."""
    if both is None:
        both = common_inliers(level, r_planar, r_parallax)
    n = int(both.sum()) * r_parallax.shape[0]
    if n < 10 * extra_params:
        return ModelChoice(False, float("nan"), float("nan"), float("nan"), float("nan"))
    rss_pl = float(np.sum(r_planar[:, both].astype(np.float64) ** 2))
    rss_par = float(np.sum(r_parallax[:, both].astype(np.float64) ** 2))
    n_eff = n / _inflation(level, r_parallax, both)
    ratio = rss_pl / max(rss_par, 1e-12)
    stat = n_eff * float(np.log(ratio))
    thr = extra_params * float(np.log(n_eff))
    return ModelChoice(bool(stat > thr), stat, thr, n_eff, ratio)


def _inflation(level: Level, r: F32, use: NDArray[np.bool_]) -> float:
    """f = m·Var(block mean)/Var(r) over the full 8×8 blocks of the level's box, clipped to [1, m]."""
    _, _, bw, _ = level.box
    rows, cols = np.divmod(level.sel, bw)
    nbx = -(-bw // _BLOCK)
    block = ((rows // _BLOCK) * nbx + cols // _BLOCK)[use]
    m = _BLOCK * _BLOCK
    fs = []
    for ch in r[:, use].astype(np.float64):
        ch = ch - ch.mean()
        count = np.bincount(block)
        sums = np.bincount(block, weights=ch)
        full = count >= 0.75 * m
        if full.sum() < 8:
            return 1.0
        means = sums[full] / count[full]
        var = float(np.mean(ch**2))
        fs.append(float(np.mean(count[full])) * float(np.var(means)) / max(var, 1e-12))
    return float(np.clip(np.mean(fs), 1.0, m))
