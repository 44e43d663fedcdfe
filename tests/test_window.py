"""Window accuracy and the learning switch (seed 000 §V)."""

from __future__ import annotations

import pytest

from learning.exceptions import RotationInputError
from learning.rotation import WindowAccuracy


def test_learning_stops_at_95_percent_of_a_full_window_and_resumes_below():
    w = WindowAccuracy(size=20, stop_at=0.95)
    states = [w.add(True) for _ in range(19)]
    assert all(s.learning for s in states)  # 100 % but not a full window yet
    s = w.add(True)
    assert s.full and s.accuracy == 1.0 and not s.learning
    s = w.add(False)  # 19/20 = 0.95: still converged
    assert s.accuracy == pytest.approx(0.95) and not s.learning
    s = w.add(False)  # 18/20 = 0.90: learning resumes
    assert s.accuracy == pytest.approx(0.90) and s.learning
    for _ in range(2):
        s = w.add(True)
    assert s.accuracy == pytest.approx(0.90)  # the two failures are still in the window
    for _ in range(20):
        s = w.add(True)
    assert not s.learning and s.accuracy == 1.0


def test_window_slides_over_the_last_parts():
    w = WindowAccuracy(size=4)
    for outcome in (False, False, True, True, True, True):
        s = w.add(outcome)
    assert s.accuracy == 1.0
    assert w.history() == [True, True, True, True]


def test_history_resumes_a_run():
    w = WindowAccuracy(size=3, stop_at=0.6, history=[True, True, False])
    assert w.accuracy == pytest.approx(2 / 3) and not w.learning


@pytest.mark.parametrize("size", [0, -1, 2.5, True])
def test_bad_size(size):
    with pytest.raises(RotationInputError):
        WindowAccuracy(size=size)


@pytest.mark.parametrize("stop_at", [0.0, 1.5, -0.1])
def test_bad_threshold(stop_at):
    with pytest.raises(RotationInputError):
        WindowAccuracy(stop_at=stop_at)
