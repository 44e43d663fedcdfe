"""The 14 distance functions: hand-computed values, minimum at d(P, P), symmetry, vectorisation.

Contract tests run over every registered distance (Cha 2007 definitions).
"""

import math

import numpy as np
import pytest

from learning.exceptions import LearningError, UnknownDistanceError
from learning.openended.distances import (
    DISTANCE_NAMES,
    distance,
    distance_matrix,
    distance_spec,
    iter_distances,
)

P = np.array([0.2, 0.3, 0.5])
Q = np.array([0.4, 0.4, 0.2])

# Worked by hand from the formulas: P - Q = (-0.2, -0.1, 0.3), P + Q = (0.6, 0.7, 0.7),
# sum|P - Q| = 0.6, sum (P - Q)^2 = 0.14, sum PQ = 0.30, sum P^2 = 0.38, sum Q^2 = 0.36,
# min = (0.2, 0.3, 0.2), max = (0.4, 0.4, 0.5).
HAND = {
    "euclidean": math.sqrt(0.14),
    "sorensen": 0.6 / 2.0,
    "gower": 0.6 / 3.0,
    "canberra": 0.2 / 0.6 + 0.1 / 0.7 + 0.3 / 0.7,  # 19/21
    "intersection": 1.0 - (0.2 + 0.3 + 0.2),  # = 0.6 / 2
    "motyka": (0.4 + 0.4 + 0.5) / 2.0,
    "cosine": 1.0 - 0.30 / math.sqrt(0.38 * 0.36),
    "dice": 0.14 / (0.38 + 0.36),  # 7/37
    "bhattacharyya": -math.log(math.sqrt(0.08) + math.sqrt(0.12) + math.sqrt(0.10)),
    "pearson": 0.04 / 0.4 + 0.01 / 0.4 + 0.09 / 0.2,  # 0.575
    "neyman": 0.04 / 0.2 + 0.01 / 0.3 + 0.09 / 0.5,
    "chiSquared": 0.04 / 0.6 + 0.01 / 0.7 + 0.09 / 0.7,  # 22/105
    "kLDivergance": 0.2 * math.log(0.5) + 0.3 * math.log(0.75) + 0.5 * math.log(2.5),
    "symmetricKL": -0.2 * math.log(0.5) - 0.1 * math.log(0.75) + 0.3 * math.log(2.5),
}
ASYMMETRIC = {"kLDivergance", "pearson", "neyman"}


def _pdfs(rng, n, d, zeros=False):
    x = rng.random((n, d))
    if zeros:
        x[rng.random((n, d)) < 0.3] = 0.0
        x[:, 0] += 0.01  # no all-zero rows
    return x / x.sum(axis=1, keepdims=True)


def test_registry_has_exactly_the_seed_names():
    assert set(DISTANCE_NAMES) == set(HAND)
    assert len(DISTANCE_NAMES) == 14
    assert [s.name for s in iter_distances()] == list(DISTANCE_NAMES)


@pytest.mark.parametrize("name", DISTANCE_NAMES)
def test_hand_computed_value(name):
    assert distance(name)(P, Q[None, :])[0] == pytest.approx(HAND[name], rel=1e-8)


def test_euclidean_is_not_manhattan_and_cosine_is_registered():
    assert distance("euclidean")(P, Q[None, :])[0] != pytest.approx(0.6)
    assert distance_spec("cosine").name == "cosine"


@pytest.mark.parametrize("name", DISTANCE_NAMES)
@pytest.mark.parametrize("zeros", [False, True])
def test_self_distance_is_the_minimum(name, zeros):
    rng = np.random.default_rng(1)
    spec = distance_spec(name)
    X = _pdfs(rng, 40, 30, zeros)
    for p in X[:8]:
        d = spec.function(p, X)
        d_self = spec.function(p, p[None, :])[0]
        assert np.all(np.isfinite(d))
        assert d_self == pytest.approx(spec.minimum, abs=1e-9)
        # every other histogram is at least as far, and a distinct one is strictly farther
        others = X[~np.all(p == X, axis=1)]
        assert np.all(spec.function(p, others) > d_self + 1e-12)


@pytest.mark.parametrize("name", [n for n in DISTANCE_NAMES if n not in ASYMMETRIC])
def test_symmetric_where_defined_symmetric(name):
    spec = distance_spec(name)
    assert spec.symmetric
    rng = np.random.default_rng(2)
    A, B = _pdfs(rng, 20, 12, True), _pdfs(rng, 20, 12, True)
    np.testing.assert_allclose(spec.function(A, B), spec.function(B, A), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("name", sorted(ASYMMETRIC))
def test_asymmetric_divergences_are_not_symmetric(name):
    spec = distance_spec(name)
    assert not spec.symmetric
    f = spec.function
    assert f(P, Q[None, :])[0] != pytest.approx(f(Q, P[None, :])[0], rel=1e-3)


def test_jeffreys_is_the_sum_of_both_kl_directions():
    kl = distance("kLDivergance")
    assert distance("symmetricKL")(P, Q[None, :])[0] == pytest.approx(
        kl(P, Q[None, :])[0] + kl(Q, P[None, :])[0], rel=1e-8
    )


@pytest.mark.parametrize("name", DISTANCE_NAMES)
def test_vectorised_equals_per_row_loop(name):
    rng = np.random.default_rng(3)
    memory = _pdfs(rng, 25, 16, True)
    queries = _pdfs(rng, 7, 16, True)
    f = distance(name)
    for q in queries:
        loop = np.array([f(q, m) for m in memory])
        np.testing.assert_allclose(f(q, memory), loop, rtol=1e-12)
    loop = np.array([[f(q, m) for m in memory] for q in queries])
    # the broadcast path, with a tiny block size that forces several blocks
    np.testing.assert_allclose(
        distance_matrix(name, queries, memory, block_bytes=1, whole_matrix_form=False),
        loop,
        rtol=1e-12,
    )
    # the whole-matrix form (products, cdist) is the same formula up to rounding
    np.testing.assert_allclose(distance_matrix(name, queries, memory), loop, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(
        distance_matrix(name, memory, memory).diagonal(),
        0.0 + (distance_spec(name).minimum),
        atol=1e-9,
    )


def test_zero_bins_stay_finite():
    p = np.array([0.5, 0.5, 0.0, 0.0])
    q = np.array([0.0, 0.0, 0.5, 0.5])
    for spec in iter_distances():
        value = spec.function(p, q[None, :])[0]
        assert np.isfinite(value)
        assert value > spec.function(p, p[None, :])[0]


def test_unknown_name_lists_the_choices():
    with pytest.raises(UnknownDistanceError) as info:
        distance("manhattan")
    assert isinstance(info.value, LearningError)
    assert "chiSquared" in str(info.value) and "manhattan" in str(info.value)
    assert info.value.choices == list(DISTANCE_NAMES)
