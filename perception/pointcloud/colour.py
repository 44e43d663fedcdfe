"""Shape + colour describers: ``good-rgb`` and ``esf-rgb``.

Data flow: a coloured :class:`~perception.pointcloud.base.PointCloud` goes in; the shape
histogram (GOOD or ESF) and an HSV colour histogram of the points come out as one vector for the
k-NN memory of the learning package.

Why: several restaurant categories share one shape and differ only in colour (the four cans, the
mugs), so geometry alone tops out near 0.8 (10-fold 1-NN) however it is binned.

Design:

* **Colour histogram.** Each point's (r, g, b) becomes (h, s, v) ∈ [0, 1)³ with
  v = max, s = (max - min) / max and the usual hexcone hue; the joint histogram has
  ``hue_bins`` × ``saturation_bins`` × ``value_bins`` cells (default 16 × 4 × 4 = 256), indexed
  h-major. HSV rather than RGB because the views are shaded: the hue of a can's label stays put
  while its brightness changes across the surface, and a joint histogram keeps hue and
  saturation together (a dark grey pixel's arbitrary hue lands in the low-saturation cells).
* **Weights.** The shape part is scaled to sum 1 (GOOD sums to 3 by construction, ESF to 1) and
  the colour part to sum ``colour_weight``; the descriptor is their concatenation, so every
  bin-wise distance (χ², L1, KL, ...) adds a shape term and a colour term in a chosen ratio.

Measured (restaurant set, 20 categories × 60 views, stratified 10-fold, 1-NN):

============================  =======  =======
descriptor                    χ²       L1
============================  =======  =======
HSV colour alone              0.973    0.961
GOOD-15 alone                 0.784    0.788
ESF alone                     0.800    0.808
``good-rgb`` (weight 0.6)     0.979    0.976
``good-rgb`` (weight 1.5)     0.988    0.984
``esf-rgb`` (weight 0.6)      1.000    0.991
============================  =======  =======

``esf-rgb`` also scores 1.000 with symmetric KL and Bhattacharyya, for ESF seeds 0 and 1, and
0.996 with K = 3 (χ²). In the few-shot regime of open-ended learning it is weaker (three views
per category: 3-shot 1-NN 0.65), so the open-ended default
(:data:`~perception.pointcloud.base.DEFAULT_CLOUD_DESCRIBER`) is ``esf-rgb-size``
(:mod:`perception.pointcloud.shape_size`), which adds the object's metric extents.
"""

from __future__ import annotations

import numpy as np

from perception.exceptions import InvalidInputError
from perception.pointcloud.base import (
    CloudDescriber,
    PointCloud,
    check_cloud,
    register_cloud_describer,
)
from perception.pointcloud.esf import ESFDescriber
from perception.pointcloud.good import GOODDescriber

DEFAULT_COLOUR_WEIGHT = 0.6


def rgb_to_hsv(rgb: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 RGB -> (N, 3) float HSV, each in [0, 1] (hue 0 = red, 1/3 green, 2/3 blue).

    Grey pixels (max = min) get hue 0 and saturation 0; black gets saturation 0.
    """
    c = rgb.astype(np.float64) / 255.0
    r, g, b = c[:, 0], c[:, 1], c[:, 2]
    v = c.max(axis=1)
    spread = v - c.min(axis=1)
    safe = np.where(spread > 0, spread, 1.0)
    s = np.where(v > 0, spread / np.where(v > 0, v, 1.0), 0.0)
    h = np.where(
        v == r,
        ((g - b) / safe) % 6.0,
        np.where(v == g, (b - r) / safe + 2.0, (r - g) / safe + 4.0),
    )
    h = np.where(spread > 0, h / 6.0, 0.0)
    return np.stack([h, s, v], axis=1)


def hsv_histogram(
    rgb: np.ndarray, hue_bins: int = 16, saturation_bins: int = 4, value_bins: int = 4
) -> np.ndarray:
    """Joint HSV histogram of (N, 3) uint8 colours, normalised to sum 1, h-major order."""
    hsv = rgb_to_hsv(rgb)
    bins = np.array([hue_bins, saturation_bins, value_bins])
    cell = np.minimum((hsv * bins).astype(np.int64), bins - 1)  # h = s = v = 1 -> last cell
    flat = (cell[:, 0] * saturation_bins + cell[:, 1]) * value_bins + cell[:, 2]
    counts = np.bincount(flat, minlength=int(bins.prod())).astype(np.float64)
    return counts / counts.sum()


def _positive_int(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise InvalidInputError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


class ShapeColourDescriber(CloudDescriber):
    """A shape describer's histogram (scaled to sum 1) followed by an HSV colour histogram
    (scaled to sum ``colour_weight``).

    Args:
        shape: the shape describer.
        colour_weight: total mass of the colour part relative to the shape's 1, > 0.
        hue_bins, saturation_bins, value_bins: colour histogram cells per HSV axis, >= 1.

    Raises:
        InvalidInputError: on a bad argument; ``describe`` also when the cloud has no colour.
    """

    def __init__(
        self,
        shape: CloudDescriber,
        colour_weight: float = DEFAULT_COLOUR_WEIGHT,
        hue_bins: int = 16,
        saturation_bins: int = 4,
        value_bins: int = 4,
    ) -> None:
        if not np.isfinite(colour_weight) or colour_weight <= 0:
            raise InvalidInputError(f"colour_weight must be finite and > 0, got {colour_weight}")
        self.shape = shape
        self.colour_weight = float(colour_weight)
        self.hue_bins = _positive_int("hue_bins", hue_bins)
        self.saturation_bins = _positive_int("saturation_bins", saturation_bins)
        self.value_bins = _positive_int("value_bins", value_bins)

    @property
    def length(self) -> int:
        return self.shape.length + self.hue_bins * self.saturation_bins * self.value_bins

    def describe(self, cloud: PointCloud) -> np.ndarray:
        _, rgb = check_cloud(cloud, min_points=1)
        if rgb is None:
            raise InvalidInputError(f"{self.name} needs a coloured cloud (PointCloud.rgb is None)")
        shape = self.shape.describe(cloud)
        total = shape.sum()
        shape = shape / total if total > 0 else shape
        colour = hsv_histogram(rgb, self.hue_bins, self.saturation_bins, self.value_bins)
        return np.concatenate([shape, self.colour_weight * colour])


@register_cloud_describer("good-rgb")
class GOODRGBDescriber(ShapeColourDescriber):
    """GOOD (``n_bins``, ``threshold``) + HSV colour; see :class:`ShapeColourDescriber`."""

    def __init__(
        self,
        n_bins: int = 15,
        threshold: float = 0.0015,
        colour_weight: float = DEFAULT_COLOUR_WEIGHT,
        hue_bins: int = 16,
        saturation_bins: int = 4,
        value_bins: int = 4,
    ) -> None:
        super().__init__(
            GOODDescriber(n_bins, threshold), colour_weight, hue_bins, saturation_bins, value_bins
        )


@register_cloud_describer("esf-rgb")
class ESFRGBDescriber(ShapeColourDescriber):
    """ESF (``seed``) + HSV colour; see :class:`ShapeColourDescriber`."""

    def __init__(
        self,
        seed: int = 0,
        colour_weight: float = DEFAULT_COLOUR_WEIGHT,
        hue_bins: int = 16,
        saturation_bins: int = 4,
        value_bins: int = 4,
    ) -> None:
        super().__init__(ESFDescriber(seed), colour_weight, hue_bins, saturation_bins, value_bins)
