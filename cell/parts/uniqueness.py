"""Is the target face visually unique on its part? Colour histograms of rendered faces.

The measure, used by the tests and documented here:
    Each face is rendered by camera 2 under the controlled light, straight down, with that face up
    on the pedestal at yaw 0. The pixels of the up face (scene depth within 2 mm of the face's
    height) are binned into a colour histogram with 4 levels per RGB channel (64 bins, the grid of
    the MLN descriptor's colour quantisation), normalised to sum 1. Two faces are compared by the
    total-variation distance ``d(a, b) = 1/2 sum_k |a_k - b_k|`` (0: the same colours in the same
    proportions, 1: no colour in common).

The rule: on every part, the target's histogram is at least :data:`TARGET_MARGIN` away from every
other face's. Other faces may be closer to each other (WP1 repeats side faces on purpose).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from cell.parts.meta import PartMeta
from cell.parts.stage import PartStage

__all__ = [
    "HIST_LEVELS",
    "TARGET_MARGIN",
    "colour_histogram",
    "face_histograms",
    "histogram_distance",
]

HIST_LEVELS = 4  # per RGB channel
TARGET_MARGIN = 0.15  # total-variation distance between the target and any other face


def colour_histogram(rgb: NDArray[np.uint8], mask: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Normalised 4 x 4 x 4 colour histogram (flattened, 64 bins) of the masked pixels."""
    pixels = rgb[mask].astype(np.int64) * HIST_LEVELS // 256
    index = (pixels[:, 0] * HIST_LEVELS + pixels[:, 1]) * HIST_LEVELS + pixels[:, 2]
    hist = np.bincount(index, minlength=HIST_LEVELS**3).astype(np.float64)
    return hist / max(hist.sum(), 1.0)


def histogram_distance(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    """Total-variation distance between two normalised histograms, in [0, 1]."""
    return 0.5 * float(np.abs(a - b).sum())


def face_histograms(stage: PartStage, meta: PartMeta) -> list[NDArray[np.float64]]:
    """The colour histogram of every face of ``meta``, each rendered face-up at yaw 0."""
    hists = []
    for face in meta.faces:
        frame = stage.render_face(meta, face.index, 0.0)
        hists.append(colour_histogram(frame.rgb, stage.top_face_mask(meta, face.index, frame)))
    return hists
