"""Decisions from descriptors: rotation memory and inference, open-ended k-NN memory, teacher.

It sees descriptors only, through perception's public interface; never pybullet, cell or
simulator ground truth.
"""

from learning.exceptions import LearningError

__all__ = ["LearningError"]
