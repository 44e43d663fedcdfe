"""Offline evaluation: stratified k-fold cross-validation of the instance-based k-NN memory.

Where it sits: ``cell experiment offline`` describes every view of a dataset once, then hands
the descriptor matrix here. Each fold stores the training descriptors (the memory) and
recognises the test descriptors with the rule of :mod:`learning.openended.knn`. The folds come
from scikit-learn's ``StratifiedKFold`` (shuffled, seeded), so every category keeps its share in
every fold.

A sweep over distances and K reuses the work: the distances from every view to every other view
are computed once per distance function (vectorised, see
:func:`~learning.openended.distances.distance_matrix`); each fold reads its test-by-train block,
and each K only re-votes. Metrics (seed 001, Sec. II-D):

* instance accuracy: correct answers / all test views, over all folds;
* average class accuracy: the mean over categories of each category's accuracy (recall);
* the confusion matrix (rows: true category, columns: answered category).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from learning.exceptions import MemoryInputError
from learning.openended.distances import distance_matrix, distance_spec
from learning.openended.knn import K_CHOICES, as_pdf, vote

__all__ = ["CVResult", "cross_validate", "fold_indices", "pairwise_distances", "score"]


class CVResult(NamedTuple):
    """The outcome of one cross-validated configuration.

    Attributes:
        distance: Distance function name.
        k: Voting neighbours.
        folds: Number of folds.
        instance_accuracy: Fraction of test views answered correctly (all folds).
        class_accuracy: Mean over categories of the per-category accuracy.
        confusion: ``(C, C)`` counts, rows true category, columns answer.
        predicted: ``(N,)`` answered category index of each view (as a test view).
        seconds: Wall time this configuration would take alone: the test-by-train distances
            of all folds plus their k-NN decisions [s] (describing the views not included).
    """

    distance: str
    k: int
    folds: int
    instance_accuracy: float
    class_accuracy: float
    confusion: np.ndarray
    predicted: np.ndarray
    seconds: float


def fold_indices(y: np.ndarray, folds: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """(train, test) index arrays of a shuffled, seeded stratified k-fold split."""
    from sklearn.model_selection import StratifiedKFold

    y = np.asarray(y)
    if folds < 2:
        raise MemoryInputError(f"need at least 2 folds, got {folds}")
    smallest = int(np.bincount(np.unique(y, return_inverse=True)[1]).min())
    if smallest < folds:
        raise MemoryInputError(
            f"{folds}-fold cross-validation needs at least {folds} views per category; the "
            f"smallest category has {smallest}"
        )
    splitter = StratifiedKFold(n_splits=folds, shuffle=True, random_state=seed)
    return list(splitter.split(np.zeros(len(y)), y))


def pairwise_distances(X: np.ndarray, distance_name: str) -> np.ndarray:
    """``D[i, j]`` = distance from view ``i`` (the query) to view ``j`` (a stored instance)."""
    distance_spec(distance_name)
    P = as_pdf(X)
    return distance_matrix(distance_name, P, P)


def score(
    y: np.ndarray, predicted: np.ndarray, n_categories: int
) -> tuple[float, float, np.ndarray]:
    """(instance accuracy, average class accuracy, confusion matrix)."""
    confusion = np.zeros((n_categories, n_categories), int)
    np.add.at(confusion, (y, predicted), 1)
    per_class = np.diag(confusion) / np.maximum(confusion.sum(axis=1), 1)
    present = confusion.sum(axis=1) > 0
    return float(np.mean(y == predicted)), float(per_class[present].mean()), confusion


def _predict_folds(D: np.ndarray, y: np.ndarray, splits, n_categories: int, k: int) -> np.ndarray:
    predicted = np.empty(len(y), int)
    for train, test in splits:
        block = D[np.ix_(test, train)]
        y_train = y[train]
        if k == 1:
            # Category-min rule: the category of the nearest stored instance.
            predicted[test] = y_train[np.argmin(block, axis=1)]
            continue
        for row, i in zip(block, test, strict=True):
            predicted[i] = vote(row, y_train, n_categories, k)[0]
    return predicted


def cross_validate(
    X: np.ndarray,
    y: Sequence[int] | np.ndarray,
    *,
    distances: Sequence[str] = ("chiSquared",),
    ks: Sequence[int] = (1,),
    folds: int = 10,
    seed: int = 0,
) -> list[CVResult]:
    """Stratified k-fold evaluation of every (distance, K) pair on one descriptor matrix.

    Args:
        X: ``(N, d)`` non-negative descriptors, one row per view (scaled to unit sum here).
        y: ``(N,)`` category index of each view, in ``[0, C)``.
        distances: Distance function names.
        ks: Values of K, each in :data:`~learning.openended.knn.K_CHOICES`.
        folds: Number of folds (10 in seed 001).
        seed: Shuffling seed of the split (the same split for every configuration).

    Returns:
        One :class:`CVResult` per (distance, K), distances outer, K inner.
    """
    X = np.asarray(X, float)
    y = np.asarray(y, int)
    if X.ndim != 2 or X.shape[0] != y.shape[0]:
        raise MemoryInputError(f"need (N, d) descriptors and N labels, got {X.shape}, {y.shape}")
    for k in ks:
        if k not in K_CHOICES:
            raise MemoryInputError(f"K must be one of {K_CHOICES}, got {k!r}")
    n_categories = int(y.max()) + 1
    splits = fold_indices(y, folds, seed)
    results = []
    for name in distances:
        start = time.perf_counter()
        D = pairwise_distances(X, name)
        # The whole matrix is the folds' test-by-train blocks plus the test-by-test blocks
        # (a 1/folds share); each configuration is charged what it would cost run alone.
        share = (time.perf_counter() - start) * (1.0 - 1.0 / folds)
        for k in ks:
            start = time.perf_counter()
            predicted = _predict_folds(D, y, splits, n_categories, k)
            instance, per_class, confusion = score(y, predicted, n_categories)
            seconds = share + time.perf_counter() - start
            results.append(
                CVResult(name, k, folds, instance, per_class, confusion, predicted, seconds)
            )
    return results
