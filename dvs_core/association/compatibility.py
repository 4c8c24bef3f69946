"""Individual and joint compatibility, and the two pairing metrics (Blanco et al. 2012).

Metrics of a set of pairings with stacked innovation ν and covariance S:

* squared Mahalanobis distance (SMD)  d² = νᵀ S⁻¹ ν;
* matching likelihood (ML), the observation likelihood that follows the paper's (1):
  N(ν; 0, S) = exp(−d²/2) / sqrt(det(2π S)), kept in logs as
  log ML = −½ (d² + n·k ln 2π + ln det S)  (docs/design.md §5).

The SMD ignores the normalisation factor, hence favours predictions with a large covariance; the ML is
the density of the observations given the association, the quantity the optimal association maximises
(the paper's (1)).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from dvs_core.association.predictions import F64, Predictions

Metric = Literal["smd", "ml"]
LOG_2PI = float(np.log(2.0 * np.pi))

__all__ = ["IndividualCompatibility", "Metric", "chi2_threshold", "individual_compatibility", "joint_metrics"]


@lru_cache(maxsize=4096)
def chi2_threshold(gate: float, dof: int) -> float:
    """Gate on d²: the ``gate`` quantile of the chi² distribution with ``dof`` degrees of freedom."""
    if not 0.0 < gate < 1.0:
        raise ValueError(f"gate must be a probability in (0, 1), got {gate}")
    # imported on first use: scipy.stats takes longer to import than the rest of the library, and
    # only the feature-based estimator gates (every process a run or a server starts imports this)
    from scipy.stats import chi2

    return float(chi2.ppf(gate, dof))


@dataclass(frozen=True)
class IndividualCompatibility:
    """All (observation i, prediction j) pairs at once.

    ``d2`` and ``log_ml`` are (N, M); ``compatible`` (N, M) is the individual-compatibility gate;
    ``nu`` (N, M, k) the (wrapped) innovations.
    """

    nu: F64
    d2: F64
    log_ml: F64
    compatible: NDArray[np.bool_]

    def score(self, metric: Metric) -> F64:
        """Pair cost to minimise under ``metric``: d² for SMD, −log ML for ML."""
        return self.d2 if metric == "smd" else -self.log_ml


def individual_compatibility(
    z: F64, preds: Predictions, *, gate: float = 0.99, gate_on_ml: bool = False, log_ml_gate: float = 0.0
) -> IndividualCompatibility:
    """Individual compatibility (IC) of every pair: d²_ij < chi2.ppf(gate, k), vectorised.

    With ``gate_on_ml`` a pair must also have log ML_ij > ``log_ml_gate`` (MRPT's ML compatibility
    test, whose default threshold is 0).
    """
    S = preds.S
    L = np.linalg.cholesky(S)  # (M, k, k); PD checked by Predictions
    nu = preds.innovations(z)  # (N, M, k)
    # Whitened innovations w = L_j⁻¹ ν_ij, solved per prediction for all observations at once.
    w = np.linalg.solve(L[None, :, :, :], nu[..., None])[..., 0]
    d2 = np.einsum("nmk,nmk->nm", w, w)
    log_det = 2.0 * np.log(np.diagonal(L, axis1=1, axis2=2)).sum(axis=1)
    log_ml = -0.5 * (d2 + preds.k * LOG_2PI + log_det[None, :])
    compatible = d2 < chi2_threshold(gate, preds.k)
    if gate_on_ml:
        compatible &= log_ml > log_ml_gate
    return IndividualCompatibility(nu=nu, d2=d2, log_ml=log_ml, compatible=compatible)


def joint_metrics(z: F64, preds: Predictions, pairing: NDArray[np.int_]) -> tuple[float, float]:
    """Joint (d², log ML) of a pairing vector (−1 = unpaired), with the full joint covariance.

    Uses one Cholesky factorisation of the joint S, including the cross-covariances between paired
    predictions.  The empty pairing has d² = 0 and log ML = 0.
    """
    obs = np.flatnonzero(pairing >= 0)
    if obs.size == 0:
        return 0.0, 0.0
    js = pairing[obs]
    nu = preds.innovations(z[obs])[np.arange(obs.size), js].ravel()
    try:
        L = np.linalg.cholesky(preds.joint_cov(js))
    except np.linalg.LinAlgError as exc:
        raise ValueError("cov: joint innovation covariance is not positive definite") from exc
    w = np.linalg.solve(L, nu)
    d2 = float(w @ w)
    log_det = 2.0 * float(np.log(np.diag(L)).sum())
    return d2, -0.5 * (d2 + nu.size * LOG_2PI + log_det)
