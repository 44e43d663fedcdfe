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
   into metres). Its pixels fall into two groups: the *ground* (near the face's dominant colour)
   and the *salient* pixels (marks and patterns); the most salient of them are its *mark* (a
   band, a glyph, WP2's corner triangle).
2. **Frame.** The part's pixels are those standing above the empty station in depth, its top
   face those within a few millimetres of its highest level. The colours are mapped onto the
   target's controlled light by the per-channel gain between the frame's station (table and
   pedestal around the part) and the same pixels of the empty station under controlled light
   (a median of ratios: rejected parts lying beside the pedestal do not bias it).
   A channel clipped at full brightness (in the frame or in ``target.png``) is only a lower
   bound, so colours are compared as intervals.
3. **Compare.** The frame's top face is moved onto the target's centroid and turned by small
   angles (placement is never perfect). Colour agreement is measured per pixel (pixels in only
   one mask disagree; surfaces other than the top face, such as a prism's slanted sides, are
   lit by an unknown light and are not compared) and averaged within each group apart: the
   target's ground, its salient pixels, its mark, and the frame's own marks. The score is the
   lowest of them, so a plain face in the ground's colour (no marks), a plain face in a mark's
   colour (no ground), a look-alike without the mark, and a face with marks where the target
   has none all fail. Rotational symmetry of the face needs no special case: a face turned by
   its symmetry looks like the target, so it scores like it.
4. **Verdict.** Success when the best score near yaw 0 reaches ``threshold`` and no other yaw
   looks clearly more like the target. Otherwise the best score over every yaw tells whether
   the right face is up at the wrong yaw (``best_any_yaw``, ``yaw_offset_deg``).

5. **Whose target.** :meth:`Validator.recognise` (what the cell calls) measures the frame
   against every part type's target: when another type's target face is clearly the better
   match, the verdict is about that type (``part_type``), and when no target is up at any yaw
   it says so (``no_target_up``). The learner learns the part's type from the first and rules
   the face that is up out from the second.

``cell bench verdict`` measures the verdict over every part, face and yaw against ground truth;
the threshold in ``urdf/cell.toml`` comes from it.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from perception.exceptions import InvalidInputError, TargetImageError, UnknownTargetError
from perception.target_screen import (
    SCREEN_MARGIN,
    ScreenSet,
    ScreenTarget,
    colour_cells,
    prepare_screen,
)
from perception.verdict import Similarity, TargetImage, Verdict

__all__ = ["Similarity", "TargetImage", "Validator", "Verdict"]

SALIENT_LEVELS = 40.0  # [8-bit levels] distance from the face's ground colour of full saliency
SALIENT_MIN = 0.5  # saliency from which a target pixel is salient (20 levels off the ground)
MARK_PERCENTILE = 85.0  # the target's pixels above this saliency percentile are its mark
COLOUR_SCALE = 25.0  # [8-bit levels] mean colour gap at which agreement falls to 1/e
TARGET_CLIPPED = 250  # [8-bit levels] a target.png channel this bright may be clipped
FRAME_CLIPPED = 240  # [8-bit levels] the same for a frame (its sensor noise comes after clipping)
UNBOUNDED = 1.0e4  # upper bound of a clipped channel (finite: it is interpolated)
NEAR_ANGLES_DEG = range(-12, 13, 3)  # [deg] turns tried near the target yaw (placement error)
OTHER_ANGLES_DEG = range(20, 341, 10)  # [deg] turns tried for a part placed at a wrong yaw
BOX_MARGIN_PX = 3  # the target's box reaches this far beyond its pixels (the dilations' reach)
TOP_BAND_M = 0.003  # [m] depth below the part's highest level that still is its top face


def _largest(mask: np.ndarray, min_px: int = 30) -> np.ndarray | None:
    mask = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return None
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    if stats[best, cv2.CC_STAT_AREA] < min_px:
        return None
    return labels == best


_KERNEL_3 = np.ones((3, 3), np.uint8)
_KERNEL_5 = np.ones((5, 5), np.uint8)


class _InBox(NamedTuple):
    """A target's arrays cut to its box once (contiguous), for every turn :meth:`_score` tries."""

    mask: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    ground: np.ndarray
    salient: np.ndarray
    mark: np.ndarray


def _unclipped_footprint(M: np.ndarray, size: tuple[int, int], seen) -> bool:
    """Whether the pixels that warping by ``M`` onto ``size`` reads (with a pixel to spare) lie
    inside the frame and none of them is clipped: there the upper bound is the value itself."""
    width, height = size
    Mi = cv2.invertAffineTransform(M)
    corners = np.array([[0, 0, 1], [width, 0, 1], [0, height, 1], [width, height, 1]], float)
    src = corners @ Mi.T
    u0, v0 = np.floor(src.min(axis=0)).astype(int) - 2
    u1, v1 = np.ceil(src.max(axis=0)).astype(int) + 2
    rows, cols = seen.masks.shape
    if u0 < 0 or v0 < 0 or u1 >= cols or v1 >= rows:
        return False
    if seen.clipped_sum is None:
        return True
    S = seen.clipped_sum
    return int(S[v1 + 1, u1 + 1] - S[v0, u1 + 1] - S[v1 + 1, u0] + S[v0, u0]) == 0


class _Seen(NamedTuple):
    """A camera 2 frame prepared for comparison, on the target's light."""

    lower: np.ndarray  # (H, W, 3) float32: each blurred channel's value
    upper: np.ndarray  # (H, W, 3) float32: its upper bound (UNBOUNDED where clipped)
    masks: np.ndarray  # (H, W) uint8 bits: 1 the part, 2 its top face, 4 its marks
    centroid: tuple[float, float]
    top_px: int  # pixels of the part's top face
    marked_px: int  # pixels of its marks
    clipped_sum: np.ndarray | None  # (H+1, W+1) integral of clipped pixels; None: there are none


def _dominant_colour(pixels: np.ndarray) -> np.ndarray:
    """The most frequent colour of (N, 3) pixels: the median of the fullest 32-level colour bin
    (a per-channel median of a two-colour face is a colour that no pixel has)."""
    bins = pixels.astype(np.int32) // 32
    keys = (bins[:, 0] * 8 + bins[:, 1]) * 8 + bins[:, 2]
    fullest = np.bincount(keys).argmax()
    return np.median(pixels[keys == fullest].astype(np.float32), axis=0)


class Validator:
    """Judges camera 2 frames against target images.

    Args:
        empty_controlled: Camera 2's frame of the empty station under controlled light.
        background: Camera 2's :class:`perception.segmentation.Background` (for the colour
            gain and the empty-scene depth).
        threshold: Score at or above which the placement is a success.
        min_height: Height above the empty station that counts as part [m].
    """

    def __init__(self, empty_controlled, background, threshold: float = 0.72,
                 min_height: float = 0.004) -> None:  # fmt: skip
        if not 0.0 < threshold < 1.0:
            raise InvalidInputError(f"validation threshold must be in (0, 1), got {threshold!r}")
        self.empty = empty_controlled
        self.background = background
        self.threshold = float(threshold)
        self.min_height = float(min_height)
        self.targets: dict[str, TargetImage] = {}
        # What add_target prepares once per target: (the target, its screen, its box arrays).
        self._prepared: dict[str, tuple[TargetImage, ScreenTarget, _InBox]] = {}
        self._screens: ScreenSet | None = None
        self._screen_key: tuple = ()
        # A face turned by its own symmetry looks the same: yaw 0 wins unless another yaw looks
        # clearly more like the target.
        self.yaw_margin = 0.03
        # Another part type's target must match this much better than the one asked about to
        # be taken for the part's (correct placements' scores spread by about this much).
        self.other_type_margin = 0.05

    def add_target(self, part_type: str, path: str | Path) -> TargetImage:
        """Read one ``target.png`` and prepare it."""
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None:
            raise TargetImageError("cannot read the target image", path)
        rgb = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
        if rgb.shape != self.empty.rgb.shape:
            raise TargetImageError(
                f"the target image is {rgb.shape[:2]}, camera 2 gives {self.empty.rgb.shape[:2]}",
                path,
            )
        diff = np.abs(rgb.astype(np.int16) - self.empty.rgb.astype(np.int16)).max(axis=2)
        mask = _largest(diff > 20)
        if mask is None:
            raise TargetImageError("the target image shows no part against the empty station", path)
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
        ground = _dominant_colour(blurred[mask])
        salient = np.abs(blurred.astype(np.float32) - ground).mean(axis=2) / SALIENT_LEVELS
        salient_px = mask & (salient >= SALIENT_MIN)
        mark = mask & (salient >= max(np.percentile(salient[mask], MARK_PERCENTILE), 0.25))
        lower = blurred.astype(np.float32)
        upper = np.where(lower >= TARGET_CLIPPED, UNBOUNDED, lower).astype(np.float32)
        target = TargetImage(
            part_type,
            blurred,
            mask,
            (float(u.mean()), float(v.mean())),
            ((w + 1.0) / f, (h + 1.0) / f),
            yaw,
            abs(w - h) <= 0.12 * w,
            rgb,
            mask & ~salient_px,
            salient_px,
            mark,
            lower,
            upper,
            (
                max(u.min() - BOX_MARGIN_PX, 0),
                max(v.min() - BOX_MARGIN_PX, 0),
                min(u.max() + 1 + BOX_MARGIN_PX, rgb.shape[1]),
                min(v.max() + 1 + BOX_MARGIN_PX, rgb.shape[0]),
            ),
        )
        self.targets[part_type] = target
        self._prepare(target)
        return target

    def _prepare(self, target: TargetImage) -> tuple[TargetImage, ScreenTarget, _InBox]:
        """What every frame's comparison with ``target`` reuses (made in :meth:`add_target`, or
        on first use for a target put into :attr:`targets` by hand)."""
        prepared = self._prepared.get(target.part_type)
        if prepared is not None and prepared[0] is target:
            return prepared
        screen = prepare_screen(
            target.box, target.mask, target.ground, target.salient, target.mark, target.lower,
            target.upper, UNBOUNDED,
        )  # fmt: skip
        x0, y0, x1, y1 = target.box
        box = (slice(y0, y1), slice(x0, x1))
        arrays = (target.mask, target.lower, target.upper, target.ground, target.salient,
                  target.mark)  # fmt: skip
        in_box = _InBox(*(np.ascontiguousarray(a[box]) for a in arrays))
        prepared = (target, screen, in_box)
        self._prepared[target.part_type] = prepared
        return prepared

    def _screen(self, target: TargetImage) -> ScreenTarget:
        return self._prepare(target)[1]

    def _screen_set(self) -> ScreenSet:
        """Every target's screen together, in :attr:`targets`' order (remade when it changes)."""
        key = tuple((q, id(t)) for q, t in self.targets.items())
        if self._screen_key != key:
            self._screens = ScreenSet([self._screen(t) for t in self.targets.values()])
            self._screen_key = key
        return self._screens

    def _in_box(self, target: TargetImage) -> _InBox:
        return self._prepare(target)[2]

    def part_mask(self, frame) -> np.ndarray | None:
        """The part's pixels in a camera 2 frame (depth above the empty station)."""
        height = self.background.depth_m - frame.depth_m
        return _largest(np.isfinite(height) & (height > self.min_height))

    def _score(self, target: TargetImage, seen: _Seen, angle_deg: float) -> tuple[float, float]:
        """(score, mark agreement) of the frame turned by ``angle_deg`` onto the target."""
        # The frame is warped onto the target's box only (its pixels outside the box are counted
        # from the frame's totals): a few times faster than the whole image.
        x0, y0, x1, y1 = target.box
        M = cv2.getRotationMatrix2D(seen.centroid, angle_deg, 1.0)
        M[:, 2] += np.asarray(target.centroid) - np.asarray(seen.centroid) - (x0, y0)
        size = (x1 - x0, y1 - y0)
        lower = cv2.warpAffine(seen.lower, M, size, flags=cv2.INTER_LINEAR)
        if _unclipped_footprint(M, size, seen):
            upper = lower  # the same pixels give the same interpolation, bit for bit
        else:
            upper = cv2.warpAffine(
                seen.upper, M, size, flags=cv2.INTER_LINEAR, borderValue=UNBOUNDED
            )
        masks = cv2.warpAffine(seen.masks, M, size, flags=cv2.INTER_NEAREST)
        mask, top = masks > 0, (masks & 2) > 0
        t = self._in_box(target)
        t_mask = t.mask
        # Both colours are intervals (a clipped channel is only a lower bound): the gap is the
        # distance between the intervals, channel by channel (their mean: summed in channel
        # order and divided, as np.mean does, a few times faster on 3 channels).
        channel_gap = np.maximum(np.maximum(lower - t.upper, t.lower - upper), 0.0)
        gap = channel_gap[..., 0] + channel_gap[..., 1]
        gap += channel_gap[..., 2]
        gap /= np.float32(3.0)
        agree = np.exp(-((gap / COLOUR_SCALE) ** 2))
        agree *= mask & t_mask  # exp(...) * 1 is itself, * 0 is 0
        # A placement a few millimetres off shifts edges by a pixel: each target pixel takes the
        # best agreement of its neighbours.
        near = cv2.dilate(agree, _KERNEL_3)
        # Target pixels the frame's part does not cover, and pixels of the frame's top face
        # beyond the target, disagree. Target pixels on or next to the frame's other surfaces (a
        # prism's slanted sides, a sliver of side that perspective shows off the optical axis)
        # are not compared: the light on them is unknown and their outline moves with the
        # placement. Those surfaces beyond the target do not count either.
        extra = max(seen.top_px - int((top & t_mask).sum()), 0)
        sides = cv2.dilate((mask & ~top).astype(np.uint8), _KERNEL_3) > 0
        compared = ~(t_mask & sides & ~top)
        ground = t.ground & compared
        salient = t.salient & compared
        score = float(near[ground].sum() / max(ground.sum() + extra, 1))
        if salient.any():
            score = min(score, float(near[salient].mean()))
        if seen.marked_px:
            marked = (masks & 4) > 0
            score = min(score, float(near[marked].sum()) / seen.marked_px)
        # The mark: the target's most salient pixels (a band, a glyph, the tan mark of WP2) must
        # be there too, however much else agrees; each mark pixel takes the best agreement
        # within two pixels (a small mark shifts by a pixel or two).
        wide = cv2.dilate(agree, _KERNEL_5)
        mark_px = t.mark & compared
        mark = float(wide[mark_px].mean()) if mark_px.any() else 0.0
        return min(score, mark), mark

    def _gain_to_controlled(self, frame, mask: np.ndarray) -> np.ndarray:
        """Per-channel gain that maps the frame's light onto the target images' controlled
        light: the station around the part (table and pedestal top) is seen under both. It is
        the median of the pixels' ratios, so that whatever is in view now but not in the empty
        image (rejected parts beside the pedestal, the arm) does not bias it."""
        far = ~cv2.dilate(mask.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
        observed = np.maximum(frame.rgb[far].astype(np.float32), 1.0)
        reference = self.empty.rgb[far].astype(np.float32)
        return np.clip(np.median(reference / observed, axis=0), 0.25, 4.0)

    def _seen(self, frame, mask: np.ndarray) -> _Seen:
        """The frame prepared once for every turn :meth:`_score` tries."""
        gain = self._gain_to_controlled(frame, mask).astype(np.float32)
        # The frame's colours on the target's light: a channel that the frame's light clipped
        # says only that the colour is at least that bright.
        blurred = cv2.GaussianBlur(frame.rgb, (5, 5), 0).astype(np.float32)
        lower = blurred * gain
        upper = np.where(blurred >= FRAME_CLIPPED, UNBOUNDED, lower).astype(np.float32)
        # The top face: within TOP_BAND_M of the part's nearest level (camera 2 looks straight
        # down, so depth is height; a median keeps the edges and takes out the depth noise).
        depth = cv2.medianBlur(frame.depth_m.astype(np.float32), 5)
        top = mask & (depth <= np.percentile(depth[mask], 1.0) + TOP_BAND_M)
        # The frame's own marks: top-face pixels far from its dominant colour.
        ground = _dominant_colour(lower[top])
        marked = top & (np.abs(lower - ground).mean(axis=2) >= SALIENT_MIN * SALIENT_LEVELS)
        # The top face is registered on the target's centroid: off the optical axis, perspective
        # shows more of one side, which moves the whole part's centroid but not its top face's.
        v, u = np.nonzero(top)
        centroid = (float(u.mean()), float(v.mean()))
        masks = mask.astype(np.uint8) | (top.astype(np.uint8) << 1) | (marked.astype(np.uint8) << 2)
        clipped = (upper >= UNBOUNDED).any(axis=2)
        clipped_sum = cv2.integral(clipped.astype(np.uint8)) if clipped.any() else None
        return _Seen(lower, upper, masks, centroid, int(top.sum()), int(marked.sum()), clipped_sum)

    def _target(self, part_type: str) -> TargetImage:
        if part_type not in self.targets:
            raise UnknownTargetError(part_type, sorted(self.targets))
        return self.targets[part_type]

    def measure(self, part_type: str, frame) -> Similarity | None:
        """How much camera 2's frame looks like ``part_type``'s target (``None``: no part)."""
        target = self._target(part_type)
        mask = self.part_mask(frame)
        if mask is None:
            return None
        return self._measure_seen(target, self._seen(frame, mask))

    def _measure_seen(self, target: TargetImage, seen: _Seen) -> Similarity:
        near, mark = max(self._score(target, seen, a) for a in NEAR_ANGLES_DEG)
        others = {a: self._score(target, seen, a)[0] for a in OTHER_ANGLES_DEG}
        best_angle = max(others, key=others.get)
        best_other = others[best_angle]
        # Turning the image by +a (counter-clockwise on screen) turns the part by +a about world
        # z (image up is +x, image left is +y): the part sits at -a from the target yaw.
        offset = float(((-best_angle + 180) % 360) - 180)
        return Similarity(near, mark, best_other, offset)

    def objection(self, similarity: Similarity) -> str:
        """Why the frame is not the target whatever the threshold ("" when the score decides):
        another yaw looks clearly more like the target."""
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
            if similarity.mark <= near:
                reason += ": the target's mark is missing"
        else:
            reason = self.objection(similarity)
            if not reason:
                return Verdict(True, self.threshold, near, best, 0.0, "")
        return Verdict(False, self.threshold, near, best, offset, reason)

    def judge(self, part_type: str, frame) -> Verdict:
        """Camera 2's verdict on a placement of ``part_type``."""
        return self.decide(self.measure(part_type, frame))

    def recognise(self, part_type: str, frame) -> Verdict:
        """The verdict on a placement of ``part_type``, after asking whose target face is up.

        A part whose type was guessed wrong may show its own target face, and two part types'
        targets can look alike turned (WP2.3's and WP2.6's at about 80 deg), so the frame is
        compared with every target (a colour screen rules most out; those that could change
        the answer are measured) and the best match over any yaw decides:

        * it is ``part_type``'s, or no other is clearly better (by ``other_type_margin``):
          :meth:`judge`'s verdict;
        * another type's target is clearly better: that type's verdict, naming it in
          ``part_type`` (a success, or its face up but turned: a hint for that type);
        * no target reaches the threshold at any yaw: the verdict says ``no_target_up``.
        """
        own_target = self._target(part_type)  # unknown: an error, not a "no target up"
        mask = self.part_mask(frame)
        if mask is None:
            return self.decide(None)
        seen = self._seen(frame, mask)
        own = self.decide(self._measure_seen(own_target, seen))
        verdicts = {part_type: own}
        # Only targets that can change the answer are measured. Another target changes it only
        # when its best score at any yaw reaches the threshold, beats every target measured so
        # far, and (once some target has reached the threshold) beats this part type's by
        # other_type_margin. The screen bounds each target's best score from colours alone
        # (plus SCREEN_MARGIN); the most promising are measured first.
        part = (seen.masks & 1) > 0
        cells, clipped, _ = colour_cells(seen.lower[part], seen.upper[part] >= UNBOUNDED)
        screens = self._screen_set()
        bound_of = screens.bounds(cells, clipped, seen.top_px, COLOUR_SCALE)
        bounds = {q: float(b) for q, b in zip(self.targets, bound_of, strict=True)}
        del bounds[part_type]
        best_so_far = own.best_any_yaw
        for q in sorted(bounds, key=bounds.__getitem__, reverse=True):
            reach = bounds[q] + SCREEN_MARGIN
            if reach < max(self.threshold, best_so_far) or (
                best_so_far >= self.threshold and reach < own.best_any_yaw + self.other_type_margin
            ):
                continue
            verdicts[q] = self.decide(self._measure_seen(self.targets[q], seen))
            best_so_far = max(best_so_far, verdicts[q].best_any_yaw)
        return self._choose(verdicts, part_type)

    def _choose(self, verdicts: dict[str, Verdict], part_type: str) -> Verdict:
        """:meth:`recognise`'s answer from the verdicts of the targets measured."""
        own = verdicts[part_type]
        # Ties go to the first part type in the targets' order, as if every one were measured.
        order = [q for q in self.targets if q in verdicts]
        best_type = max(order, key=lambda q: verdicts[q].best_any_yaw)
        best = verdicts[best_type]
        if best.best_any_yaw < self.threshold:
            return own._replace(no_target_up=True)
        if best_type == part_type or best.best_any_yaw < own.best_any_yaw + self.other_type_margin:
            return own
        return best._replace(part_type=best_type)
