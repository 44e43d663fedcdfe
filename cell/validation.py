"""Camera 2's verdict: is the target face up at the target yaw? Decided from images only.

Where it sits: after a placement the arm leaves camera 2's view, camera 2 takes one frame of the
place station, and :meth:`Validator.judge` compares it with the part type's ``target.png`` (the
one prior image, rendered from camera 2's viewpoint with the target face up at yaw 0 under
controlled light). The verdict is the only supervision the learner gets. Ground truth is never
read here.

Method:

1. **Target.** ``target.png`` minus the cell's own empty-station image (camera 2, controlled
   light, same scene colours) gives the target's pixels, their centroid and the face's size in
   normalised image units (pixels divided by the focal length, so a height hypothesis turns it
   into metres).
2. **Frame.** The part's pixels are those standing above the empty station in depth; the colours
   are mapped onto the target's controlled light by the per-channel gain between the frame's
   station (table and pedestal around the part) and the same pixels of the empty station under
   controlled light.
3. **Compare.** The frame's part is moved onto the target's centroid and turned by small angles
   (placement is never perfect); the score is the weighted mean colour agreement over the union
   of both masks (pixels in only one mask count as disagreement), a target pixel weighing more
   the further its colour is from the face's ground colour, so that marks and patterns decide
   and a plain face of the same colour does not pass. Rotational symmetry of the face needs no
   special case: a face turned by its symmetry looks like the target, so it scores like it.
4. **Verdict.** Success when the best score reaches ``threshold``, the target's *mark* (its most
   salient pixels: a band, a glyph, WP2's tan mark) agrees too, and no other yaw looks clearly
   more like the target. Otherwise the best score over every yaw tells whether the right face is
   up at the wrong yaw (``yaw_offset_deg``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from cell.exceptions import CellError

__all__ = ["Similarity", "TargetImage", "Validator", "Verdict"]

SALIENT_LEVELS = 40.0  # [8-bit levels] distance from the face's ground colour of full saliency
MARK_PERCENTILE = 85.0  # the target's pixels above this saliency percentile are its mark
MARK_THRESHOLD = 0.4  # mean agreement the mark needs (targets placed right: >= 0.69 measured)
PLAIN_WEIGHT = 0.25  # weight of a pixel of the face's plain ground (salient pixels: up to 1.25)
COLOUR_SCALE = 25.0  # [8-bit levels] mean |difference| at which agreement falls to 1/e


class Verdict(NamedTuple):
    """Camera 2's verdict.

    Attributes:
        success: The target face is up at the target yaw (modulo its symmetry).
        threshold: The score a success needs.
        score: Best similarity near yaw 0, in [0, 1].
        best_any_yaw: Best similarity over every yaw.
        yaw_offset_deg: The yaw [deg] at which the part looks most like the target.
        reason: Why it failed ("" on success).
    """

    success: bool
    threshold: float
    score: float
    best_any_yaw: float
    yaw_offset_deg: float
    reason: str


class Similarity(NamedTuple):
    """What :meth:`Validator.measure` saw, before any threshold.

    Attributes:
        score: Best similarity near yaw 0, in [0, 1].
        mark: Agreement of the target's mark at that yaw, in [0, 1].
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
    weight: np.ndarray  # (H, W) per-pixel weight of the comparison (see Validator._score)
    mark: np.ndarray  # (H, W) bool: the target's most salient pixels


def _largest(mask: np.ndarray, min_px: int = 30) -> np.ndarray | None:
    mask = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return None
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    if stats[best, cv2.CC_STAT_AREA] < min_px:
        return None
    return labels == best


class Validator:
    """Judges camera 2 frames against target images.

    Args:
        empty_controlled: Camera 2's frame of the empty station under controlled light.
        background: Camera 2's :class:`perception.segmentation.Background` (for the colour
            gain and the empty-scene depth).
        threshold: Score at or above which the placement is a success.
        min_height: Height above the empty station that counts as part [m].
    """

    def __init__(self, empty_controlled, background, threshold: float = 0.62,
                 min_height: float = 0.004) -> None:  # fmt: skip
        if not 0.0 < threshold < 1.0:
            raise CellError(f"validation threshold must be in (0, 1), got {threshold!r}")
        self.empty = empty_controlled
        self.background = background
        self.threshold = float(threshold)
        self.min_height = float(min_height)
        self.targets: dict[str, TargetImage] = {}
        # A face turned by its own symmetry looks the same: yaw 0 wins unless another yaw looks
        # clearly more like the target.
        self.yaw_margin = 0.03
        # The target's mark (its most salient pixels) must agree at least this well: a face
        # with the target's ground and pattern but without its mark (WP2) is not the target.
        self.mark_threshold = MARK_THRESHOLD

    def add_target(self, part_type: str, path: str | Path) -> TargetImage:
        """Read one ``target.png`` and prepare it."""
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None:
            raise CellError(f"cannot read target image {path}")
        rgb = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
        if rgb.shape != self.empty.rgb.shape:
            raise CellError(
                f"target image {path} is {rgb.shape[:2]}, camera 2 gives {self.empty.rgb.shape[:2]}"
            )
        diff = np.abs(rgb.astype(np.int16) - self.empty.rgb.astype(np.int16)).max(axis=2)
        mask = _largest(diff > 20)
        if mask is None:
            raise CellError(f"target image {path} shows no part against the empty station")
        v, u = np.nonzero(mask)
        pts = np.stack([u, v], axis=1).astype(np.float32)
        (_, _), (w, h), angle = cv2.minAreaRect(pts)
        # minAreaRect's angle is of the side of length w, measured in image axes (u right,
        # v down). Image up (-v) is world +x and image right (+u) is world -y.
        theta = math.radians(angle)
        if h > w:
            w, h, theta = h, w, theta + math.pi / 2
        du, dv = math.cos(theta), math.sin(theta)
        yaw = math.atan2(-du, -dv)  # world (x, y) = (-dv, -du)
        yaw = (yaw + math.pi / 2) % math.pi - math.pi / 2
        f = float(self.empty.K[0, 0])
        blurred = cv2.GaussianBlur(rgb, (5, 5), 0)
        # Saliency: how far a pixel's colour is from the face's dominant colour.
        ground = np.median(blurred[mask].astype(np.float32), axis=0)
        salient = np.abs(blurred.astype(np.float32) - ground).mean(axis=2) / SALIENT_LEVELS
        weight = np.where(mask, PLAIN_WEIGHT + np.clip(salient, 0.0, 1.0), 1.0)
        mark = mask & (salient >= max(np.percentile(salient[mask], MARK_PERCENTILE), 0.25))
        target = TargetImage(
            part_type,
            blurred,
            mask,
            (float(u.mean()), float(v.mean())),
            ((w + 1.0) / f, (h + 1.0) / f),
            yaw,
            abs(w - h) <= 0.12 * w,
            rgb,
            weight,
            mark,
        )
        self.targets[part_type] = target
        return target

    def part_mask(self, frame) -> np.ndarray | None:
        """The part's pixels in a camera 2 frame (depth above the empty station)."""
        height = self.background.depth_m - frame.depth_m
        return _largest(np.isfinite(height) & (height > self.min_height))

    def _score(self, target: TargetImage, rgb, mask, centroid, angle_deg: float,
               return_mark: bool = False):  # fmt: skip
        h, w = mask.shape
        M = cv2.getRotationMatrix2D(centroid, angle_deg, 1.0)
        M[:, 2] += np.asarray(target.centroid) - np.asarray(centroid)
        rgb_r = cv2.warpAffine(rgb, M, (w, h), flags=cv2.INTER_LINEAR)
        mask_r = cv2.warpAffine(mask.astype(np.uint8), M, (w, h), flags=cv2.INTER_NEAREST) > 0
        union = mask_r | target.mask
        if not union.any():
            return 0.0
        diff = np.abs(rgb_r.astype(np.float32) - target.rgb.astype(np.float32)).mean(axis=2)
        agree = np.where(mask_r & target.mask, np.exp(-((diff / COLOUR_SCALE) ** 2)), 0.0)
        # Pixels that make the target face what it is (a mark, a pattern) count more than its
        # plain ground, so a plain face of the same colour does not pass for the target.
        weight = target.weight
        score = float((agree * weight)[union].sum() / weight[union].sum())
        if not return_mark:
            return score
        # The mark: the target's most salient pixels (a band, a glyph, the tan mark of WP2) must
        # be there, not only the face's ground; pixels the frame's part misses count as 0.
        # A placement a few millimetres off shifts a small mark by a pixel or two: each mark pixel
        # takes the best agreement within two pixels.
        near = cv2.dilate(agree.astype(np.float32), np.ones((5, 5), np.uint8))
        return score, float(near[target.mark].mean()) if target.mark.any() else 1.0

    def _gain_to_controlled(self, frame, mask: np.ndarray) -> np.ndarray:
        """Per-channel gain that maps the frame's light onto the target images' controlled
        light: the station around the part (table and pedestal top) is seen under both."""
        far = ~cv2.dilate(mask.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
        observed = frame.rgb[far].astype(np.float64).sum(axis=0)
        reference = self.empty.rgb[far].astype(np.float64).sum(axis=0)
        return np.clip(reference / np.maximum(observed, 1.0), 0.25, 4.0)

    def measure(self, part_type: str, frame) -> Similarity | None:
        """How much camera 2's frame looks like ``part_type``'s target (``None``: no part)."""
        if part_type not in self.targets:
            raise CellError(f"no target image for {part_type!r}; known: {sorted(self.targets)}")
        target = self.targets[part_type]
        mask = self.part_mask(frame)
        if mask is None:
            return None
        gain = self._gain_to_controlled(frame, mask)
        rgb = np.clip(frame.rgb.astype(np.float32) * gain.astype(np.float32), 0, 255)
        rgb = rgb.astype(np.uint8)
        v, u = np.nonzero(mask)
        centroid = (float(u.mean()), float(v.mean()))
        rgb = cv2.GaussianBlur(rgb, (5, 5), 0)
        scored = [self._score(target, rgb, mask, centroid, a, True) for a in range(-8, 9, 4)]
        near, mark = max(scored)
        others = {a: self._score(target, rgb, mask, centroid, a) for a in range(30, 331, 10)}
        best_angle = max(others, key=others.get)
        best_other = others[best_angle]
        # Turning the image by +a (counter-clockwise on screen) turns the part by +a about world
        # z (image up is +x, image left is +y): the part sits at -a from the target yaw.
        offset = float(((-best_angle + 180) % 360) - 180)
        return Similarity(near, mark, best_other, offset)

    def objection(self, similarity: Similarity) -> str:
        """Why the frame is not the target whatever the threshold ("" when the score decides)."""
        if similarity.mark < self.mark_threshold:
            return f"the target's mark is missing ({similarity.mark:.2f} < {self.mark_threshold})"
        if similarity.score < similarity.best_other - self.yaw_margin:
            return f"the target face looks turned by {similarity.other_yaw_deg:.0f} deg"
        return ""

    def decide(self, similarity: Similarity | None) -> Verdict:
        """The verdict on a measured similarity (``None``: no part on the station)."""
        if similarity is None:
            return Verdict(False, self.threshold, 0.0, 0.0, 0.0, "no part on the place station")
        near, best_other = similarity.score, similarity.best_other
        offset = 0.0 if near >= best_other else similarity.other_yaw_deg
        best = max(near, best_other)
        if near < self.threshold:
            reason = f"looks like the target at {near:.2f} (< {self.threshold})"
        else:
            reason = self.objection(similarity)
            if not reason:
                return Verdict(True, self.threshold, near, best, 0.0, "")
        return Verdict(False, self.threshold, near, best, offset, reason)

    def judge(self, part_type: str, frame) -> Verdict:
        """Camera 2's verdict on a placement of ``part_type``."""
        return self.decide(self.measure(part_type, frame))
