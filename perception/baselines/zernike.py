"""Zernike-moment baseline (seed 000, Table III "ZM"), computed with mahotas.

Where it sits: genuine-frame patch (:mod:`perception.baselines.crop`) -> the magnitudes |A_nm| of
the Zernike moments of the masked grey image over the disc that holds the object -> Euclidean
distance. Magnitudes are rotation invariant; the patch's fixed size takes out distance.
Similarity is ``exp(-d / scale)`` with d the Euclidean distance of the moment vectors.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mahotas
import numpy as np

from perception.base import FaceDescriber, FaceDescriptor, register_describer
from perception.baselines.crop import object_patch
from perception.exceptions import InvalidInputError
from perception.frames import RGBDFrame
from perception.segmentation import Background, ObjectGeometry, segment_series

__all__ = ["ZernikeDescriber", "ZernikeDescriptor"]


@dataclass(frozen=True, eq=False)
class ZernikeDescriptor(FaceDescriptor):
    """Attributes: geometry; moments (M,) |A_nm| up to the describer's degree."""

    describer = "zernike"
    geometry: ObjectGeometry
    moments: np.ndarray

    def to_dict(self) -> dict:
        return {
            "describer": self.describer,
            "geometry": self.geometry.to_dict(),
            "moments": self.moments.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> ZernikeDescriptor:
        try:
            return cls(ObjectGeometry.from_dict(d["geometry"]), np.asarray(d["moments"], float))
        except (KeyError, TypeError, ValueError) as exc:
            raise InvalidInputError(
                f"ZernikeDescriptor.from_dict: malformed dict ({exc!r})"
            ) from None


@register_describer("zernike")
class ZernikeDescriber(FaceDescriber):
    """Zernike moments of the masked grey patch.

    Args:
        threshold: Similarity below which a query is unidentified.
        degree: Highest moment order n.
        side_px: Length of the patch's longer side [px].
        scale: Distance scale of the similarity.
    """

    descriptor_type = ZernikeDescriptor

    def __init__(
        self, threshold: float = 0.3, degree: int = 10, side_px: int = 96, scale: float = 0.05
    ) -> None:
        super().__init__(threshold)
        if not 1 <= int(degree) <= 20:
            raise InvalidInputError(f"degree must be in [1, 20], got {degree}")
        if int(side_px) < 16:
            raise InvalidInputError(f"side_px must be >= 16, got {side_px}")
        if not scale > 0:
            raise InvalidInputError(f"scale must be > 0, got {scale}")
        self.degree = int(degree)
        self.side_px = int(side_px)
        self.scale = float(scale)

    def describe(
        self, frames: Sequence[RGBDFrame], background: Background | None = None
    ) -> ZernikeDescriptor:
        series = segment_series(frames, background)
        patch = object_patch(series.genuine_view, self.side_px)
        image = np.where(patch.mask, patch.grey.astype(float) / 255.0, 0.0)
        vs, us = np.nonzero(patch.mask)
        cm = (float(vs.mean()), float(us.mean()))
        radius = float(np.sqrt(np.max((vs - cm[0]) ** 2 + (us - cm[1]) ** 2))) + 1.0
        moments = mahotas.features.zernike_moments(image, radius, degree=self.degree, cm=cm)
        return ZernikeDescriptor(series.geometry, np.asarray(moments, float))

    def similarity(self, query: ZernikeDescriptor, candidate: ZernikeDescriptor) -> float:
        if query.moments.shape != candidate.moments.shape:
            raise InvalidInputError(
                f"zernike: moment vectors of different lengths {query.moments.shape} and "
                f"{candidate.moments.shape} (different degree)"
            )
        d = float(np.linalg.norm(query.moments - candidate.moments))
        return float(np.exp(-d / self.scale))
