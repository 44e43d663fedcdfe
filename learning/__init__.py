"""Decisions from descriptors: rotation memory and inference, open-ended k-NN memory, teacher.

It sees descriptors only, through perception's public interface; never pybullet, cell or
simulator ground truth.
"""

from learning.exceptions import LearningError
from learning.openended import (
    DISTANCE_NAMES,
    InstanceMemory,
    OpenEndedExperiment,
    cross_validate,
    distance,
    open_dataset,
)

__all__ = [
    "LearningError",
    "DISTANCE_NAMES",
    "InstanceMemory",
    "OpenEndedExperiment",
    "cross_validate",
    "distance",
    "open_dataset",
]
