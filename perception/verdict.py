"""The value types of camera 2's verdict (:mod:`perception.validation` computes them).

A :class:`TargetImage` is a part type's ``target.png`` prepared for comparison, a
:class:`Similarity` what comparing a frame with it measured, and a :class:`Verdict` the decision
the learner gets.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["Similarity", "TargetImage", "Verdict"]


class Verdict(NamedTuple):
    """Camera 2's verdict.

    Attributes:
        success: The target face is up at the target yaw (modulo its symmetry).
        threshold: The score a success needs.
        score: Best similarity near yaw 0, in [0, 1].
        best_any_yaw: Best similarity over every yaw.
        yaw_offset_deg: The yaw [deg] at which the part looks most like the target.
        reason: Why it failed ("" on success).
        part_type: Whose target this verdict is about when ``Validator.recognise`` found
            another part type's target face up ("" : the part type that was asked about).
        no_target_up: ``Validator.recognise`` compared the frame with every target and none
            is up at any yaw.
    """

    success: bool
    threshold: float
    score: float
    best_any_yaw: float
    yaw_offset_deg: float
    reason: str
    part_type: str = ""
    no_target_up: bool = False


class Similarity(NamedTuple):
    """What :meth:`perception.validation.Validator.measure` saw, before any threshold.

    Attributes:
        score: Best similarity near yaw 0, in [0, 1] (the lowest of its groups' agreements).
        mark: Agreement of the target's mark at that yaw, in [0, 1] (>= ``score``).
        best_other: Best similarity at any other yaw.
        other_yaw_deg: The yaw [deg] of the part at ``best_other``, from the target yaw.
    """

    score: float
    mark: float
    best_other: float
    other_yaw_deg: float


class TargetImage(NamedTuple):
    """A target image prepared for comparison."""

    part_type: str
    rgb: np.ndarray
    mask: np.ndarray
    centroid: tuple[float, float]
    size_norm: tuple[float, float]  # (long, short) side / focal length
    yaw_rad: float  # long side's direction from world +x, in [-pi/2, pi/2)
    square: bool
    raw_rgb: np.ndarray  # the image as read, unblurred
    ground: np.ndarray  # (H, W) bool: the target's pixels near the face's dominant colour
    salient: np.ndarray  # (H, W) bool: the target's other pixels (marks, patterns)
    mark: np.ndarray  # (H, W) bool: the target's most salient pixels
    lower: np.ndarray  # (H, W, 3) float32: the blurred image
    upper: np.ndarray  # (H, W, 3) float32: upper bound of each blurred channel (clipping)
    box: tuple[int, int, int, int]  # (u0, v0, u1, v1): the part's pixels with a margin
