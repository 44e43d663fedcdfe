"""Pure functions of images and point clouds: segmentation, descriptors, 2-D and 3-D baselines.

Arrays go in, descriptors come out. It never imports pybullet or cell.
"""

from perception.exceptions import InvalidInputError, PerceptionError

__all__ = ["InvalidInputError", "PerceptionError"]
