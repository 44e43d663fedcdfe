"""Window accuracy and the learning switch of seed 000, §V.

Where it sits: the MLN learner feeds it camera 2's verdict on every part's FIRST placement
(self-judged: the cell never sees ground truth when it decides; retries, which camera 2 helps,
do not count); the experiments feed a second one the ground-truth outcome to score. Accuracy is the
share of successes over the last ``size`` parts. Learning stops once that share reaches ``stop_at``
over a full window and resumes as soon as it drops below."""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from typing import NamedTuple

from learning.exceptions import RotationInputError

__all__ = ["WindowAccuracy", "WindowState"]


class WindowState(NamedTuple):
    """The window after one more outcome.

    Attributes:
        accuracy: Successes / parts over the window (parts seen so far while not full).
        full: The window holds ``size`` parts.
        learning: Whether learning is on for the next part.
    """

    accuracy: float
    full: bool
    learning: bool


class WindowAccuracy:
    """Sliding-window accuracy with the learning on/off rule.

    Args:
        size: Parts in the window (seed 000: 100).
        stop_at: Accuracy at or above which learning stops (seed 000: 0.95).
        history: Earlier outcomes, oldest first (a resumed run).

    Raises:
        RotationInputError: ``size < 1`` or ``stop_at`` outside (0, 1].
    """

    def __init__(self, size: int = 100, stop_at: float = 0.95, history: Iterable = ()) -> None:
        if not isinstance(size, int) or isinstance(size, bool) or size < 1:
            raise RotationInputError(f"window size must be an integer >= 1, got {size!r}")
        if not 0.0 < float(stop_at) <= 1.0:
            raise RotationInputError(f"stop_at must be in (0, 1], got {stop_at!r}")
        self.size = size
        self.stop_at = float(stop_at)
        self.outcomes: deque[bool] = deque(maxlen=size)
        self.learning = True
        for outcome in history:
            self.add(outcome)

    @property
    def accuracy(self) -> float:
        return sum(self.outcomes) / len(self.outcomes) if self.outcomes else 0.0

    @property
    def full(self) -> bool:
        return len(self.outcomes) == self.size

    def add(self, success: bool) -> WindowState:
        """One more part's outcome; returns the window's state after it."""
        self.outcomes.append(bool(success))
        accuracy = self.accuracy
        # Converged only over a full window: 10 lucky first parts are not convergence.
        self.learning = not (self.full and accuracy >= self.stop_at)
        return WindowState(accuracy, self.full, self.learning)

    def history(self) -> list[bool]:
        return list(self.outcomes)
