"""Weights of the MLN descriptor's formulas (seed 000, §III, eq. 4-6): the pseudo-log-likelihood
of a series' worlds, its analytic gradient, and their maximisation with L-BFGS.

Where it sits: :class:`perception.mln.MLNDescriber` compiles each descriptor's formulas here and
learns their weights from the arrival series (the derivation is in :mod:`perception.mln`'s
docstring).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from scipy.optimize import minimize

from perception.exceptions import InvalidInputError

__all__ = [
    "CompiledMLN",
    "blanket_terms",
    "compile_formulas",
    "learn_weights",
    "pseudo_log_likelihood",
]


class CompiledMLN(NamedTuple):
    """A compiled MLN: ground atoms, formula-atom incidence, weights."""

    atoms: tuple[tuple[int, int], ...]
    index: dict[tuple[int, int], int]
    inc_formula: np.ndarray  # (P,) formula of each incidence entry
    inc_atom: np.ndarray  # (P,) atom of each incidence entry
    sizes: np.ndarray  # (I,) atoms per formula
    weights: np.ndarray  # (I,)


def compile_formulas(
    formula_pairs: Sequence[Sequence[tuple[int, int]]], weights: np.ndarray
) -> CompiledMLN:
    atoms = tuple(sorted({p for pairs in formula_pairs for p in pairs}))
    index = {p: j for j, p in enumerate(atoms)}
    inc_f = np.array([i for i, pairs in enumerate(formula_pairs) for _ in pairs], np.int64)
    inc_a = np.array([index[p] for pairs in formula_pairs for p in pairs], np.int64)
    sizes = np.array([len(pairs) for pairs in formula_pairs], np.int64)
    return CompiledMLN(atoms, index, inc_f, inc_a, sizes, np.asarray(weights, float))


def blanket_terms(model: CompiledMLN, worlds: np.ndarray):
    """For each world k and incidence entry p: m_kp = n_i(x with X_j = 1), and n_i(x^k)."""
    worlds = worlds.astype(np.int64)
    counts = np.zeros((worlds.shape[0], len(model.sizes)), np.int64)
    for k in range(worlds.shape[0]):
        counts[k] = np.bincount(
            model.inc_formula, weights=worlds[k, model.inc_atom], minlength=len(model.sizes)
        ).astype(np.int64)
    x_p = worlds[:, model.inc_atom]  # (K, P)
    others = counts[:, model.inc_formula] - x_p
    m = (others == (model.sizes[model.inc_formula] - 1)[None, :]).astype(float)
    return m, x_p.astype(float)


def pseudo_log_likelihood(
    weights: np.ndarray,
    formula_pairs: Sequence[Sequence[tuple[int, int]]],
    worlds: np.ndarray,
    prior_var: float = 1.0,
) -> tuple[float, np.ndarray]:
    """Pseudo-log-likelihood of worlds (eq. 5) and its gradient (eq. 6), with a Gaussian prior.

    Args:
        weights: (I,) formula weights.
        formula_pairs: Ground atoms (label pairs) of each formula, in the order of the weights.
        worlds: (K, J) bool, truth of each ground atom (sorted label pairs, as
            :func:`compile_formulas` orders them) in each world.
        prior_var: Variance sigma^2 of the zero-mean Gaussian prior on each weight
            (``inf`` for none).

    Returns:
        (PLL, dPLL/dw).
    """
    model = compile_formulas(formula_pairs, weights)
    worlds = np.asarray(worlds, bool)
    if worlds.ndim != 2 or worlds.shape[1] != len(model.atoms):
        raise InvalidInputError(
            f"worlds: expected shape (K, {len(model.atoms)}), got {worlds.shape}"
        )
    m, x_p = blanket_terms(model, worlds)
    w = np.asarray(weights, float)
    return _pll_from_terms(w, model, m, x_p, worlds.astype(float), prior_var)


def _pll_from_terms(w, model, m, x_p, worlds_f, prior_var):
    n_atoms = len(model.atoms)
    s = np.zeros(worlds_f.shape)
    wm = m * w[model.inc_formula][None, :]
    for k in range(worlds_f.shape[0]):
        s[k] = np.bincount(model.inc_atom, weights=wm[k], minlength=n_atoms)
    # log P(X_j = x | MB) = x s - log(1 + e^s), since the s of X_j = 0 is 0 (conjunctions)
    pll = float(np.sum(worlds_f * s - np.logaddexp(0.0, s)))
    p1 = 1.0 / (1.0 + np.exp(-s))  # P(X_j = 1 | MB), (K, J)
    # eq. 6: n_i(x) - P(X_j=0) * 0 - P(X_j=1) * n_i(X_j=1) per (world, atom of F_i)
    per_entry = x_p * m - p1[:, model.inc_atom] * m
    grad = np.bincount(model.inc_formula, weights=per_entry.sum(axis=0), minlength=len(w))
    if math.isfinite(prior_var):
        pll -= float(np.dot(w, w)) / (2.0 * prior_var)
        grad = grad - w / prior_var
    return pll, grad


def learn_weights(
    formula_pairs: Sequence[Sequence[tuple[int, int]]],
    worlds: np.ndarray,
    prior_var: float = 1.0,
) -> np.ndarray:
    """Maximise the pseudo-log-likelihood (eq. 5) with L-BFGS and the analytic gradient (eq. 6).

    Args:
        formula_pairs: Ground atoms of each formula.
        worlds: (K, J) bool truth of each ground atom (sorted pairs) in each frame.
        prior_var: Gaussian prior variance on the weights.

    Returns:
        (I,) weights.
    """
    if not formula_pairs:
        return np.zeros(0)
    model = compile_formulas(formula_pairs, np.zeros(len(formula_pairs)))
    worlds = np.asarray(worlds, bool)
    m, x_p = blanket_terms(model, worlds)
    worlds_f = worlds.astype(float)

    def negative(w):
        value, grad = _pll_from_terms(w, model, m, x_p, worlds_f, prior_var)
        return -value, -grad

    result = minimize(
        negative,
        np.zeros(len(formula_pairs)),
        jac=True,
        method="L-BFGS-B",
        options={"maxiter": 200},
    )
    return np.asarray(result.x, float)
