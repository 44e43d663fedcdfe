"""ORB baseline: oriented FAST keypoints with rotated BRIEF descriptors."""

from __future__ import annotations

import cv2

from perception.base import register_describer
from perception.baselines.keypoints import KeypointDescriber

__all__ = ["ORBDescriber"]


@register_describer("orb")
class ORBDescriber(KeypointDescriber):
    """OpenCV ORB on the genuine patch, Hamming matching with a ratio test."""

    norm = cv2.NORM_HAMMING

    def _detector(self):
        return cv2.ORB_create(nfeatures=300, edgeThreshold=9, patchSize=9, fastThreshold=10)
