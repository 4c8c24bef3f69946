"""Joint Compatibility Branch and Bound (Neira & Tardós 2001) with the SMD or the matching likelihood.

Depth-first search over the observations; observation i is paired with one of its individually
compatible, not yet used predictions (best individual score first), or left unpaired (the "star"
branch).  Observations with no individually compatible prediction are left unpaired before the search
starts; the others are searched most constrained first: in increasing number of individually
compatible predictions, ties in the given order (the search order).  The unambiguous pairings then
fix the common error early and the joint test prunes the ambiguous ones.  Every node passes the JOINT
chi² test: the stacked innovation of all its pairings, with the joint covariance including the
cross-covariances of the predictions, has d² < chi2.ppf(gate, k·n).

What is optimal — the prefix joint test.  A hypothesis is reached only if each of its prefixes in the
search order (the pairings of the first d searched observations, for every d after a paired one)
passes the joint test with its own degrees of freedom, since each of them is a node on its path.
Among those hypotheses the search returns one with the maximum number n of pairings, ties broken by
the best joint metric (minimum joint d², or maximum joint log ML as Blanco et al. 2012 advocate) —
Neira & Tardós' criterion.
A hypothesis whose full set passes the test but one of whose prefixes fails (the threshold per degree
of freedom falls as n grows) is not considered, so the optimum can depend on the search order.

Budget: ``max_nodes`` bounds the nodes visited (the search is exponential in the number of
ambiguous observations).  When it is reached the search stops and returns the best hypothesis found
so far — the best complete one, or the pairings of the current path if they are better — flagged by
``budget_hit``; it passes the joint test but is not proven optimal.  The first descent reaches a
complete hypothesis after at most one node per observation with a candidate.

The joint test is incremental: a node keeps W = L⁻¹ (L the Cholesky factor of its joint covariance S)
and the whitened innovation y = W ν; being depth-first, the search stores them once for the current
path (a node at depth n owns block row n; y is kept as the last column next to W).  Adding the
pairing (i, j) with cross-covariance block C and diagonal block D = P_jj + R:

    A = W C,  L22 L22ᵀ = D − Aᵀ A,  y₂ = L22⁻¹ (ν_ij − Aᵀ y),
    d²  ← d² + |y₂|²,   ln det S ← ln det S + 2 Σ ln diag L22,
    W   ← [[W, 0], [−L22⁻¹ Aᵀ W, L22⁻¹]].

Bounds: a node with n pairings at observation i can reach at most n + (number of later observations)
pairings; it is pruned when that is below the best count found, and when it only equals it and its
metric cannot beat the best one: the joint d² never decreases along a branch, and each further
pairing (i, j) adds to the log ML at most −½(k ln 2π + ln det S_j|rest), with S_j|rest = ((Σ⁻¹)_jj)⁻¹
the covariance of ν_j conditioned on the innovations of all other candidate predictions (Σ their joint
covariance): conditioning on more variables never increases a Gaussian covariance, so this is below
the conditional covariance given any node's pairings.

The search is iterative (an explicit stack), so its depth is not limited by Python's recursion limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dvs_core.association.compatibility import LOG_2PI, IndividualCompatibility, Metric, chi2_threshold
from dvs_core.association.predictions import F64, Predictions

__all__ = ["JCBBResult", "jcbb", "search_order"]


@dataclass(frozen=True)
class JCBBResult:
    """Best pairing vector (−1 = unpaired), its joint d² and log ML, the nodes visited, and whether the
    node budget stopped the search (then the pairing is the best found so far, not proven optimal)."""

    pairing: NDArray[np.int_]
    d2: float
    log_ml: float
    nodes: int
    budget_hit: bool


def _inv_cholesky(S: F64) -> tuple[F64, float]:
    """L⁻¹ and ln det S for a small SPD matrix S = L Lᵀ (k×k, k = observation size).

    Plain-Python Cholesky: for k of 1 to 3 numpy's per-call overhead would dominate the search.
    """
    A = S.tolist()
    k = len(A)
    L = [[0.0] * k for _ in range(k)]
    Li = [[0.0] * k for _ in range(k)]
    log_det = 0.0
    for i in range(k):
        Ai, Lrow = A[i], L[i]
        for j in range(i + 1):
            s, Lj = Ai[j], L[j]
            for m in range(j):
                s -= Lrow[m] * Lj[m]
            if j < i:
                Lrow[j] = s / Lj[j]
            elif s > 0.0:
                Lrow[i] = math.sqrt(s)
                log_det += 2.0 * math.log(Lrow[i])
            else:
                raise ValueError("cov: joint innovation covariance is not positive definite")
        Li[i][i] = 1.0 / Lrow[i]
        for j in range(i):  # forward substitution for row i of L⁻¹
            s = 0.0
            for m in range(j, i):
                s -= Lrow[m] * Li[m][j]
            Li[i][j] = s / Lrow[i]
    return np.array(Li), log_det


class _Search:
    """The search over the observations that have a candidate (``obs``, in the search order)."""

    def __init__(self, ic: IndividualCompatibility, preds: Predictions, metric: Metric, gate: float) -> None:
        assert preds.R is not None
        counts = ic.compatible.sum(axis=1)
        self.obs = search_order(counts)
        self.nu, self.P, self.S, self.k, self.metric = ic.nu[self.obs], preds.P, preds.S, preds.k, metric
        score = ic.score(metric)
        self.candidates = [  # best individual score first
            [int(j) for j in np.flatnonzero(c)[np.argsort(s[c], kind="stable")]]
            for c, s in zip(ic.compatible[self.obs], score[self.obs], strict=True)
        ]
        D = len(self.obs)
        self.remaining = np.arange(D, -1, -1)  # observations at depth ≥ d, all with a candidate
        self.threshold = [np.inf] + [chi2_threshold(gate, self.k * n) for n in range(1, D + 1)]
        self.ml_bound = self._ml_bounds(preds) if metric == "ml" else np.zeros(D + 1)
        self.used = np.zeros(preds.M, dtype=bool)
        size = self.k * min(D, preds.M)
        self.Wy, self.rows = np.zeros((size, size + 1)), np.zeros(size, dtype=int)
        self.pairs: list[tuple[int, int]] = []  # (depth, prediction) of the current path
        self.best: list[tuple[int, int]] = []
        self.best_n, self.best_cost, self.best_d2, self.best_log_det = -1, np.inf, 0.0, 0.0
        self.nodes = 0

    def _ml_bounds(self, preds: Predictions) -> F64:
        """Suffix sums over depths of the largest log-ML increment one more pairing can add."""
        k = self.k
        cand = np.array(sorted({j for c in self.candidates for j in c}), dtype=int)
        m = cand.size
        log_det = np.full(preds.M, -np.inf)
        if m:  # the joint covariance is positive definite (checked by Predictions)
            info = np.linalg.inv(np.linalg.cholesky(preds.joint_cov(cand)))
            info = info.T @ info  # Σ⁻¹
            blocks = info.reshape(m, k, m, k)[np.arange(m), :, np.arange(m)]
            log_det[cand] = -np.linalg.slogdet(blocks)[1]
        gain = -0.5 * (k * LOG_2PI + log_det)
        per_obs = np.array([max(gain[j] for j in c) for c in self.candidates])
        return np.append(np.cumsum(per_obs[::-1])[::-1], 0.0)

    def cost(self, n: int, d2: float, log_det: float) -> float:
        """Joint cost to minimise: d², or −log ML = ½ (d² + n·k ln 2π + ln det S)."""
        return d2 if self.metric == "smd" else 0.5 * (d2 + n * self.k * LOG_2PI + log_det)

    def extend(self, n: int, d2: float, d: int, j: int) -> tuple[float, float] | None:
        """Add the pairing (observation at depth d, prediction j) at depth n of the path: (d², Δ ln det S)
        of the child, or None if it fails the joint chi² test.  Writes block row n of [W | y] and the
        rows of P on success."""
        k, m = self.k, n * self.k
        cols = slice(j * k, (j + 1) * k)
        Wy = self.Wy[:m]  # rows of W beyond their diagonal block are zero
        A = Wy[:, :m] @ self.P[self.rows[:m], cols]
        B = A.T @ Wy  # [Aᵀ W | Aᵀ y]
        L22_inv, log_det = _inv_cholesky(self.S[j] - A.T @ A)
        y2 = L22_inv @ (self.nu[d, j] - B[:, -1])
        d2 += float(y2 @ y2)
        if not d2 < self.threshold[n + 1]:
            return None
        new = slice(m, m + k)
        self.Wy[new] = -L22_inv @ B
        self.Wy[new, new] = L22_inv
        self.Wy[new, -1] = y2
        self.rows[new] = np.arange(j * k, (j + 1) * k)
        return d2, log_det

    def enter(self, d: int, d2: float, log_det: float) -> bool:
        """Visit the node of the current path at depth d: False if pruned by the bounds or a leaf (a leaf
        within the bounds beats the best hypothesis so far and becomes it), True to expand it."""
        n = len(self.pairs)
        reachable = n + int(self.remaining[d])
        cost = self.cost(n, d2, log_det)
        if reachable < self.best_n or (
            reachable == self.best_n and cost - self.ml_bound[d] >= self.best_cost
        ):
            return False
        self.nodes += 1
        if d == len(self.candidates):
            self._keep(n, cost, d2, log_det)
            return False
        return True

    def _keep(self, n: int, cost: float, d2: float, log_det: float) -> None:
        self.best, self.best_n, self.best_cost = list(self.pairs), n, cost
        self.best_d2, self.best_log_det = d2, log_det

    def _undo(self) -> None:
        self.used[self.pairs.pop()[1]] = False

    def run(self, max_nodes: int | None) -> bool:
        """Depth-first search with an explicit stack of frames [depth, d², ln det S, next candidate,
        paired]; True if it stopped at ``max_nodes`` nodes (the current path is kept if it is better)."""
        if not self.enter(0, 0.0, 0.0):
            return False
        stack: list[list] = [[0, 0.0, 0.0, 0, False]]
        while stack:
            frame = stack[-1]
            d, d2, log_det, nxt, _ = frame
            if max_nodes is not None and self.nodes >= max_nodes:
                n = len(self.pairs)
                cost = self.cost(n, d2, log_det)
                if n > self.best_n or (n == self.best_n and cost < self.best_cost):
                    self._keep(n, cost, d2, log_det)
                return True
            cands = self.candidates[d]
            frame[3] += 1
            if nxt < len(cands):
                j, n = cands[nxt], len(self.pairs)
                if self.used[j] or n + 1 + self.remaining[d + 1] < self.best_n:
                    continue
                child = self.extend(n, d2, d, j)
                if child is None:
                    continue
                self.used[j] = True
                self.pairs.append((d, j))
                if self.enter(d + 1, child[0], log_det + child[1]):
                    stack.append([d + 1, child[0], log_det + child[1], 0, True])
                else:
                    self._undo()
            elif nxt == len(cands):  # the star branch: observation d left unpaired
                if self.enter(d + 1, d2, log_det):
                    stack.append([d + 1, d2, log_det, 0, False])
            else:
                stack.pop()
                if frame[4]:
                    self._undo()
        return False


def search_order(counts: NDArray[np.int_]) -> NDArray[np.intp]:
    """Observations with at least one candidate, fewest candidates first, ties in the given order."""
    obs = np.flatnonzero(counts > 0)
    return obs[np.argsort(counts[obs], kind="stable")]


def jcbb(
    ic: IndividualCompatibility, preds: Predictions, *, metric: Metric, gate: float, max_nodes: int | None
) -> JCBBResult:
    """Run JCBB on precomputed individual compatibility ``ic`` with at most ``max_nodes`` search nodes
    (None: no budget); returns the best pairing vector (−1 = new), its joint d² and log ML, the number
    of search nodes visited (not pruned) and whether the budget stopped the search."""
    search = _Search(ic, preds, metric, gate)
    budget_hit = search.run(max_nodes)
    pairing = np.full(ic.compatible.shape[0], -1, dtype=int)
    for d, j in search.best:
        pairing[search.obs[d]] = j
    log_ml = -0.5 * (search.best_d2 + search.best_n * preds.k * LOG_2PI + search.best_log_det)
    return JCBBResult(
        pairing=pairing, d2=search.best_d2, log_ml=log_ml, nodes=search.nodes, budget_hit=budget_hit
    )
