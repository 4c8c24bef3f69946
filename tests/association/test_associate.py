import itertools

import numpy as np
import pytest
from scipy.stats import chi2

from dvs_core.association import (
    Predictions,
    associate,
    chi2_threshold,
    individual_compatibility,
    joint_metrics,
    wrap_angle,
)

LOG_2PI = np.log(2 * np.pi)


def random_instance(rng, *, independent: bool):
    """Clustered predictions with correlated covariance, observations drawn from some of them plus clutter,
    so that several hypotheses are individually and jointly compatible."""
    M, n_true, n_clutter = rng.integers(2, 7), rng.integers(1, 5), rng.integers(0, 3)
    k = 2
    h = rng.uniform(0.0, 1.5, size=(M, k))
    if independent:
        A = rng.normal(size=(M, k, k)) * rng.uniform(0.1, 0.6, size=(M, 1, 1))
        cov = A @ A.transpose(0, 2, 1)
        P = np.zeros((M * k, M * k))
        for j in range(M):
            P[j * k : (j + 1) * k, j * k : (j + 1) * k] = cov[j]
    else:
        common = rng.normal(size=(M * k, 2)) * 0.3
        cov = common @ common.T + np.diag(rng.uniform(0.01, 0.2, size=M * k))
        P = cov
    R = np.diag(rng.uniform(0.005, 0.02, size=k))
    truth = rng.choice(M, size=min(n_true, M), replace=False)
    rows = (truth[:, None] * k + np.arange(k)).ravel()
    S = P[np.ix_(rows, rows)] + np.kron(np.eye(truth.size), R)
    z_true = h[truth] + rng.multivariate_normal(np.zeros(rows.size), S).reshape(-1, k)
    z = np.vstack([z_true, rng.uniform(0.0, 1.5, size=(n_clutter, k))])
    z = z[rng.permutation(len(z))][:6]
    return z, Predictions(h=h, cov=cov, R=R)


def jcbb_order(z, preds, gate=0.99):
    """JCBB's documented search order: fewest individually compatible predictions first, ties in z's order."""
    return np.argsort(individual_compatibility(z, preds, gate=gate).compatible.sum(axis=1), kind="stable")


def brute_force(z, preds, metric, gate=0.99, order=None, cache=None):
    """Best pairing of the observations z[order] over all injective partial pairings whose pairs are
    individually compatible and whose prefixes in that order are jointly compatible (the hypotheses
    JCBB's nodes represent): max count, then min joint d² or max joint log ML.  Returns the best pairing
    (of z[order]), its key and how many hypotheses had the best count.  ``cache`` holds the joint metrics
    by set of (original observation, prediction) pairs, shared over orders."""
    order = np.arange(len(z)) if order is None else np.asarray(order)
    cache = {} if cache is None else cache
    zo = z[order]
    ic = individual_compatibility(zo, preds, gate=gate)
    N = ic.compatible.shape[0]
    options = [[-1, *np.flatnonzero(ic.compatible[i])] for i in range(N)]
    best, best_key, n_at_best = None, None, 0
    threshold = [chi2.ppf(gate, 2 * n) if n else np.inf for n in range(N + 1)]

    def metrics(pairs):  # joint (d², log ML) of a list of (observation in z[order], prediction)
        key = frozenset((int(order[i]), j) for i, j in pairs)
        if key not in cache:
            pairing = np.full(N, -1)
            for i, j in pairs:
                pairing[i] = j
            cache[key] = joint_metrics(zo, preds, pairing)
        return cache[key]

    for choice in itertools.product(*options):
        pairs = [(i, int(j)) for i, j in enumerate(choice) if j >= 0]
        used = [j for _, j in pairs]
        if len(set(used)) < len(used):
            continue
        if not all(metrics(pairs[:n])[0] < threshold[n] for n in range(1, len(pairs) + 1)):
            continue
        pairing = np.array(choice, dtype=int)
        d2, log_ml = metrics(pairs)
        key = (len(used), -d2 if metric == "smd" else log_ml)
        if best_key is None or key[0] > best_key[0]:
            n_at_best = 0
        if best_key is None or key[0] >= best_key[0]:
            n_at_best += 1
        if best_key is None or key > best_key:
            best, best_key = pairing, key
    return best, best_key, n_at_best


@pytest.mark.parametrize("independent", [False, True])
@pytest.mark.parametrize("metric", ["smd", "ml"])
def test_jcbb_equals_brute_force(metric, independent):
    rng = np.random.default_rng(7 if independent else 11)
    ties = 0
    for _ in range(25):
        z, preds = random_instance(rng, independent=independent)
        order = jcbb_order(z, preds)
        expected, (count, value), n_at_best = brute_force(z, preds, metric, order=order)
        got = associate(z, preds, method="jcbb", metric=metric)
        assert got.n_paired == count
        assert got.joint_metric == pytest.approx(value if metric == "ml" else -value, rel=1e-9, abs=1e-12)
        np.testing.assert_array_equal(got.pairing[order], expected)
        assert got.nodes >= 1
        ties += n_at_best > 1
    assert ties >= 3  # the tie-break on the joint metric was actually exercised


@pytest.mark.parametrize("metric", ["smd", "ml"])
def test_jcbb_is_the_prefix_optimum_for_every_order_of_the_observations(metric):
    """JCBB's optimum (Neira & Tardós 2001) is over the hypotheses whose every prefix in its search order
    passes the joint test; checked against brute force for all orders of up to 4 observations."""
    rng = np.random.default_rng(23)
    orders = 0
    for _ in range(8):
        z, preds = random_instance(rng, independent=False)
        while len(z) < 3:
            z, preds = random_instance(rng, independent=False)
        z, cache = z[:4], {}
        for perm in itertools.permutations(range(len(z))):
            zp = z[list(perm)]
            q = jcbb_order(zp, preds)
            expected, (count, value), _ = brute_force(z, preds, metric, order=np.array(perm)[q], cache=cache)
            got = associate(zp, preds, method="jcbb", metric=metric)
            np.testing.assert_array_equal(got.pairing[q], expected)
            assert got.n_paired == count and not got.budget_hit
            assert got.joint_metric == pytest.approx(value if metric == "ml" else -value, rel=1e-9, abs=1e-12)
            orders += 1
    assert orders > 100


def test_the_optimum_depends_on_the_order_under_the_prefix_test():
    # 1-D, independent unit predictions, one candidate each (so the search keeps the order of z):
    # d² = 5, 5 and 0.5.  All three pass the joint test together (10.5 < chi2.ppf(0.99, 3) = 11.34) but
    # the prefix {a, b} does not (10 > chi2.ppf(0.99, 2) = 9.21).
    preds = Predictions(h=np.array([[0.0], [10.0], [20.0]]), cov=np.ones((3, 1, 1)))
    z = np.array([[np.sqrt(5.0)], [10.0 + np.sqrt(5.0)], [20.0 + np.sqrt(0.5)]])
    for metric in ("smd", "ml"):
        first = associate(z, preds, method="jcbb", metric=metric)  # order a, b, c
        assert first.n_paired == 2 and first.pairing.tolist() == [0, -1, 2]
        last = associate(z[[2, 0, 1]], preds, method="jcbb", metric=metric)  # order c, a, b
        assert last.pairing.tolist() == [2, 0, 1] and last.d2 == pytest.approx(10.5)


def test_smd_prefers_the_broad_prediction_ml_the_likely_one():
    # Observation at the origin; A = N((1, 0), I), B = N((3, 0), 16 I), no observation noise.
    preds = Predictions(h=np.array([[1.0, 0.0], [3.0, 0.0]]), cov=np.stack([np.eye(2), 16 * np.eye(2)]))
    z = np.zeros((1, 2))
    ic = individual_compatibility(z, preds)
    # d²_A = 1, d²_B = 9/16; log ML = −½ (d² + 2 ln 2π + ln det S): ln det S_A = 0, ln det S_B = 2 ln 16.
    np.testing.assert_allclose(ic.d2, [[1.0, 0.5625]])
    np.testing.assert_allclose(ic.log_ml, [[-2.337877, -4.891716]], atol=1e-6)
    assert ic.compatible.all()  # both below chi2.ppf(0.99, 2) = 9.21
    for method in ("nn", "jcbb"):
        assert associate(z, preds, method=method, metric="smd").pairing.tolist() == [1]
        ml = associate(z, preds, method=method, metric="ml")
        assert ml.pairing.tolist() == [0]
        assert ml.joint_metric == pytest.approx(-2.337877, abs=1e-6)


def test_joint_test_rejects_individually_compatible_but_jointly_inconsistent_pairs():
    # Two predictions 99 % correlated (a common pose error); the observations are shifted in opposite
    # directions: each pair has d² ≈ 2.25 or 4, the pair of pairings has d² ≈ 6e2 (dof 2, gate 9.21).
    P = np.array([[1.0, 0.99], [0.99, 1.0]])
    preds = Predictions(h=np.array([[0.0], [10.0]]), cov=P, R=np.array([[1e-4]]))
    z = np.array([[1.5], [8.0]])
    d2_joint, _ = joint_metrics(z, preds, np.array([0, 1]))
    assert d2_joint > 500
    assert associate(z, preds, method="nn", metric="smd").pairing.tolist() == [0, 1]
    for metric in ("smd", "ml"):
        res = associate(z, preds, method="jcbb", metric=metric)
        assert res.pairing.tolist() == [0, -1]  # one pairing; the one with the smaller d²
        assert res.d2 == pytest.approx(1.5**2 / (1.0 + 1e-4))


def test_gate_thresholds_are_chi2_quantiles():
    for gate, dof in [(0.99, 1), (0.99, 2), (0.95, 2), (0.999, 6)]:
        assert chi2_threshold(gate, dof) == chi2.ppf(gate, dof)
    assert chi2_threshold(0.99, 2) == pytest.approx(-2 * np.log(0.01))  # closed form for 2 dof
    # An observation just inside / just outside the 0.99 gate of a unit-covariance prediction.
    preds = Predictions(h=np.zeros((1, 2)), cov=np.eye(2)[None])
    r = np.sqrt(-2 * np.log(0.01))
    z = np.array([[r * 0.999, 0.0], [r * 1.001, 0.0]])
    assert associate(z, preds, method="nn").pairing.tolist() == [0, -1]
    assert individual_compatibility(z, preds, gate=0.999).compatible.all()


def test_ml_gate_also_applies():
    preds = Predictions(h=np.zeros((1, 2)), cov=np.eye(2)[None])
    z = np.array([[0.5, 0.0]])  # d² = 0.25, log ML = −½ (0.25 + 2 ln 2π) ≈ −1.96
    assert associate(z, preds, gate_on_ml=True, log_ml_gate=-2.0).pairing.tolist() == [0]
    assert associate(z, preds, gate_on_ml=True, log_ml_gate=-1.9).pairing.tolist() == [-1]


def test_angle_wrapping_near_pi():
    assert wrap_angle(np.pi) == pytest.approx(np.pi)
    assert wrap_angle(-np.pi) == pytest.approx(np.pi)
    np.testing.assert_allclose(wrap_angle([1.5 * np.pi, -1.5 * np.pi, 0.1]), [-0.5 * np.pi, 0.5 * np.pi, 0.1])
    # range-bearing prediction at 179°, observation at −179°: innovation +2°, not −358°.
    sigma = np.diag([0.03, np.deg2rad(1.0)]) ** 2
    h = np.array([[3.0, np.deg2rad(179.0)]])
    z = np.array([[3.01, np.deg2rad(-179.0)]])
    wrapped = individual_compatibility(z, Predictions(h=h, cov=sigma[None], angular=(1,)))
    np.testing.assert_allclose(wrapped.nu[0, 0], [0.01, np.deg2rad(2.0)], atol=1e-12)
    assert wrapped.d2[0, 0] == pytest.approx((0.01 / 0.03) ** 2 + 4.0)
    assert associate(z, Predictions(h=h, cov=sigma[None], angular=(1,))).pairing.tolist() == [0]
    assert associate(z, Predictions(h=h, cov=sigma[None])).pairing.tolist() == [-1]


def test_nn_never_uses_a_prediction_twice():
    rng = np.random.default_rng(3)
    for _ in range(30):
        h = rng.uniform(0, 1, size=(3, 2))
        preds = Predictions(h=h, cov=np.stack([np.eye(2) * 0.2] * 3))
        z = h[rng.integers(0, 3, size=8)] + 0.05 * rng.normal(size=(8, 2))
        for metric in ("smd", "ml"):
            pairing = associate(z, preds, method="nn", metric=metric).pairing
            used = pairing[pairing >= 0]
            assert len(used) == len(set(used.tolist())) == 3  # all compatible, each used once


def test_empty_inputs():
    preds = Predictions(h=np.zeros((2, 2)), cov=np.stack([np.eye(2)] * 2))
    res = associate(np.zeros((0, 2)), preds)
    assert res.pairing.shape == (0,) and res.joint_metric == 0.0
    none = Predictions(h=np.zeros((0, 2)), cov=np.zeros((0, 2, 2)))
    assert associate(np.zeros((3, 2)), none).pairing.tolist() == [-1, -1, -1]


def test_bad_input_raises_naming_the_argument():
    good = Predictions(h=np.zeros((2, 2)), cov=np.stack([np.eye(2)] * 2))
    with pytest.raises(ValueError, match="z must"):
        associate(np.zeros((3, 3)), good)
    with pytest.raises(ValueError, match="z contains"):
        associate(np.array([[np.nan, 0.0]]), good)
    with pytest.raises(ValueError, match="cov must"):
        Predictions(h=np.zeros((2, 2)), cov=np.eye(3))
    with pytest.raises(ValueError, match=r"cov: .*positive definite"):
        Predictions(h=np.zeros((1, 2)), cov=-np.eye(2)[None])
    with pytest.raises(ValueError, match="cov must be symmetric"):
        Predictions(h=np.zeros((1, 2)), cov=np.array([[[1.0, 0.5], [0.0, 1.0]]]))
    with pytest.raises(ValueError, match="R must"):
        Predictions(h=np.zeros((1, 2)), cov=np.eye(2)[None], R=np.eye(3))
    with pytest.raises(ValueError, match="angular"):
        Predictions(h=np.zeros((1, 2)), cov=np.eye(2)[None], angular=(2,))
    with pytest.raises(ValueError, match="gate"):
        associate(np.zeros((1, 2)), good, gate=1.5)
    with pytest.raises(ValueError, match="method"):
        associate(np.zeros((1, 2)), good, method="hungarian")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="metric"):
        associate(np.zeros((1, 2)), good, metric="euclid")  # type: ignore[arg-type]
    # Each block PD, the joint matrix not (eigenvalues 3 and −1): refused when Predictions is built.
    bad_joint = np.array([[1.0, 0, 2.0, 0], [0, 1.0, 0, 0], [2.0, 0, 1.0, 0], [0, 0, 0, 1.0]])
    with pytest.raises(ValueError, match=r"cov: the joint .* positive definite \(smallest eigenvalue -1\)"):
        Predictions(h=np.zeros((2, 2)), cov=bad_joint)
    with pytest.raises(ValueError, match="max_nodes"):
        associate(np.zeros((1, 2)), good, max_nodes=0)
