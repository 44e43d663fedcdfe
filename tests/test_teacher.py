"""The simulated teacher (seed 001 Fig. 13) on synthetic descriptors, and the run pool."""

import os

import numpy as np
import pytest

from learning.exceptions import ExperimentError, UnknownDistanceError
from learning.openended.pools import ray_available, run_parallel
from learning.openended.teacher import OpenEndedExperiment, average_runs


def _separable(categories=8, views=20, d=40, seed=0):
    """Each category puts its mass in its own block of bins: perfectly separable."""
    rng = np.random.default_rng(seed)
    block = d // categories
    X, y = [], []
    for c in range(categories):
        for _ in range(views):
            x = rng.random(d) * 0.01
            x[c * block : (c + 1) * block] += rng.random(block) + 0.5
            X.append(x)
            y.append(c)
    return np.array(X), np.array(y)


def test_learns_every_separable_category_with_the_taught_views_only():
    X, y = _separable()
    experiment = OpenEndedExperiment(X, y, threshold=0.9, distance="chiSquared", k=1)
    run = experiment.run(0)
    assert run.stop_reason == "all_learned"
    assert run.categories == 8 == run.introduced
    assert run.instances_per_category == 3.0  # three taught, never corrected
    assert run.f1 == 1.0 and run.accuracy == 1.0
    assert run.protocol_accuracy == 1.0
    # every answer is right, so category n is learned after exactly n questions
    assert run.iterations == sum(range(1, 9))
    assert run.learned_curve[-1] == 8 and len(run.protocol_curve) == run.iterations
    assert len(run.f1_when_learned) == 8
    assert sorted(run.category_order) == list(range(8))


def test_runs_are_seeded_by_their_index():
    X, y = _separable()
    experiment = OpenEndedExperiment(X, y, threshold=0.67, distance="cosine", seed=3)
    assert experiment.run(1) == experiment.run(1)
    assert experiment.run(1).category_order != experiment.run(2).category_order


def test_indistinguishable_categories_hit_the_breakpoint():
    # Every view of categories 0 and 1 is one and the same vector: whichever is introduced
    # second is always answered as the first (a tie goes to the earlier-learned category): every
    # n-th answer is wrong, the window accuracy never exceeds 0.8 once the second is in, and
    # the teacher gives up after `patience` questions.
    X, y = _separable(categories=3, views=60)
    X[(y == 0) | (y == 1)] = X[0]
    experiment = OpenEndedExperiment(X, y, threshold=0.9, distance="euclidean", patience=30)
    runs = [experiment.run(i) for i in range(4)]
    for run in runs:
        assert run.stop_reason == "no_improvement"
        assert run.categories < 4
        assert run.introduced == run.categories + 1
        assert run.f1 < 1.0
        # corrections store the wrongly answered views
        assert max(run.instances) > 3


def test_average_row_has_the_seed_columns():
    X, y = _separable(categories=4, views=10)
    runs = [OpenEndedExperiment(X, y).run(i) for i in range(3)]
    average = average_runs(runs)
    assert set(average) == {
        "iterations",
        "categories",
        "instances_per_category",
        "f1",
        "protocol_accuracy",
    }
    assert average["iterations"] == pytest.approx(np.mean([r.iterations for r in runs]))
    assert set(runs[0].metrics()) == set(average)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"threshold": 1.0}, "threshold"),
        ({"threshold": 0.0}, "threshold"),
        ({"k": 2}, "K must be"),
        ({"patience": 0}, "patience"),
        ({"views_to_teach": 0}, "views_to_teach"),
    ],
)
def test_bad_parameters(kwargs, match):
    X, y = _separable(categories=2, views=5)
    with pytest.raises(ExperimentError, match=match):
        OpenEndedExperiment(X, y, **kwargs)


def test_too_few_views_and_bad_shapes():
    X, y = _separable(categories=2, views=3)
    with pytest.raises(ExperimentError, match="more than 3 views"):
        OpenEndedExperiment(X, y)
    with pytest.raises(ExperimentError, match="descriptors and N labels"):
        OpenEndedExperiment(X, y[:-1])
    with pytest.raises(UnknownDistanceError):
        OpenEndedExperiment(*_separable(categories=2, views=5), distance="l1")


def test_process_pool_gives_the_same_runs_in_order():
    X, y = _separable(categories=4, views=10)
    experiment = OpenEndedExperiment(X, y, threshold=0.7)
    serial = [experiment.run(i) for i in range(3)]
    assert run_parallel(experiment.run, range(3), workers=2) == serial
    assert run_parallel(experiment.run, range(3), workers=1) == serial


def test_pool_arguments():
    with pytest.raises(ExperimentError, match="unknown backend"):
        run_parallel(abs, [1], backend="dask")
    with pytest.raises(ExperimentError, match="workers"):
        run_parallel(abs, [1], workers=0)
    if not ray_available():
        with pytest.raises(ExperimentError, match="ray"):
            run_parallel(abs, [1], backend="ray")


@pytest.mark.skipif(
    os.environ.get("ROBOT_CELL_TEST_RAY") == "0",
    reason="ROBOT_CELL_TEST_RAY=0: skip the Ray start-up (~10-15 s on 2 cores)",
)
def test_ray_backend_gives_the_same_runs_in_order():
    # The same experiment definition (a bound method of a frozen dataclass of arrays) goes to
    # Ray's workers unchanged; the results match the serial runs and keep the order.
    ray = pytest.importorskip("ray")
    X, y = _separable(categories=4, views=10)
    experiment = OpenEndedExperiment(X, y, threshold=0.7)
    serial = [experiment.run(i) for i in range(3)]
    started_here = not ray.is_initialized()
    try:
        assert run_parallel(experiment.run, range(3), workers=2, backend="ray") == serial
    finally:
        if started_here:  # no Ray cluster left running for the rest of the suite
            ray.shutdown()
