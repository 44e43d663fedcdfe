"""Colour quantisation: 4 levels per RGB channel give the colour labels 1..64 (0 = background).

Where it sits: :mod:`perception.segmentation` (object mask, colour-corrected RGB) -> here (a label
image) -> :mod:`perception.predicates` (key atoms and ``ne`` predicates). Seed 000, §III-A: "RGB
features are classified into 4 parts for each channel through K-means clustering, so the max size
N of feature S is 64".

How the palette is fitted. A :class:`Palette` holds, per channel, the 3 thresholds between its
4 levels; the label of a pixel is ``1 + 16 l_r + 4 l_g + l_b``. Two palettes are offered:

* ``GLOBAL_PALETTE`` (the default of the MLN describer): one fixed palette shared by every image,
  4 equal levels per channel (thresholds 64, 128, 192). This is what 1-D k-means with 4 centres
  converges to on uniformly spread channel values, and it is the reproducible choice: label 22
  means the same colour in every descriptor, which matching by *shared predicates* (eq. 7-8)
  needs. Colours are photometrically corrected against the empty scene before quantisation
  (:class:`perception.segmentation.Background`), so a fixed palette stays valid under changing
  light.
* :func:`fit_palette`: 1-D k-means (4 centres) per channel, fitted once per series on the
  object's pixels of all its frames, closer to the seed's wording. Its levels are sorted, so
  label l means "the l-th darkest level of each channel of *this* series"; labels of two series
  are only comparable when their palettes agree, which is why it is not the default.
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

from perception.exceptions import InvalidInputError

__all__ = ["GLOBAL_PALETTE", "LEVELS", "N_LABELS", "Palette", "fit_palette", "label_image"]

LEVELS = 4  # levels per RGB channel
N_LABELS = LEVELS**3  # colour labels 1..64; 0 is the background


class Palette(NamedTuple):
    """Per-channel thresholds between the 4 levels.

    Attributes:
        edges: ((r1, r2, r3), (g1, g2, g3), (b1, b2, b3)) ascending thresholds [8-bit levels].
    """

    edges: tuple[tuple[float, float, float], ...]

    def levels(self, rgb: np.ndarray) -> np.ndarray:
        """Per-channel level 0..3 of every colour, shape (..., 3)."""
        rgb = np.asarray(rgb, dtype=np.float32)
        out = np.empty(rgb.shape, dtype=np.int32)
        for c in range(3):
            out[..., c] = np.searchsorted(
                np.asarray(self.edges[c], np.float32), rgb[..., c], "right"
            )
        return out

    def labels(self, rgb: np.ndarray) -> np.ndarray:
        """Colour label 1..64 of every colour, shape (...)."""
        lv = self.levels(rgb)
        return 1 + LEVELS * LEVELS * lv[..., 0] + LEVELS * lv[..., 1] + lv[..., 2]

    def to_dict(self) -> dict:
        return {"edges": [list(map(float, e)) for e in self.edges]}

    @classmethod
    def from_dict(cls, d: dict) -> Palette:
        edges = tuple(tuple(float(x) for x in e) for e in d["edges"])
        if len(edges) != 3 or any(len(e) != LEVELS - 1 for e in edges):
            raise InvalidInputError(f"palette edges: expected 3 x {LEVELS - 1}, got {d['edges']}")
        return cls(edges)


GLOBAL_PALETTE = Palette(((64.0, 128.0, 192.0),) * 3)


def fit_palette(pixels: np.ndarray, seed: int = 0) -> Palette:
    """1-D k-means with 4 centres on each channel; thresholds are midpoints of sorted centres.

    Args:
        pixels: (N, 3) colours, N >= 4.
        seed: Seed of k-means' initialisation (OpenCV's RNG), for reproducibility.
    """
    pixels = np.asarray(pixels, dtype=np.float32).reshape(-1, 3)
    if pixels.shape[0] < LEVELS:
        raise InvalidInputError(f"fit_palette needs >= {LEVELS} pixels, got {pixels.shape[0]}")
    cv2.setRNGSeed(int(seed))
    edges = []
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.1)
    for c in range(3):
        channel = np.ascontiguousarray(pixels[:, c : c + 1])
        if float(channel.max() - channel.min()) < 1e-3:
            v = float(channel[0, 0])
            edges.append((v + 1.0, v + 2.0, v + 3.0))
            continue
        _, _, centres = cv2.kmeans(channel, LEVELS, None, criteria, 3, cv2.KMEANS_PP_CENTERS)
        centres = np.sort(centres.ravel())
        edges.append(tuple(float(x) for x in 0.5 * (centres[1:] + centres[:-1])))
    return Palette(tuple(edges))


def label_image(rgb: np.ndarray, mask: np.ndarray, palette: Palette = GLOBAL_PALETTE) -> np.ndarray:
    """Quantise the object's pixels; everything outside ``mask`` is background label 0.

    Args:
        rgb: (H, W, 3) colours.
        mask: (H, W) bool object pixels.
        palette: The palette.

    Returns:
        (H, W) int32 labels, 0 outside the mask and 1..64 inside.
    """
    if rgb.shape[:2] != mask.shape:
        raise InvalidInputError(f"rgb shape {rgb.shape} and mask shape {mask.shape} differ")
    labels = np.zeros(mask.shape, dtype=np.int32)
    labels[mask] = palette.labels(rgb[mask])
    return labels


def merge_similar(
    labels: np.ndarray,
    rgb: np.ndarray,
    palette: Palette = GLOBAL_PALETTE,
    tolerance: float = 20.0,
    min_segment_px: int = 0,
) -> np.ndarray:
    """Undo splits of one colour by a palette threshold: merge touching look-alike segments.

    A fixed threshold that runs through a uniform colour (a face at 192 +- noise) cuts it into
    two labels. Touching segments whose mean colours are closer than ``tolerance`` are merged
    (union-find over the neighbour relations) and the merged segment takes the label of its
    mean colour. A real colour edge survives: the two sides of a palette threshold crossed by
    a real edge or a gradient differ by about one level (64) in mean colour.

    Args:
        labels: (H, W) labels from :func:`label_image`.
        rgb: (H, W, 3) colours the labels came from.
        palette: The palette that relabels merged segments.
        tolerance: Largest mean-colour distance of merged neighbours [8-bit levels].
        min_segment_px: Speckle size merged first (:func:`perception.predicates.segment_image`).

    Returns:
        (H, W) int32 labels.
    """
    from perception.predicates import neighbour_pairs, segment_image

    segments, seg_labels = segment_image(labels, min_segment_px)
    n = len(seg_labels)
    if n <= 2:
        return np.where(segments > 0, seg_labels[segments], 0).astype(np.int32)
    flat = segments.ravel()
    counts = np.bincount(flat, minlength=n).astype(np.float64)
    colours = rgb.reshape(-1, 3).astype(np.float64)
    sums = np.stack([np.bincount(flat, weights=colours[:, c], minlength=n) for c in range(3)], 1)
    means = sums / np.maximum(counts, 1.0)[:, None]
    parent = list(range(n))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j in neighbour_pairs(segments):
        if i > 0 and j > 0 and np.linalg.norm(means[i] - means[j]) < tolerance:
            parent[root(i)] = root(j)
    roots = np.array([root(i) for i in range(n)])
    group_sums = np.zeros((n, 3))
    group_counts = np.zeros(n)
    np.add.at(group_sums, roots, sums)
    np.add.at(group_counts, roots, counts)
    group_labels = palette.labels(group_sums / np.maximum(group_counts, 1.0)[:, None])
    new = group_labels[roots]
    new[0] = 0
    return new[segments].astype(np.int32)
