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

__all__ = [
    "CELL_LEVELS",
    "SCREEN_MARGIN",
    "ScreenSet",
    "ScreenTarget",
    "colour_cells",
    "prepare_screen",
    "screen_bound",
]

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


def _neighbourhoods(target: ScreenTarget, group: np.ndarray, reach: int) -> tuple[np.ndarray, ...]:
    """The distinct sets of the target's cells around the pixels of ``group``.

    Returns:
        (S, (2 * reach + 1)**2) indices into ``target.cells`` (-1: no part pixel there) and (S,)
        how many pixels of the group have that neighbourhood.
    """
    height, width = target.shape
    index = np.full((height + 2 * reach, width + 2 * reach), -1, np.int64)
    index[target.at[0] + reach, target.at[1] + reach] = target.inverse
    rows, cols = np.nonzero(group)
    columns = [
        index[rows + reach + dr, cols + reach + dc]
        for dr in range(-reach, reach + 1)
        for dc in range(-reach, reach + 1)
    ]
    sets = np.sort(np.stack(columns, axis=1), axis=1) if len(rows) else np.zeros((0, 1), int)
    if not len(sets):
        return sets, np.zeros(0, np.int64)
    unique, counts = np.unique(sets, axis=0, return_counts=True)
    return unique, counts


class ScreenSet:
    """:func:`screen_bound` of many targets at once (one distance table per frame).

    A pixel's neighbourhood maximum depends only on which colour cells surround it, so each
    target keeps its distinct neighbourhoods with their pixel counts (made once here), and a
    frame's bound is a few gathers over all targets together.

    Args:
        screens: The prepared targets, in the order :meth:`bounds` answers.
    """

    def __init__(self, screens: list[ScreenTarget]) -> None:
        self.n = len(screens)
        offsets = np.cumsum([0] + [len(s.cells) for s in screens])
        self.cells = (
            np.concatenate([s.cells for s in screens]) if screens else np.zeros((0, 3), np.int16)
        )
        self.clipped = (
            np.concatenate([s.clipped for s in screens]) if screens else np.zeros((0, 3), bool)
        )
        self.unique_cells, self.unique_clipped, self.unique_inverse = colour_cells(
            self.cells.astype(np.float32) * CELL_LEVELS, self.clipped
        )
        sentinel = len(self.cells)  # the index of agreement 0 (no part pixel)
        self.groups = {}
        for name, reach in (("ground", 1), ("salient", 1), ("mark", 2)):
            sets, counts, owners = [], [], []
            for k, s in enumerate(screens):
                idx, cnt = _neighbourhoods(s, getattr(s, name), reach)
                idx = np.where(idx >= 0, idx + offsets[k], sentinel)
                width = (2 * reach + 1) ** 2
                sets.append(idx.reshape(-1, width))
                counts.append(cnt)
                owners.append(np.full(len(cnt), k))
            self.groups[name] = (
                np.concatenate(sets) if sets else np.zeros((0, 1), int),
                np.concatenate(counts).astype(np.float64) if counts else np.zeros(0),
                np.concatenate(owners) if owners else np.zeros(0, int),
            )
        self.n_ground = np.array([s.ground.sum() for s in screens], np.float64)
        self.n_salient = np.array([s.salient.sum() for s in screens], np.float64)
        self.n_mark = np.array([s.mark.sum() for s in screens], np.float64)
        self.part_px = np.array([s.extra_free_px for s in screens], np.float64)

    def bounds(self, frame_cells, frame_clipped, top_px: int, colour_scale: float) -> np.ndarray:
        """(n,) :func:`screen_bound` of every target against one frame's colour cells."""
        if len(frame_cells) == 0 or self.n == 0:
            return np.zeros(self.n)
        # The least gap per channel, in cells, as a table over the target's (cell, clipped)
        # and the frame's cells; a target cell's gap is the least over the frame of their sum.
        values = np.arange(256 // CELL_LEVELS, dtype=np.int16)[:, None]
        cost = np.zeros((len(self.unique_cells), len(frame_cells)), np.int16)
        for c in range(3):
            delta = values - frame_cells[None, :, c].astype(np.int16)  # target - frame
            above = np.maximum(delta - 1, 0) * ~frame_clipped[None, :, c]
            below = np.maximum(-delta - 1, 0)
            table = np.stack([above + below, above])  # [target clipped, value, frame cell]
            cost += table[self.unique_clipped[:, c].astype(np.intp), self.unique_cells[:, c]]
        gap = cost.min(axis=1) * (CELL_LEVELS / 3.0)  # mean over channels [8-bit levels]
        agree_unique = np.exp(-((gap / colour_scale) ** 2)).astype(np.float32)
        agree = np.append(agree_unique[self.unique_inverse], np.float32(0.0))

        def group_sum(name: str) -> np.ndarray:
            sets, counts, owners = self.groups[name]
            best = agree[sets].max(axis=1) * counts
            return np.bincount(owners, weights=best, minlength=self.n)

        extra = np.maximum(top_px - self.part_px, 0.0)
        bound = group_sum("ground") / np.maximum(self.n_ground + extra, 1.0)
        salient = group_sum("salient") / np.maximum(self.n_salient, 1.0)
        bound = np.where(self.n_salient > 0, np.minimum(bound, salient), bound)
        mark = np.where(self.n_mark > 0, group_sum("mark") / np.maximum(self.n_mark, 1.0), 0.0)
        return np.minimum(bound, mark)
