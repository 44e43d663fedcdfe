"""The simulated teacher of open-ended category learning (seed 001, Sec. IV-A, Fig. 13).

Where it sits: ``cell experiment open-ended`` describes every view of a dataset once and hands
the descriptors with their category labels to an :class:`OpenEndedExperiment`; each run is one
teaching session against a fresh :class:`~learning.openended.knn.InstanceMemory`, and
independent runs go to a process pool (:mod:`learning.openended.pools`).

The protocol (Test-then-Train), as in Fig. 13 of seed 001:

1. **Teach**: the teacher introduces the next category of the run's order by storing three of
   its views (``views_to_teach``).
2. **Ask**: it presents a previously unseen view of category ``c`` and asks for its category;
   ``c`` cycles over the introduced categories 1, 2, ..., n, 1, ..., restarting at 1 after each
   introduction (Fig. 13 lines 7 and 12).
3. **Correct**: a wrong answer is corrected, which stores that view with its true category.
4. After each answer the protocol accuracy ``s`` is the fraction of correct answers among the
   last ``3n`` answers given since category ``n`` was introduced (the sliding window of size
   3n, n = categories introduced; fewer answers while fewer than 3n have been given). Once at
   least ``n`` questions have been asked since the introduction (Fig. 13 line 15,
   ``k >= n``) and ``s > tau``, category ``n`` counts as learned and the next one is
   introduced.
5. The run stops when the categories run out (the last one is learned), when ``patience``
   (100) questions have been asked since the last introduction without crossing the threshold
   (the "user sees no improvement" breakpoint; it needs n <= patience, true for the 20
   restaurant categories), or when the category to be asked has no unseen view left.

The category order and the order of the views within each category are drawn from a generator
seeded by ``(seed, run index)``, so run ``i`` is the same session for every descriptor and
threshold.

Per run it reports (seed 001, Figs. 14, 19, 20, 25): iterations (questions asked), learned
categories, mean stored instances per introduced category, global classification accuracy as
the macro F1 over every answer of the run (scikit-learn ``f1_score``), and the protocol accuracy
averaged over all iterations (the "ACS" column).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from learning.exceptions import ExperimentError
from learning.openended.distances import distance_spec
from learning.openended.knn import K_CHOICES, InstanceMemory

__all__ = ["THRESHOLDS", "OpenEndedExperiment", "TeacherRun", "average_runs"]

THRESHOLDS = (0.67, 0.7, 0.8, 0.9)
METRIC_KEYS = ("iterations", "categories", "instances_per_category", "f1", "protocol_accuracy")


class TeacherRun(NamedTuple):
    """One teaching session.

    Attributes:
        run: Run index (it fixes the category order).
        iterations: Questions asked.
        categories: Categories learned (the threshold was crossed for them).
        introduced: Categories introduced (learned, plus the one in progress at a breakpoint).
        instances_per_category: Stored instances / introduced categories.
        f1: Macro F1 over every answer of the run (global classification accuracy).
        accuracy: Fraction of all answers that were right.
        protocol_accuracy: Protocol (window) accuracy averaged over all iterations.
        stop_reason: "all_learned", "no_improvement" or "views_exhausted".
        category_order: Category indices in introduction order.
        instances: Stored instances of each introduced category, in introduction order.
        protocol_curve: Window accuracy after each iteration.
        learned_curve: Learned categories after each iteration.
        f1_when_learned: Macro F1 of the answers so far each time a category was learned.
    """

    run: int
    iterations: int
    categories: int
    introduced: int
    instances_per_category: float
    f1: float
    accuracy: float
    protocol_accuracy: float
    stop_reason: str
    category_order: tuple[int, ...]
    instances: tuple[int, ...]
    protocol_curve: tuple[float, ...]
    learned_curve: tuple[int, ...]
    f1_when_learned: tuple[float, ...]

    def metrics(self) -> dict:
        """The five figures of the seed's tables, as a JSON-ready dict."""
        return {key: getattr(self, key) for key in METRIC_KEYS}


def _macro_f1(truth: list[int], answers: list[int]) -> float:
    from sklearn.metrics import f1_score

    return float(f1_score(truth, answers, average="macro", zero_division=0))


@dataclass(frozen=True)
class OpenEndedExperiment:
    """One experiment definition: descriptors, labels and the protocol's parameters.

    The same object runs on the local process pool or on Ray; :meth:`run` is a pure function
    of the run index.

    Args:
        X: ``(N, d)`` descriptors, one row per view.
        y: ``(N,)`` category index of each view, in ``[0, C)``.
        threshold: Protocol threshold tau, in (0, 1).
        distance: Distance function of the memory (default Bhattacharyya: with the default
            describer, ``esf-rgb-size``, it learns all 20 restaurant categories in each of the
            10 runs at tau = 0.9, as the command's default does).
        k: K of the memory's k-NN rule.
        patience: Questions without crossing the threshold before the breakpoint.
        views_to_teach: Views stored when a category is introduced.
        seed: Base seed; run ``i`` draws its orders from ``(seed, i)``.
    """

    X: np.ndarray
    y: np.ndarray
    threshold: float = 0.67
    distance: str = "bhattacharyya"
    k: int = 1
    patience: int = 100
    views_to_teach: int = 3
    seed: int = 0

    def __post_init__(self) -> None:
        X = np.asarray(self.X, float)
        y = np.asarray(self.y, int)
        if X.ndim != 2 or y.ndim != 1 or X.shape[0] != y.shape[0] or X.shape[0] == 0:
            raise ExperimentError(
                f"need (N, d) descriptors and N labels, got {X.shape} and {y.shape}"
            )
        if not 0.0 < self.threshold < 1.0:
            raise ExperimentError(f"threshold must be in (0, 1), got {self.threshold!r}")
        distance_spec(self.distance)
        if self.k not in K_CHOICES:
            raise ExperimentError(f"K must be one of {K_CHOICES}, got {self.k!r}")
        if self.patience < 1 or self.views_to_teach < 1:
            raise ExperimentError(
                f"patience and views_to_teach must be >= 1, got {self.patience}, "
                f"{self.views_to_teach}"
            )
        counts = np.bincount(y)
        if y.min() < 0 or np.any(counts <= self.views_to_teach):
            raise ExperimentError(
                f"every category needs more than {self.views_to_teach} views (the taught ones "
                f"plus at least one to ask); view counts per category: {counts.tolist()}"
            )
        object.__setattr__(self, "X", X)
        object.__setattr__(self, "y", y)

    @property
    def n_categories(self) -> int:
        return int(self.y.max()) + 1

    def run(self, run: int) -> TeacherRun:
        """One teaching session, its orders drawn from ``(seed, run)``."""
        rng = np.random.default_rng([self.seed, run])
        order = [int(c) for c in rng.permutation(self.n_categories)]
        unseen = {c: list(rng.permutation(np.flatnonzero(self.y == c))) for c in order}
        memory = InstanceMemory(self.distance, self.k)

        introduced: list[int] = []
        truth: list[int] = []
        answers: list[int] = []
        protocol_curve: list[float] = []
        learned_curve: list[int] = []
        f1_when_learned: list[float] = []
        learned = 0
        stop_reason = "all_learned"

        def introduce(category: int) -> None:
            for _ in range(self.views_to_teach):
                view = unseen[category].pop()
                memory.add(self.X[view], category)
            introduced.append(category)

        introduce(order[0])
        since_intro: list[bool] = []  # right/wrong of each answer since the last introduction
        c = 0
        while True:
            n = len(introduced)
            category = introduced[c]
            c = 0 if c == n - 1 else c + 1
            if not unseen[category]:
                stop_reason = "views_exhausted"
                break
            view = unseen[category].pop()
            answer = int(memory.recognise(self.X[view]).label)
            if answer != category:
                memory.add(self.X[view], category)  # the teacher's correction
            truth.append(category)
            answers.append(answer)
            since_intro.append(answer == category)
            window = since_intro[-3 * n :]
            s = sum(window) / len(window)
            protocol_curve.append(s)
            if s > self.threshold and len(since_intro) >= n:
                learned = n
                learned_curve.append(learned)
                f1_when_learned.append(_macro_f1(truth, answers))
                if n == self.n_categories:
                    break
                introduce(order[n])
                since_intro = []
                c = 0
                continue
            learned_curve.append(learned)
            if len(since_intro) >= self.patience:
                stop_reason = "no_improvement"
                break

        counts = memory.instances_per_category()
        instances = tuple(counts[c] for c in introduced)
        return TeacherRun(
            run=run,
            iterations=len(truth),
            categories=learned,
            introduced=len(introduced),
            instances_per_category=float(np.mean(instances)),
            f1=_macro_f1(truth, answers),
            accuracy=float(np.mean(np.asarray(truth) == np.asarray(answers))),
            protocol_accuracy=float(np.mean(protocol_curve)),
            stop_reason=stop_reason,
            category_order=tuple(order),
            instances=instances,
            protocol_curve=tuple(protocol_curve),
            learned_curve=tuple(learned_curve),
            f1_when_learned=tuple(f1_when_learned),
        )


def average_runs(runs: Sequence[TeacherRun]) -> dict:
    """The average row of the seed's tables: the mean of each metric over the runs."""
    if not runs:
        raise ExperimentError("no runs to average")
    return {key: float(np.mean([getattr(r, key) for r in runs])) for key in METRIC_KEYS}
