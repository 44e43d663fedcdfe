"""Key atoms and ``ne`` predicates of a label image (seed 000, §III-A, Table I, Algorithm 1).

Where it sits: :mod:`perception.quantize` (a label image, 0 = background, 1..64 = colour labels)
-> here (key atoms with their predicates) -> :mod:`perception.mln` (formulas, weights, matching).

Each 4-connected segment of one colour label is a *key atom*. ``ne(a, b)`` holds when a segment
of label a touches (shares a pixel edge with) a segment of label b, the background (label 0,
outside the object) included. The formula of a key atom is the conjunction of its ``ne``
predicates (Table I).

Algorithm 1 samples every neighbour relation once: rather than walking each segment's contour
and looking at its neighbours (which visits ``ne(1,2)`` from segment 1 and again ``ne(2,1)`` from
segment 2), all pixel edges between different segments are collected in one vectorised pass and
reduced to the set of unordered segment pairs; each pair is then handed to both of its key atoms.
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

from perception.exceptions import InvalidInputError

__all__ = [
    "KeyAtom",
    "format_predicates",
    "key_atoms",
    "neighbour_pairs",
    "segment_atoms",
    "segment_image",
]


class KeyAtom(NamedTuple):
    """One connected segment of one colour label.

    Attributes:
        segment: Segment id in the segment image (1..S).
        label: Colour label 1..64.
        neighbours: Labels of the touching segments, ascending with the background (0) last;
            each label once.
        area_px: Area [px].
        centroid_px: Mean (u, v) of its pixels [px].
    """

    segment: int
    label: int
    neighbours: tuple[int, ...]
    area_px: int
    centroid_px: tuple[float, float]

    def predicates(self) -> list[str]:
        """``["ne(a,b)", ...]`` for this key atom, in neighbour order."""
        return [f"ne({self.label},{b})" for b in self.neighbours]


def _check_labels(labels: np.ndarray) -> np.ndarray:
    labels = np.asarray(labels)
    if labels.ndim != 2 or min(labels.shape) < 1:
        raise InvalidInputError(f"label image: expected a 2-D array, got shape {labels.shape}")
    if not np.issubdtype(labels.dtype, np.integer):
        raise InvalidInputError(f"label image: expected integer labels, got {labels.dtype}")
    if labels.min() < 0:
        raise InvalidInputError(f"label image: labels must be >= 0, min is {labels.min()}")
    return labels.astype(np.int32)


def _segments(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """4-connected components of every non-zero label: segment image and label of each id."""
    segments = np.zeros(labels.shape, np.int32)
    seg_labels = [0]
    for value in np.unique(labels):
        if value == 0:
            continue
        n, comp = cv2.connectedComponents((labels == value).astype(np.uint8), connectivity=4)
        if n <= 1:
            continue
        inside = comp > 0
        segments[inside] = comp[inside] + (len(seg_labels) - 1)
        seg_labels.extend([int(value)] * (n - 1))
    return segments, np.asarray(seg_labels, np.int32)


def _edges(segments: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every pixel edge between two different segments (image border = background 0)."""
    padded = np.pad(segments, 1, constant_values=0)
    a = np.concatenate([padded[:, :-1].ravel(), padded[:-1, :].ravel()])
    b = np.concatenate([padded[:, 1:].ravel(), padded[1:, :].ravel()])
    keep = a != b
    return a[keep], b[keep]


def neighbour_pairs(segments: np.ndarray) -> dict[tuple[int, int], int]:
    """Unordered pairs (i < j) of touching segments with the length of their common border [px].

    Segment 0 is the background. Each relation appears once (Algorithm 1).
    """
    a, b = _edges(segments)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    n = int(segments.max()) + 1
    keys, counts = np.unique(lo.astype(np.int64) * n + hi, return_counts=True)
    return {(int(k // n), int(k % n)): int(c) for k, c in zip(keys, counts, strict=False)}


def segment_image(labels: np.ndarray, min_segment_px: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Segments of a label image, small ones merged into their longest-bordering neighbour.

    A segment under ``min_segment_px`` (quantisation speckle at a colour boundary) takes the
    label of the non-background neighbour it shares the longest border with; one that touches
    only the background becomes background.

    Returns:
        (segment image (H, W) int32 with 0 = background, label of each segment id).
    """
    labels = _check_labels(labels).copy()
    for _ in range(4):
        segments, seg_labels = _segments(labels)
        if min_segment_px <= 0:
            return segments, seg_labels
        areas = np.bincount(segments.ravel(), minlength=len(seg_labels))
        small = np.nonzero(areas < min_segment_px)[0]
        small = small[small > 0]
        if small.size == 0:
            return segments, seg_labels
        best: dict[int, tuple[int, int]] = {}  # small segment -> (border length, neighbour)
        for (i, j), length in neighbour_pairs(segments).items():
            for s, other in ((i, j), (j, i)):
                if s > 0 and areas[s] < min_segment_px and other > 0:
                    # prefer big neighbours so two speckles do not swap labels
                    score = (length, areas[other])
                    if s not in best or score > best[s][0]:
                        best[s] = (score, other)
        new_label = seg_labels.copy()
        for s in small:
            new_label[s] = seg_labels[best[s][1]] if s in best else 0
        labels = new_label[segments]
    return _segments(labels)


def key_atoms(labels: np.ndarray, min_segment_px: int = 0) -> list[KeyAtom]:
    """Key atoms of a label image with their ``ne`` predicates (Algorithm 1).

    Args:
        labels: (H, W) integer labels, 0 = background.
        min_segment_px: Segments smaller than this are merged first (see :func:`segment_image`).

    Returns:
        Key atoms ordered by label, then by segment id (row-major order of first pixels).
    """
    return segment_atoms(labels, min_segment_px)[0]


def segment_atoms(labels: np.ndarray, min_segment_px: int = 0) -> tuple[list[KeyAtom], np.ndarray]:
    """:func:`key_atoms` plus the segment image their ``segment`` ids refer to."""
    segments, seg_labels = segment_image(labels, min_segment_px)
    n = len(seg_labels)
    neighbours: list[set[int]] = [set() for _ in range(n)]
    for i, j in neighbour_pairs(segments):
        # sampled once, given to both key atoms (the background is no key atom)
        if i > 0:
            neighbours[i].add(int(seg_labels[j]))
        if j > 0:
            neighbours[j].add(int(seg_labels[i]))
    flat = segments.ravel()
    areas = np.bincount(flat, minlength=n)
    h, w = segments.shape
    vv, uu = np.divmod(np.arange(flat.size), w)
    su = np.bincount(flat, weights=uu, minlength=n)
    sv = np.bincount(flat, weights=vv, minlength=n)
    atoms = []
    for s in range(1, n):
        if areas[s] == 0:
            continue
        own = int(seg_labels[s])
        nb = sorted(b for b in neighbours[s] if b != 0 and b != own)
        if 0 in neighbours[s]:
            nb.append(0)
        atoms.append(
            KeyAtom(
                segment=s,
                label=own,
                neighbours=tuple(nb),
                area_px=int(areas[s]),
                centroid_px=(float(su[s] / areas[s]), float(sv[s] / areas[s])),
            )
        )
    atoms.sort(key=lambda a: (a.label, a.segment))
    return atoms, segments


def format_predicates(atoms: list[KeyAtom]) -> list[str]:
    """All predicates of the key atoms, key atom by key atom: ``["ne(1,2)", "ne(1,3)", ...]``."""
    return [p for atom in atoms for p in atom.predicates()]
