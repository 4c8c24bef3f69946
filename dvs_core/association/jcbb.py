"""Joint Compatibility Branch and Bound (Neira & Tardós 2001) with the SMD or the matching likelihood.

Depth-first search over the observations; observation i is paired with one of its individually
compatible, not yet used predictions, or left unpaired (the "star" branch).  Every node passes the
JOINT chi² test: the stacked innovation of all its pairings, with the joint covariance including the
cross-covariances of the predictions, has d² < chi2.ppf(gate, k·n).  The search maximises the number n
of pairings and breaks ties by the best joint metric (minimum joint d², or maximum joint log ML as
Blanco et al. 2012 advocate).

The joint test is incremental: a node keeps W = L⁻¹ (L the Cholesky factor of its joint covariance S)
and the whitened innovation y = W ν.  Adding the pairing (i, j) with cross-covariance block C and
diagonal block D = P_jj + R:

    A = W C,  L22 L22ᵀ = D − Aᵀ A,  y₂ = L22⁻¹ (ν_ij − Aᵀ y),
    d²  ← d² + |y₂|²,   ln det S ← ln det S + 2 Σ ln diag L22,
    W   ← [[W, 0], [−L22⁻¹ Aᵀ W, L22⁻¹]].

Bounds: a node with n pairings at observation i can reach at most n + (number of later observations
with a compatible prediction) pairings; it is pruned when that is below the best count found, and
when it only equals it and its metric cannot beat the best one: the joint d² never decreases along a
branch, and each further pairing adds to the log ML at most −½(k ln 2π + ln det S_cond), where the
conditional covariance S_cond ⪰ R (⪰ S_jj exactly for independent predictions).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dvs_core.association.compatibility import LOG_2PI, IndividualCompatibility, Metric, chi2_threshold
from dvs_core.association.predictions import F64, Predictions

__all__ = ["JCBBResult", "jcbb"]


@dataclass(frozen=True)
class _Node:
    """A hypothesis: its pairings (observation → prediction), used predictions and joint-test state."""

    pairs: tuple[tuple[int, int], ...]
    rows: NDArray[np.int_]  # rows of P of the paired predictions, in pairing order
    W: F64  # inverse Cholesky factor of the joint innovation covariance
    y: F64  # whitened joint innovation
    d2: float
    log_det: float

    def cost(self, metric: Metric, k: int) -> float:
        """Joint cost to minimise: d², or −log ML = ½ (d² + n·k ln 2π + ln det S)."""
        if metric == "smd":
            return self.d2
        return 0.5 * (self.d2 + len(self.pairs) * k * LOG_2PI + self.log_det)


@dataclass(frozen=True)
class JCBBResult:
    pairing: NDArray[np.int_]
    d2: float
    log_ml: float
    nodes: int


class _Search:
    def __init__(self, ic: IndividualCompatibility, preds: Predictions, metric: Metric, gate: float) -> None:
        assert preds.R is not None
        self.nu, self.P, self.R, self.k, self.metric = ic.nu, preds.P, preds.R, preds.k, metric
        N = ic.compatible.shape[0]
        score = ic.score(metric)
        self.candidates = [
            [int(j) for j in sorted(np.flatnonzero(ic.compatible[i]), key=lambda j, i=i: score[i, j])]
            for i in range(N)
        ]
        has = np.array([bool(c) for c in self.candidates], dtype=int)
        self.remaining = np.append(np.cumsum(has[::-1])[::-1], 0)  # observations ≥ i with a candidate
        self.threshold = [np.inf] + [chi2_threshold(gate, self.k * n) for n in range(1, N + 1)]
        self.ml_bound = self._ml_bounds(preds, has) if metric == "ml" else np.zeros(N + 1)
        self.used = np.zeros(preds.M, dtype=bool)
        self.best: _Node | None = None
        self.best_cost = np.inf
        self.nodes = 0

    def _ml_bounds(self, preds: Predictions, has: NDArray[np.int_]) -> F64:
        """Suffix sums over observations of the largest log-ML increment one more pairing can add."""
        k = self.k
        if preds.independent:
            log_det = np.linalg.slogdet(preds.S)[1]
        else:
            sign, ld = np.linalg.slogdet(self.R)
            log_det = np.full(preds.M, ld if sign > 0 else -np.inf)
        gain = -0.5 * (k * LOG_2PI + log_det)
        per_obs = np.array([max((gain[j] for j in c), default=0.0) for c in self.candidates])
        per_obs = np.where(has > 0, per_obs, 0.0)
        return np.append(np.cumsum(per_obs[::-1])[::-1], 0.0)

    def extend(self, node: _Node, i: int, j: int) -> _Node | None:
        """The child hypothesis with the pairing (i, j), or None if it fails the joint chi² test."""
        k = self.k
        cols = slice(j * k, (j + 1) * k)
        A = node.W @ self.P[node.rows, cols]
        schur = self.P[cols, cols] + self.R - A.T @ A
        try:
            L22 = np.linalg.cholesky(schur)
        except np.linalg.LinAlgError as exc:
            raise ValueError("cov: joint innovation covariance is not positive definite") from exc
        L22_inv = np.linalg.inv(L22)
        y2 = L22_inv @ (self.nu[i, j] - A.T @ node.y)
        d2 = node.d2 + float(y2 @ y2)
        n = len(node.pairs) + 1
        if not d2 < self.threshold[n]:
            return None
        m = node.y.size
        W = np.zeros((m + k, m + k))
        W[:m, :m] = node.W
        W[m:, :m] = -L22_inv @ A.T @ node.W
        W[m:, m:] = L22_inv
        return _Node(
            pairs=(*node.pairs, (i, j)),
            rows=np.concatenate([node.rows, np.arange(j * k, (j + 1) * k)]),
            W=W,
            y=np.concatenate([node.y, y2]),
            d2=d2,
            log_det=node.log_det + 2.0 * float(np.log(np.diag(L22)).sum()),
        )

    def run(self, node: _Node, i: int) -> None:
        n = len(node.pairs)
        reachable = n + int(self.remaining[i])
        best_n = -1 if self.best is None else len(self.best.pairs)
        cost = node.cost(self.metric, self.k)
        if reachable < best_n or (reachable == best_n and cost - self.ml_bound[i] >= self.best_cost):
            return
        self.nodes += 1
        if i == len(self.candidates):  # a leaf within the bounds beats the best hypothesis so far
            self.best, self.best_cost = node, cost
            return
        for j in self.candidates[i]:
            if self.used[j]:
                continue
            child = self.extend(node, i, j)
            if child is not None:
                self.used[j] = True
                self.run(child, i + 1)
                self.used[j] = False
        self.run(node, i + 1)


def jcbb(ic: IndividualCompatibility, preds: Predictions, *, metric: Metric, gate: float) -> JCBBResult:
    """Run JCBB on precomputed individual compatibility ``ic``; returns the best pairing vector
    (−1 = new), its joint d² and log ML, and the number of search nodes visited (not pruned)."""
    search = _Search(ic, preds, metric, gate)
    root = _Node(
        pairs=(), rows=np.zeros(0, dtype=int), W=np.zeros((0, 0)), y=np.zeros(0), d2=0.0, log_det=0.0
    )
    search.run(root, 0)
    best = search.best
    assert best is not None  # the all-unpaired leaf is always reachable
    pairing = np.full(ic.compatible.shape[0], -1, dtype=int)
    for i, j in best.pairs:
        pairing[i] = j
    log_ml = -best.cost("ml", preds.k) if best.pairs else 0.0
    return JCBBResult(pairing=pairing, d2=best.d2, log_ml=log_ml, nodes=search.nodes)
