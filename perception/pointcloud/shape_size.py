"""Shape + colour + size describer: ``esf-rgb-size``, the open-ended default.

Data flow: a coloured :class:`~perception.pointcloud.base.PointCloud` goes in; the ``esf-rgb``
vector (ESF shape histogram + HSV colour histogram, :mod:`perception.pointcloud.colour`) and a
soft histogram of the object's metric extents come out as one vector for the k-NN memory of the
learning package.

Why: ESF (like GOOD) is scale-free, yet several restaurant categories differ mostly in size
(cup and bowl, classicBowl and soupbowl, knife and fork and spoon). With many stored views
per category that does not matter (``esf-rgb`` scores 1.000 in 10-fold 1-NN), but in the
few-shot regime of open-ended learning (three taught views per new category) 1-NN with
``esf-rgb`` answers only ~0.61 of unseen views right. The size block raises that to ~0.8, which
is what the simulated teacher at tau = 0.9 needs.

Design of the size block (:func:`extent_histogram`):

* **Extents.** The points are centred and rotated into their PCA frame (eigenvectors of the
  covariance, largest variance first); along each axis the extent is the 98th minus the 2nd
  percentile of the coordinates [m]. Percentiles make it insensitive to a few stray points and
  independent of the point count (density); the PCA frame makes it invariant to rigid motions.
* **Soft log-size histogram.** Each of the three extents :math:`e_j` becomes a 1-D histogram
  over ``size_bins`` centres :math:`c_i` evenly spaced in :math:`\\ln e` on
  [:data:`SIZE_RANGE_M`]: :math:`h_{ji} \\propto \\exp(-\\tfrac12 ((\\ln e_j - c_i)/\\Delta)^2)`
  with :math:`\\Delta` the centre spacing, each summing to 1/3. A Gaussian kernel rather than
  hard bins so that a size near a bin edge still matches its neighbours (bin-wise distances
  such as chi-squared or Bhattacharyya then fall smoothly with the size ratio); log spacing
  because size errors of partial views are relative. Extents outside the range count as its
  end. The width (one spacing, ~24 % in size for 16 bins) was chosen on the restaurant set: a
  sharper kernel (32 bins, same sigma in bins) helps the teacher no more but costs 10-fold
  accuracy (0.994), because a category's extents vary with the viewpoint.
* **Weights.** Shape part sums to 1, colour part to ``colour_weight``, size part to
  ``size_weight``; the memory normalises the whole vector, so these are the blocks' shares.

Measured on the restaurant set (20 categories x 60 views; ESF seed 0; 1-NN):

=====================================  ==========  =====================  ====================
descriptor                             10-fold     tau = 0.9, 10 runs     3-shot 1-NN
                                       (Bhatt.)    (categories, inst.)    (chi-squared)
=====================================  ==========  =====================  ====================
``esf-rgb`` (colour 0.6)               1.000       19.9, 5.12             0.65
``esf-rgb-size`` (0.9, size 0.75)      1.000       20.0 (every run), 4.7  0.80
=====================================  ==========  =====================  ====================

(Bhattacharyya, the command's default distance; with chi-squared the 10-fold accuracy is
0.998 and tau = 0.9 also learns all 20 categories in each of the 10 runs.) Other colour
encodings (soft 24-bin hue, chromaticity, ignoring grey points, brightness-normalised HSV, a
brightness histogram) did not beat the 16 x 4 x 4 HSV histogram in few-shot recognition: the
views of one category differ widely in colour, so few-shot errors are dominated by that.
"""

from __future__ import annotations

import numpy as np

from perception.exceptions import InvalidInputError
from perception.pointcloud.base import PointCloud, check_cloud, register_cloud_describer
from perception.pointcloud.colour import ShapeColourDescriber, _positive_int
from perception.pointcloud.esf import ESFDescriber

__all__ = ["SIZE_RANGE_M", "ESFRGBSizeDescriber", "extent_histogram", "pca_extents"]

SIZE_RANGE_M = (0.008, 0.35)  # [m] first and last log-size centre: a fork's width to a plate
EXTENT_PERCENTILES = (2.0, 98.0)
DEFAULT_SIZE_WEIGHT = 0.75
DEFAULT_SIZE_BINS = 16
DEFAULT_SIZE_COLOUR_WEIGHT = 0.9


def pca_extents(xyz: np.ndarray) -> np.ndarray:
    """(3,) extents [m] of an (N, 3) cloud along its principal axes, largest variance first.

    Each extent is the 98th minus the 2nd percentile of the centred points' coordinates on that
    axis, so it does not depend on a rigid motion, on a few outliers or on the point density.
    """
    centred = xyz - xyz.mean(axis=0)
    _, axes = np.linalg.eigh(centred.T @ centred)  # eigenvalues ascending
    projected = centred @ axes[:, ::-1]
    low, high = np.percentile(projected, EXTENT_PERCENTILES, axis=0)
    return high - low


def extent_histogram(xyz: np.ndarray, bins: int = DEFAULT_SIZE_BINS) -> np.ndarray:
    """Soft log-size histogram of the three PCA extents: (3 * bins,), sums to 1.

    Block j (extent j, largest variance first) is a Gaussian kernel of width one centre
    spacing around ln(extent_j), sampled at ``bins`` centres evenly spaced in ln(size) over
    :data:`SIZE_RANGE_M` and scaled to sum 1/3. Extents outside the range count as its end.
    """
    log_low, log_high = np.log(SIZE_RANGE_M)
    centres = np.linspace(log_low, log_high, bins)
    spacing = (log_high - log_low) / max(bins - 1, 1)
    log_extent = np.log(np.clip(pca_extents(xyz), *SIZE_RANGE_M))
    z = (log_extent[:, None] - centres[None, :]) / spacing
    kernel = np.exp(-0.5 * z * z)  # the nearest centre is within half a spacing: never all 0
    kernel /= 3.0 * kernel.sum(axis=1, keepdims=True)
    return kernel.ravel()


@register_cloud_describer("esf-rgb-size")
class ESFRGBSizeDescriber(ShapeColourDescriber):
    """ESF (``seed``) + HSV colour + soft log-size histogram of the PCA extents.

    Args:
        seed: ESF's sampling seed.
        colour_weight: Mass of the colour part (shape part: 1), > 0.
        size_weight: Mass of the size part, > 0.
        size_bins: Log-size centres per extent, >= 2.
        hue_bins, saturation_bins, value_bins: Colour histogram cells per HSV axis, >= 1.

    Raises:
        InvalidInputError: on a bad argument; ``describe`` also when the cloud has no colour.
    """

    def __init__(
        self,
        seed: int = 0,
        colour_weight: float = DEFAULT_SIZE_COLOUR_WEIGHT,
        size_weight: float = DEFAULT_SIZE_WEIGHT,
        size_bins: int = DEFAULT_SIZE_BINS,
        hue_bins: int = 16,
        saturation_bins: int = 4,
        value_bins: int = 4,
    ) -> None:
        super().__init__(ESFDescriber(seed), colour_weight, hue_bins, saturation_bins, value_bins)
        if not np.isfinite(size_weight) or size_weight <= 0:
            raise InvalidInputError(f"size_weight must be finite and > 0, got {size_weight}")
        self.size_weight = float(size_weight)
        self.size_bins = _positive_int("size_bins", size_bins)
        if self.size_bins < 2:
            raise InvalidInputError(f"size_bins must be >= 2, got {size_bins}")

    @property
    def length(self) -> int:
        return super().length + 3 * self.size_bins

    def describe(self, cloud: PointCloud) -> np.ndarray:
        shape_colour = super().describe(cloud)
        xyz, _ = check_cloud(cloud)
        size = extent_histogram(xyz, self.size_bins)
        return np.concatenate([shape_colour, self.size_weight * size])
