"""``associate``: the public entry point of data association (Blanco et al. 2012; docs/design.md §5)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dvs_core.association.compatibility import (
    IndividualCompatibility,
    Metric,
    individual_compatibility,
    joint_metrics,
)
from dvs_core.association.jcbb import jcbb
from dvs_core.association.nn import nearest_neighbour
from dvs_core.association.predictions import Predictions

Method = Literal["nn", "jcbb"]
DEFAULT_MAX_NODES = 20_000  # JCBB's default node budget: 1-6 s on 2 cores (50-300 µs a node)

__all__ = ["DEFAULT_MAX_NODES", "Association", "Method", "associate"]


@dataclass(frozen=True)
class Association:
    """Result of :func:`associate`.

    ``pairing[i]`` is the prediction paired with observation i, or −1 if it is new.  ``joint_metric``
    is the joint metric of all the pairings (joint d² for SMD, joint log ML for ML; 0 when nothing is
    paired); ``d2``/``log_ml`` give both.  ``nodes`` counts the JCBB search nodes visited (0 for NN).
    ``budget_hit`` is True when JCBB stopped at its node budget: the pairing is then the best
    hypothesis found so far (jointly compatible, not proven optimal); always False for NN.
    """

    pairing: NDArray[np.int_]
    joint_metric: float
    d2: float
    log_ml: float
    nodes: int
    budget_hit: bool
    method: Method
    metric: Metric
    ic: IndividualCompatibility

    @property
    def n_paired(self) -> int:
        return int(np.count_nonzero(self.pairing >= 0))


def associate(
    z: ArrayLike,
    preds: Predictions,
    *,
    method: Method = "jcbb",
    metric: Metric = "ml",
    gate: float = 0.99,
    gate_on_ml: bool = False,
    log_ml_gate: float = 0.0,
    max_nodes: int | None = DEFAULT_MAX_NODES,
) -> Association:
    """Pair observations ``z`` (N, k) with the predictions ``preds``.

    Individual compatibility: d² < chi2.ppf(gate, k) (and log ML > ``log_ml_gate`` if ``gate_on_ml``).
    ``method="nn"``: global greedy nearest neighbour under ``metric``; ``method="jcbb"``: joint
    compatibility branch and bound, maximum number of jointly compatible pairings, ties broken by the
    joint ``metric`` ("smd": minimum joint squared Mahalanobis distance, "ml": maximum joint matching
    likelihood), over the hypotheses whose prefixes in JCBB's search order (fewest individually
    compatible predictions first, ties in the order of ``z``) pass the joint test (see
    :mod:`dvs_core.association.jcbb`).  ``max_nodes`` bounds JCBB's search (None: unbounded); when it
    is reached the result is the best hypothesis so far, flagged by ``budget_hit``.
    """
    if method not in ("nn", "jcbb"):
        raise ValueError(f"method must be 'nn' or 'jcbb', got {method!r}")
    if metric not in ("smd", "ml"):
        raise ValueError(f"metric must be 'smd' or 'ml', got {metric!r}")
    if not isinstance(preds, Predictions):
        raise ValueError(f"preds must be a Predictions, got {type(preds).__name__}")
    bad_budget = isinstance(max_nodes, bool) or not isinstance(max_nodes, int) or max_nodes < 1
    if max_nodes is not None and bad_budget:
        raise ValueError(f"max_nodes must be a positive integer or None, got {max_nodes!r}")
    z = preds.check_observations(z)
    ic = individual_compatibility(z, preds, gate=gate, gate_on_ml=gate_on_ml, log_ml_gate=log_ml_gate)
    if method == "jcbb":
        res = jcbb(ic, preds, metric=metric, gate=gate, max_nodes=max_nodes)
        pairing, d2, log_ml, nodes, budget_hit = res.pairing, res.d2, res.log_ml, res.nodes, res.budget_hit
    else:
        pairing, nodes, budget_hit = nearest_neighbour(ic, metric), 0, False
        d2, log_ml = joint_metrics(z, preds, pairing)
    return Association(
        pairing=pairing,
        joint_metric=d2 if metric == "smd" else log_ml,
        d2=d2,
        log_ml=log_ml,
        nodes=nodes,
        budget_hit=budget_hit,
        method=method,
        metric=metric,
        ic=ic,
    )
