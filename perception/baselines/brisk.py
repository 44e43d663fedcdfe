"""BRISK baseline (seed 000, Table III): binary robust invariant scalable keypoints."""

from __future__ import annotations

import cv2

from perception.base import register_describer
from perception.baselines.keypoints import KeypointDescriber

__all__ = ["BRISKDescriber"]


@register_describer("brisk")
class BRISKDescriber(KeypointDescriber):
    """OpenCV BRISK on the genuine patch, Hamming matching with a ratio test."""

    norm = cv2.NORM_HAMMING

    def _detector(self):
        return cv2.BRISK_create(thresh=20)
