"""A quick screen of which part types' targets a camera 2 frame could look like.

Where it sits: :meth:`perception.validation.Validator.recognise` asks whose target face is up,
and measuring a frame against one target tries 42 turns (about 12 ms); against all 20 targets
that is most of a placement's verdict time. Most targets are nowhere near: their colours are
not in the frame at all. The screen bounds each target's best score at any turn from colours
alone, without turning anything, and the validator measures only the targets that can matter.

The bound: a target pixel's agreement with the frame at any turn is at most its agreement with
the nearest colour interval that the frame's part has (colours are binned into
:data:`CELL_LEVELS`-level cells, and the distance between two cells is the least distance
between their colours, so binning only loosens the bound). Each of the score's groups (the
target's ground, its salient pixels, its mark) is then bounded by the mean of those per-pixel
bounds after the same neighbourhood maxima as the score. Two things the score has are left
out, which is why the validator keeps a margin (:data:`SCREEN_MARGIN`) on top of the bound:
colours interpolated between neighbouring frame pixels (at the part's outline) and the pixels
next to the frame's sides that the score does not compare.
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

__all__ = ["CELL_LEVELS", "SCREEN_MARGIN", "ScreenTarget", "colour_cells", "screen_bound"]

CELL_LEVELS = 8  # [8-bit levels] width of a colour cell of the screen
SCREEN_MARGIN = 0.15  # a target is measured when its bound is this close to mattering


class ScreenTarget(NamedTuple):
    """A target prepared for :func:`screen_bound` (once, when the target is added).

    Attributes:
        cells: (U, 3) int16 colour cells of the target's part pixels (lower bound of each).
        clipped: (U, 3) bool: the channel is only a lower bound (clipped in the image).
        inverse: (N,) index into ``cells`` of each part pixel (row-major in the box).
        at: (rows, cols) of the part pixels in the box.
        shape: (height, width) of the box.
        ground, salient, mark: (height, width) bool groups of the target within the box.
        extra_free_px: The target's part pixels (a frame's top face beyond them disagrees).
    """

    cells: np.ndarray
    clipped: np.ndarray
    inverse: np.ndarray
    at: tuple[np.ndarray, np.ndarray]
    shape: tuple[int, int]
    ground: np.ndarray
    salient: np.ndarray
    mark: np.ndarray
    extra_free_px: int


def colour_cells(lower: np.ndarray, clipped: np.ndarray) -> tuple[np.ndarray, ...]:
    """Distinct (cell, clipped) rows of (N, 3) colours: (cells, clipped, inverse index)."""
    cells = (np.clip(lower, 0.0, 255.0) // CELL_LEVELS).astype(np.int32)
    flags = clipped.astype(np.int32)
    per_channel = 256 // CELL_LEVELS
    keys = (cells[:, 0] * per_channel + cells[:, 1]) * per_channel + cells[:, 2]
    keys = keys * 8 + flags[:, 0] * 4 + flags[:, 1] * 2 + flags[:, 2]
    unique, inverse = np.unique(keys, return_inverse=True)
    bits, cell_keys = unique % 8, unique // 8
    unique_cells = np.stack(
        [cell_keys // per_channel**2, (cell_keys // per_channel) % per_channel,
         cell_keys % per_channel], axis=1,
    ).astype(np.int16)  # fmt: skip
    unique_clipped = np.stack([bits & 4, bits & 2, bits & 1], axis=1) > 0
    return unique_cells, unique_clipped, inverse.ravel()


def prepare_screen(box, mask, ground, salient, mark, lower, upper, unbounded) -> ScreenTarget:
    """The target's colour cells and groups within ``box`` (arrays of the whole image)."""
    x0, y0, x1, y1 = box
    window = (slice(y0, y1), slice(x0, x1))
    at = np.nonzero(mask[window])
    cells, clipped, inverse = colour_cells(lower[window][at], upper[window][at] >= unbounded)
    return ScreenTarget(
        cells, clipped, inverse, at, (y1 - y0, x1 - x0),
        ground[window], salient[window], mark[window], int(mask.sum()),
    )  # fmt: skip


def screen_bound(
    target: ScreenTarget,
    frame_cells: np.ndarray,
    frame_clipped: np.ndarray,
    top_px: int,
    colour_scale: float,
) -> float:
    """Bound of the target's best score at any turn against a frame with these colour cells.

    Args:
        target: The prepared target.
        frame_cells, frame_clipped: :func:`colour_cells` of the frame's part pixels.
        top_px: Pixels of the frame's top face.
        colour_scale: Mean colour gap at which agreement falls to 1/e [8-bit levels].
    """
    if len(frame_cells) == 0:
        return 0.0
    # Per channel, the least gap between two cells, in cells: target above the frame counts
    # unless the frame's channel is clipped (then it may be brighter), and the other way round.
    delta = target.cells[:, None, :].astype(np.int32) - frame_cells[None, :, :]
    above = np.maximum(delta - 1, 0) * ~frame_clipped[None, :, :]
    below = np.maximum(-delta - 1, 0) * ~target.clipped[:, None, :]
    gap = (above + below).sum(axis=2).min(axis=1) * (CELL_LEVELS / 3.0)  # mean over channels
    agree_cell = np.exp(-((gap / colour_scale) ** 2)).astype(np.float32)
    agree = np.zeros(target.shape, np.float32)
    agree[target.at] = agree_cell[target.inverse]
    near = cv2.dilate(agree, np.ones((3, 3), np.uint8))
    wide = cv2.dilate(agree, np.ones((5, 5), np.uint8))
    # The frame's top face beyond the target's pixels disagrees whatever the turn.
    extra = max(top_px - target.extra_free_px, 0)
    n_ground = int(target.ground.sum())
    bound = float(near[target.ground].sum()) / max(n_ground + extra, 1)
    if target.salient.any():
        bound = min(bound, float(near[target.salient].mean()))
    bound = min(bound, float(wide[target.mark].mean()) if target.mark.any() else 0.0)
    return bound
