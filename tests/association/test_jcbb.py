"""JCBB's bounded, iterative search: the node budget, observations without candidates, deep searches."""

import inspect
import sys

import numpy as np
import pytest

from dvs_core.association import Predictions, associate, chi2_threshold, joint_metrics
from dvs_core.bench.association import loop_closure_case


def _assert_valid_hypothesis(z, preds, res):
    """Injective, individually compatible pairs that pass the joint test, with the reported metrics."""
    paired = np.flatnonzero(res.pairing >= 0)
    js = res.pairing[paired]
    assert len(set(js.tolist())) == paired.size
    assert res.ic.compatible[paired, js].all()
    d2, log_ml = joint_metrics(z, preds, res.pairing)
    assert d2 < chi2_threshold(0.99, preds.k * paired.size)
    assert res.d2 == pytest.approx(d2, rel=1e-9) and res.log_ml == pytest.approx(log_ml, rel=1e-9)


def test_the_budget_stops_the_search_with_the_best_hypothesis_so_far_flagged():
    # 60 observations of 100 landmarks at a loop closure: unbounded, JCBB runs for minutes.
    z, preds, truth = loop_closure_case(np.random.default_rng(0), 60, 100)
    previous = None
    for budget in (40, 500, 3000):  # 40: stopped on the first descent, before any complete hypothesis
        res = associate(z, preds, method="jcbb", metric="ml", max_nodes=budget)
        assert res.budget_hit and res.nodes == budget
        _assert_valid_hypothesis(z, preds, res)
        key = (res.n_paired, res.log_ml)
        assert previous is None or key >= previous  # a larger budget never returns a worse hypothesis
        previous = key
    assert res.n_paired >= 55 and np.count_nonzero(res.pairing == truth) >= 45
    assert not associate(z, preds, method="nn").budget_hit


def test_within_the_budget_the_search_is_complete_and_unflagged():
    z, preds, _ = loop_closure_case(np.random.default_rng(0), 20, 40)
    for metric in ("smd", "ml"):
        free = associate(z, preds, method="jcbb", metric=metric, max_nodes=None)
        bounded = associate(z, preds, method="jcbb", metric=metric)
        assert not free.budget_hit and not bounded.budget_hit
        np.testing.assert_array_equal(free.pairing, bounded.pairing)
        assert bounded.nodes == free.nodes < 1000


def test_observations_without_a_candidate_are_dropped_before_the_search():
    preds = Predictions(h=np.array([[0.0, 0.0], [5.0, 0.0]]), cov=np.stack([np.eye(2)] * 2))
    z = np.vstack([np.full((1000, 2), 100.0), [[5.1, 0.0]], np.full((500, 2), -100.0), [[0.2, 0.1]]])
    res = associate(z, preds, method="jcbb")
    assert res.pairing[1000] == 1 and res.pairing[-1] == 0 and res.n_paired == 2
    assert res.nodes == 3  # root, one pairing, the leaf: the 1 500 others are not search levels
    assert associate(z[:1000], preds, method="jcbb").nodes == 1


def test_a_search_deeper_than_the_recursion_limit():
    # 400 levels under a recursion limit of 100 frames above this one (kept low to keep the test fast).
    n, limit = 400, sys.getrecursionlimit()
    h = 10.0 * np.arange(n, dtype=float)[:, None]
    preds = Predictions(h=h, cov=np.full((n, 1, 1), 0.5), R=np.array([[0.1]]))
    z = h + np.random.default_rng(1).normal(scale=0.3, size=(n, 1))
    sys.setrecursionlimit(len(inspect.stack(0)) + 100)
    try:
        res = associate(z, preds, method="jcbb", metric="smd")
    finally:
        sys.setrecursionlimit(limit)
    np.testing.assert_array_equal(res.pairing, np.arange(n))
    assert res.nodes == n + 1 and not res.budget_hit  # the first descent, then everything is pruned
