"""Colour statistics of a part's pixels that do not depend on the light's intensity.

Where it sits: the cell describes camera 1's genuine view and every part type's ``target.png``
with :func:`chroma_histogram`, and a learner may rank part types by how much the two overlap.
"""

from __future__ import annotations

import numpy as np

from perception.exceptions import InvalidInputError

__all__ = ["CHROMA_BINS", "chroma_histogram"]

CHROMA_BINS = 8  # bins per chromaticity axis
DARK_SUM = 30  # [8-bit levels] r + g + b at or below which a pixel has no colour to speak of


def chroma_histogram(rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Normalised 2-D histogram of the chromaticity ``(r, g) / (r + g + b)`` of masked pixels.

    Chromaticity ignores the light's intensity, so camera 1 (random light) and a target image
    (controlled light) compare. Near-black pixels (no colour to speak of) are left out.

    Args:
        rgb: (H, W, 3) image.
        mask: (H, W) pixels to count.

    Returns:
        (CHROMA_BINS**2,) histogram summing to 1, or all zeros when no pixel counts.

    Raises:
        InvalidInputError: ``rgb`` is not (H, W, 3) or ``mask`` is not (H, W).
    """
    rgb = np.asarray(rgb)
    mask = np.asarray(mask, bool)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or mask.shape != rgb.shape[:2]:
        raise InvalidInputError(
            f"chroma_histogram needs an (H, W, 3) image and an (H, W) mask, got {rgb.shape} "
            f"and {mask.shape}"
        )
    pixels = rgb.astype(np.float64)[mask]
    total = pixels.sum(axis=1)
    pixels, total = pixels[total > DARK_SUM], total[total > DARK_SUM]
    hist = np.zeros((CHROMA_BINS, CHROMA_BINS))
    if len(pixels):
        r, g = pixels[:, 0] / total, pixels[:, 1] / total
        hist, _, _ = np.histogram2d(r, g, bins=CHROMA_BINS, range=[[0, 1], [0, 1]])
    s = hist.sum()
    return (hist / s).ravel() if s > 0 else hist.ravel()
