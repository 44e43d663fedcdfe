"""The object's patch in the genuine frame, scale-normalised: what the 2-D baselines look at.

Where it sits: :func:`perception.segmentation.segment_series` -> here -> the keypoint and
moment baselines. Seed 000's baselines work on the genuine image; the patch is resized so the
object's longer side has a fixed length, which gives the keypoint detectors enough pixels on
small parts (3-4 cm at camera 1 is about 30-40 px) and takes the distance out of Zernike moments.
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

from perception.segmentation import ObjectView

__all__ = ["ObjectPatch", "object_patch"]


class ObjectPatch(NamedTuple):
    """Attributes: grey (h, w) uint8, rgb (h, w, 3) uint8, mask (h, w) bool, scale [patch px per
    image px]."""

    grey: np.ndarray
    rgb: np.ndarray
    mask: np.ndarray
    scale: float


def object_patch(view: ObjectView, side_px: int = 128, margin_px: int = 3) -> ObjectPatch:
    """Crop the object (bounding box plus margin) and resize its longer side to ``side_px``."""
    vs, us = np.nonzero(view.mask)
    h, w = view.mask.shape
    v0, v1 = max(int(vs.min()) - margin_px, 0), min(int(vs.max()) + margin_px + 1, h)
    u0, u1 = max(int(us.min()) - margin_px, 0), min(int(us.max()) + margin_px + 1, w)
    rgb = view.rgb[v0:v1, u0:u1]
    mask = view.mask[v0:v1, u0:u1]
    scale = side_px / max(v1 - v0, u1 - u0)
    size = (max(int(round((u1 - u0) * scale)), 1), max(int(round((v1 - v0) * scale)), 1))
    rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_LINEAR)
    mask = cv2.resize(mask.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST).astype(bool)
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    return ObjectPatch(grey, rgb, mask, float(scale))
