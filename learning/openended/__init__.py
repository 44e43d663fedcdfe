"""Open-ended category learning (seed 001): distances, instance-based k-NN memory, datasets,
offline cross-validation and the simulated teacher.

It sees descriptors (1-D arrays) and category labels only; the experiments in
``cell.experiments`` read the views and describe them through perception's describers.
"""

from learning.openended.dataset import DEFAULT_CACHE, ViewIndex, open_dataset
from learning.openended.distances import (
    DISTANCE_NAMES,
    EPSILON,
    DistanceSpec,
    distance,
    distance_matrix,
    distance_spec,
    iter_distances,
    register_distance,
)
from learning.openended.evaluation import CVResult, cross_validate, fold_indices
from learning.openended.knn import K_CHOICES, InstanceMemory, Recognition, as_pdf
from learning.openended.pools import BACKENDS, ray_available, run_parallel
from learning.openended.teacher import THRESHOLDS, OpenEndedExperiment, TeacherRun, average_runs

__all__ = [
    "BACKENDS",
    "DEFAULT_CACHE",
    "DISTANCE_NAMES",
    "EPSILON",
    "K_CHOICES",
    "THRESHOLDS",
    "CVResult",
    "DistanceSpec",
    "InstanceMemory",
    "OpenEndedExperiment",
    "Recognition",
    "TeacherRun",
    "ViewIndex",
    "as_pdf",
    "average_runs",
    "cross_validate",
    "distance",
    "distance_matrix",
    "distance_spec",
    "fold_indices",
    "iter_distances",
    "open_dataset",
    "ray_available",
    "register_distance",
    "run_parallel",
]
