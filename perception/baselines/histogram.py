"""Colour-histogram baseline: the joint RGB histogram of the object's colour-corrected pixels.

Where it sits: :func:`perception.segmentation.segment_series` (object pixels, colour corrected
against the empty scene) -> a normalised ``bins^3`` histogram over the genuine frame -> histogram
intersection ``sum_b min(h_q(b), h_c(b))`` in [0, 1] as similarity. Rotation and scale invariant
by construction, blind to layout; the cell's first perception before the MLN descriptor.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from perception.base import FaceDescriber, FaceDescriptor, register_describer
from perception.exceptions import InvalidInputError
from perception.frames import RGBDFrame
from perception.segmentation import Background, ObjectGeometry, segment_series

__all__ = ["HistogramDescriber", "HistogramDescriptor"]


@dataclass(frozen=True, eq=False)
class HistogramDescriptor(FaceDescriptor):
    """Attributes: geometry; bins per channel; hist (bins^3,) summing to 1."""

    describer = "histogram"
    geometry: ObjectGeometry
    bins: int
    hist: np.ndarray

    def to_dict(self) -> dict:
        return {
            "describer": self.describer,
            "geometry": self.geometry.to_dict(),
            "bins": self.bins,
            "hist": self.hist.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> HistogramDescriptor:
        try:
            hist = np.asarray(d["hist"], float)
            bins = int(d["bins"])
            if hist.shape != (bins**3,):
                raise ValueError(f"hist has shape {hist.shape}, bins={bins}")
            return cls(ObjectGeometry.from_dict(d["geometry"]), bins, hist)
        except (KeyError, TypeError, ValueError) as exc:
            raise InvalidInputError(
                f"HistogramDescriptor.from_dict: malformed dict ({exc!r})"
            ) from None


@register_describer("histogram")
class HistogramDescriber(FaceDescriber):
    """Joint RGB histogram with histogram-intersection matching.

    Args:
        threshold: Similarity below which a query is unidentified.
        bins: Bins per channel (2..32).
    """

    descriptor_type = HistogramDescriptor

    def __init__(self, threshold: float = 0.5, bins: int = 8) -> None:
        super().__init__(threshold)
        if not 2 <= int(bins) <= 32:
            raise InvalidInputError(f"bins must be in [2, 32], got {bins}")
        self.bins = int(bins)

    def describe(
        self, frames: Sequence[RGBDFrame], background: Background | None = None
    ) -> HistogramDescriptor:
        series = segment_series(frames, background)
        view = series.genuine_view
        pixels = view.rgb[view.mask].astype(np.int64) * self.bins // 256
        index = (pixels[:, 0] * self.bins + pixels[:, 1]) * self.bins + pixels[:, 2]
        hist = np.bincount(index, minlength=self.bins**3).astype(float)
        return HistogramDescriptor(series.geometry, self.bins, hist / hist.sum())

    def similarity(self, query: HistogramDescriptor, candidate: HistogramDescriptor) -> float:
        if query.bins != candidate.bins:
            raise InvalidInputError(
                f"histogram: descriptors with {query.bins} and {candidate.bins} bins per channel"
            )
        return float(np.minimum(query.hist, candidate.hist).sum())
