"""Identifiability bound: how many arrivals camera 1's views can tell apart, at best.

An analysis tool, never part of a decision (issue 13, "Camera 1 must see enough"). It answers:
what share of arrival states could *any* learner decide right the first time, from the frames the
cell's cameras take of the arrival?

Method, from the cell's own renders (:class:`cell.world.CellWorld`, PyBullet DIRECT, the layout's
cameras, controlled light):

1. **Arrival states.** Every part type x every stable resting face x ``yaws`` yaws on a grid
   (12 by default: every multiple of 30 degrees, so that the 60, 90, 120 and 180 degree
   symmetries of the faces map grid states onto grid states). The part is set at each belt mark
   of camera 1's series (the part's pose is *set* here: this is an analysis of images, not a run
   of the cell) and every view renders the marks it takes.
2. **Rotation needed.** State s rests at ``R_s``; the goal is the target face up at yaw 0 modulo
   the target face's symmetry, ``{Rz(k sym) R_goal}``. Two states need another rotation when no
   rotation ``D`` brings both to a goal within :data:`ROTATION_TOLERANCE_DEG` (the scoring's yaw
   tolerance). This is the one place that reads the part models (``meta.json``): scoring only.
3. **Told apart.** Per image of the series (view, mark), two distances: *appearance*, the share
   of the pixels both images call the part (two pixels in from either outline) whose colour
   (:data:`BLUR_PX` box-filtered, 8-bit levels) plus depth (:data:`DEPTH_LEVELS_PER_MM` levels a
   millimetre) differs by more than :data:`PIXEL_LEVELS`, so that a small mark counts however
   large the part; and *silhouette*, the share of the union that only one image calls the part.
   The noise floor of a state is the same pair of distances between its render and a render of
   the same state turned by :data:`JITTER_DEG` with the layout's sensor noise added (two yaws of
   each face, the larger kept). Two states are told apart when some image's distance exceeds
   :data:`FLOOR_MARGIN` times the larger of their floors.
4. **Bound.** A state is identifiable when it is told apart from every state that needs another
   rotation. The bound is the identifiable share of arrivals, as the cell draws them (part type
   uniform, resting face uniform over the stable faces, yaw uniform), overall and per class;
   ``capped_by`` lists the resting faces that lose the most.

States are compared within a part type: part types differ in size and colours, which the views
show plainly (a learner's part-type errors are not a camera limit).
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np

from cell.camera import CameraSpec
from cell.exceptions import CellConfigError
from cell.layout import ArrivalView, CellConfig

__all__ = [
    "CANDIDATE_LAYOUTS",
    "ArrivalState",
    "candidate_views",
    "compare_layouts",
    "identifiability_bound",
]

ROTATION_TOLERANCE_DEG = 15.0  # [deg] cell.scoring's yaw tolerance: closer rotations are one
JITTER_DEG = 2.0  # [deg] yaw jitter of the noise-floor renders
DEPTH_LEVELS_PER_MM = 4.0  # depth difference weight against colour [levels / mm]
DEPTH_CLIP_LEVELS = 60.0  # a depth step counts at most this much (silhouette edges)
FOREGROUND_M = 0.004  # [m] nearer than the empty scene by this: the part's pixels
FLOOR_MARGIN = 1.5  # told apart: distance above this many noise floors
PIXEL_LEVELS = 30.0  # [levels] a pixel differs: far above blurred sensor noise (about 1 level)
BLUR_PX = 5  # box filter of colour and depth: a sub-pixel shift of an edge stays small
MIN_FLOOR_APPEARANCE = 0.02  # a difference covers at least 2 % of the part's pixels
MIN_FLOOR_SILHOUETTE = 0.02  # the outlines differ on at least 2 % of the union
CAPS_LISTED = 12


@dataclass(frozen=True)
class ArrivalState:
    """One arrival state: part type, resting face, yaw of the resting face's texture [rad]."""

    part_id: str
    face_down: int
    yaw_rad: float


# ---------------------------------------------------------------------- candidate layouts


def _oblique(config: CellConfig, name: str, azimuth_deg: float, elevation_deg=35.0, r=0.26):
    x, y = config.input_xy
    z = config.conveyor.top_z + 0.02  # [m] about a part's mid-height
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    eye = (
        x + r * math.cos(el) * math.cos(az),
        y + r * math.cos(el) * math.sin(az),
        z + r * math.sin(el),
    )
    c1 = config.camera1
    spec = replace(c1, name=name, eye_xyz=eye, target_xyz=(x, y, z), up_xyz=(0.0, 0.0, 1.0))
    return ArrivalView(spec, min(3, config.camera1_frames), False)


def candidate_views(config: CellConfig) -> dict[str, ArrivalView]:
    """The pool of views the candidate layouts are built from.

    ``top`` is camera 1 as configured (straight down, the whole series). Oblique views look at
    the input station from 50 degrees elevation, 32 cm away, and take the last three marks;
    azimuths are measured from world +x (upstream). ``below`` looks up through a window in the
    belt at the input station, at the last mark (the part at rest on the window).
    """
    x, y = config.input_xy
    top_z = config.conveyor.top_z
    c1 = config.camera1
    below = replace(
        c1, name="below", eye_xyz=(x, y, top_z - 0.28), target_xyz=(x, y, top_z),
        up_xyz=(1.0, 0.0, 0.0),
    )  # fmt: skip
    views = {"top": ArrivalView(c1, config.camera1_frames, False)}
    for az in (-90, 90, 30, 150, 0, 180):
        views[f"oblique{az:+d}"] = _oblique(config, f"oblique{az:+d}", az)
    views["below"] = ArrivalView(below, 1, True)
    return views


CANDIDATE_LAYOUTS: dict[str, tuple[str, ...]] = {
    "top": ("top",),
    "top+oblique": ("top", "oblique-90"),
    "top+both sides": ("top", "oblique-90", "oblique+90"),
    "top+3 oblique 120deg": ("top", "oblique-90", "oblique+30", "oblique+150"),
    "top+below": ("top", "below"),
    "top+both sides+below": ("top", "oblique-90", "oblique+90", "below"),
    "top+3 oblique 120deg+below": ("top", "oblique-90", "oblique+30", "oblique+150", "below"),
    "top+4 oblique 90deg": ("top", "oblique-90", "oblique+90", "oblique+0", "oblique+180"),
    "top+4 oblique 90deg+below": (
        "top", "oblique-90", "oblique+90", "oblique+0", "oblique+180", "below",
    ),
}  # fmt: skip


def configured_views(config: CellConfig) -> dict[str, ArrivalView]:
    """Camera 1 plus the layout's ``[arrival_views]``: what the configured cell sees."""
    views = {"camera1": ArrivalView(config.camera1, config.camera1_frames, False)}
    for v in config.arrival_views:
        views[v.spec.name] = v
    return views


# ---------------------------------------------------------------------- rendering


def _scaled(spec: CameraSpec, scale: float) -> CameraSpec:
    return replace(
        spec, width=max(16, int(round(spec.width * scale))),
        height=max(16, int(round(spec.height * scale))),
    )  # fmt: skip


class _ArrivalRenderer:
    """The cell's world with one part set at the belt marks; renders every view's marks."""

    def __init__(self, config: CellConfig, views: dict[str, ArrivalView], scale: float) -> None:
        from cell.tool import SuctionSpec
        from cell.world import CellWorld
        from kinematics.arm_config import load_arm_config
        from kinematics.rotations import make_T, rpy_to_matrix

        self.config = config.with_lighting("controlled")
        arm = load_arm_config(config.resolve_arm_config())
        arm = arm.with_base_pose(make_T(rpy_to_matrix(config.arm.base_rpy), config.arm.base_xyz))
        s = config.suction
        cup = (s.length, s.radius, s.attach_distance, s.attach_angle_deg, s.max_force)
        suction = SuctionSpec(*cup)
        self.world = CellWorld(
            self.config, arm, suction=suction if config.arm.tool == "suction" else None
        )
        self.views = {name: replace(v, spec=_scaled(v.spec, scale)) for name, v in views.items()}
        n = config.camera1_frames
        spacing = config.cycle.arrival_spacing
        axis = self.world.belt_axis[:2]
        station = np.asarray(config.input_xy, float)
        self.marks_xy = [station - axis * spacing * (n - 1 - k) for k in range(n)]
        # Every (view, mark) image, in a fixed order.
        self.images = [(name, k) for name, v in self.views.items() for k in range(n - v.frames, n)]
        self.empty = {key: self._render(key) for key in self.images}
        self._body: dict[str, int] = {}

    def _render(self, key) -> tuple[np.ndarray, np.ndarray]:
        frame = self.world.render_view(self.views[key[0]])
        return frame.rgb, frame.depth_m

    def _place(self, meta, face: int, yaw: float, k: int) -> None:
        from cell._pybullet import p
        from cell.parts import orientation_with_face_down

        body = self._body.get(meta.part_id)
        if body is None:
            for other in list(self._body.values()):
                self.world.remove_part(other)
            self._body.clear()
            body = self._body[meta.part_id] = self.world.spawn_part(
                meta.part_id, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0, 1.0)
            )
        xy = self.marks_xy[k]
        z = self.config.conveyor.top_z + meta.faces[face].distance_m
        quat = orientation_with_face_down(meta, face, yaw)
        p.resetBasePositionAndOrientation(
            body, [float(xy[0]), float(xy[1]), z], quat.tolist(), physicsClientId=self.world.client
        )

    def series(self, meta, face: int, yaw: float, rng=None) -> list[tuple[np.ndarray, ...]]:
        """Per image: (features (H, W, 4) float32, foreground (H, W) bool).

        ``rng`` adds the layout's sensor noise (the noise-floor renders).
        """
        by_mark = defaultdict(list)
        for i, (_, k) in enumerate(self.images):
            by_mark[k].append(i)
        out: list = [None] * len(self.images)
        light = self.config.lighting
        for k in sorted(by_mark):
            self._place(meta, face, yaw, k)
            for i in by_mark[k]:
                key = self.images[i]
                rgb, depth = self._render(key)
                rgb = rgb.astype(np.float32)
                if rng is not None:
                    rgb = rgb + rng.normal(0.0, light.rgb_noise_std, rgb.shape).astype(np.float32)
                    depth = depth + rng.normal(0.0, light.depth_noise_std, depth.shape)
                empty_depth = self.empty[key][1]
                rgb = cv2.blur(rgb, (BLUR_PX, BLUR_PX))
                height = cv2.blur((empty_depth - depth).astype(np.float32), (3, 3))
                fg = height > FOREGROUND_M
                height_mm = height * 1000.0
                features = np.concatenate([rgb, DEPTH_LEVELS_PER_MM * height_mm[..., None]], -1)
                out[i] = (features, fg)
        return out

    def close(self) -> None:
        self.world.close()


def _erode(masks: np.ndarray) -> np.ndarray:
    """3 x 3 erosion of a stack of masks (..., H, W), the border counting as outside."""
    padded = np.pad(masks, [(0, 0)] * (masks.ndim - 2) + [(1, 1), (1, 1)])
    h, w = masks.shape[-2:]
    out = np.ones(masks.shape, bool)
    for dv in range(3):
        for du in range(3):
            out &= padded[..., dv : dv + h, du : du + w]
    return out


def _inner(fg: np.ndarray) -> np.ndarray:
    """The part's pixels two pixels in from its outline (where the blur mixes in no belt)."""
    return _erode(_erode(fg))


def _distances(a: Sequence, b_stack: np.ndarray, b_fg: np.ndarray, b_inner=None) -> np.ndarray:
    """Distances of image ``a`` = (features, fg) to N images (N, H, W, 4), (N, H, W).

    Returns (2, N):

    * appearance: the share of the pixels that both images call the part (one pixel in from
      either outline) whose colour-and-depth difference exceeds :data:`PIXEL_LEVELS`: a mark
      that one shows and the other lacks, however small against the whole part;
    * silhouette: the share of the union that only one calls the part, slivers one pixel wide
      (a fraction of a pixel's shift) left out.
    """
    fa, ga = a
    diff = np.abs(b_stack - fa[None])
    per_px = (diff[..., 0] + diff[..., 1] + diff[..., 2]) * np.float32(1.0 / 3.0)
    per_px += np.minimum(diff[..., 3], np.float32(DEPTH_CLIP_LEVELS))
    if b_inner is None:
        b_inner = _inner(b_fg)
    both = b_inner & _inner(ga)[None]
    n_both = both.sum(axis=(1, 2))
    strong = ((per_px > PIXEL_LEVELS) & both).sum(axis=(1, 2))
    appearance = np.where(n_both > 0, strong / np.maximum(n_both, 1), 0.0)
    union = (b_fg | ga[None]).sum(axis=(1, 2))
    xor = _erode(b_fg ^ ga[None]).sum(axis=(1, 2))
    silhouette = np.where(union > 0, xor / np.maximum(union, 1), 0.0)
    return np.stack([appearance, silhouette])


# ---------------------------------------------------------------------- rotations


def _needed(meta, face: int, yaw: float) -> np.ndarray:
    """The rotation [world frame] that brings the target face up at yaw 0 from this rest."""
    from cell.parts import orientation_with_face_down, orientation_with_face_up
    from kinematics.rotations import quat_xyzw_to_matrix

    R_rest = quat_xyzw_to_matrix(orientation_with_face_down(meta, face, yaw))
    R_goal = quat_xyzw_to_matrix(orientation_with_face_up(meta, meta.target_face, 0.0))
    return R_goal @ R_rest.T


def _conflicts(meta, states: Sequence[ArrivalState]) -> np.ndarray:
    """(N, N) bool: state i and j need rotations that differ, modulo the target's symmetry."""
    sym = math.radians(meta.target.symmetry_deg)
    turns = []
    for k in range(max(1, int(round(2 * math.pi / sym)))):
        c, s = math.cos(k * sym), math.sin(k * sym)
        turns.append(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))
    D = [_needed(meta, s.face_down, s.yaw_rad) for s in states]
    n = len(states)
    cos_tol = math.cos(math.radians(ROTATION_TOLERANCE_DEG))
    out = np.ones((n, n), bool)
    for i in range(n):
        for j in range(n):
            for Rz in turns:
                # angle(D_i, Rz D_j) <= tol  <=>  trace(D_i^T Rz D_j) >= 1 + 2 cos(tol)
                if np.trace(D[i].T @ Rz @ D[j]) >= 1.0 + 2.0 * cos_tol - 1e-9:
                    out[i, j] = False
                    break
    return out


# ---------------------------------------------------------------------- the bound


@dataclass
class _PartAnalysis:
    part_id: str
    part_class: str
    states: list[ArrivalState]
    face_names: dict[int, str]
    up_names: dict[int, str]
    images: list[tuple[str, int]]
    distance: np.ndarray  # (images, 2, N, N): appearance, silhouette
    floor: np.ndarray  # (images, 2, N)
    conflicts: np.ndarray  # (N, N)


def _analyse_part(renderer: _ArrivalRenderer, meta, yaws: int, seed: int) -> _PartAnalysis:
    rng = np.random.default_rng([seed, sum(map(ord, meta.part_id))])
    states = [
        ArrivalState(meta.part_id, f, 2.0 * math.pi * k / yaws)
        for f in meta.stable_faces
        for k in range(yaws)
    ]
    renders = [renderer.series(meta, s.face_down, s.yaw_rad) for s in states]
    n_img = len(renderer.images)
    n = len(states)
    distance = np.zeros((n_img, 2, n, n), np.float32)
    floor = np.zeros((n_img, 2, n), np.float32)
    # The noise floor of each face: two yaws, turned by the jitter, with sensor noise.
    jitter = math.radians(JITTER_DEG)
    face_floor: dict[int, np.ndarray] = {}
    for f in meta.stable_faces:
        idx = [i for i, s in enumerate(states) if s.face_down == f]
        worst = np.zeros((n_img, 2))
        for i in (idx[0], idx[len(idx) // 4]):
            s = states[i]
            noisy = renderer.series(meta, f, s.yaw_rad + jitter, rng)
            for m in range(n_img):
                d = _distances(renders[i][m], noisy[m][0][None], noisy[m][1][None])[:, 0]
                worst[m] = np.maximum(worst[m], d)
        face_floor[f] = np.maximum(worst, [MIN_FLOOR_APPEARANCE, MIN_FLOOR_SILHOUETTE])
    for i, s in enumerate(states):
        floor[:, :, i] = face_floor[s.face_down]
    for m in range(n_img):
        fg_all = np.stack([r[m][1] for r in renders])
        any_fg = fg_all.any(axis=0)
        if not any_fg.any():
            continue
        vs, us = np.nonzero(any_fg)
        rows = slice(max(vs.min() - 2, 0), vs.max() + 3)
        crop = (rows, slice(max(us.min() - 2, 0), us.max() + 3))
        stack = np.stack([r[m][0][crop] for r in renders])
        fg = fg_all[:, crop[0], crop[1]]
        inner = _inner(fg)
        for i in range(n):  # symmetric: the upper triangle
            d = _distances((stack[i], fg[i]), stack[i:], fg[i:], inner[i:])
            distance[m, :, i, i:] = d
            distance[m, :, i:, i] = d
    up_names = {}
    for f in meta.stable_faces:
        opposite = meta.opposite_face(f)
        up_names[f] = meta.faces[opposite].name if opposite is not None else "edge"
    return _PartAnalysis(
        meta.part_id, meta.part_class, states, {f.index: f.name for f in meta.faces}, up_names,
        list(renderer.images), distance, floor, _conflicts(meta, states),
    )  # fmt: skip


def _bound(analyses: Sequence[_PartAnalysis], views: Sequence[str]) -> dict:
    """The bound of the layout made of ``views`` (names in the analysed pool)."""
    per_part: dict[str, float] = {}
    by_class: dict[str, list[float]] = defaultdict(list)
    losses = []
    for a in analyses:
        chosen = [m for m, (name, _) in enumerate(a.images) if name in views]
        d = a.distance[chosen]  # (M, 2, N, N)
        floors = a.floor[chosen]
        tau = FLOOR_MARGIN * np.maximum(floors[..., :, None], floors[..., None, :])
        apart = (d > tau).any(axis=(0, 1))
        confused = a.conflicts & ~apart
        ok = ~confused.any(axis=1)
        faces = sorted({s.face_down for s in a.states})
        shares = {}
        for f in faces:
            idx = [i for i, s in enumerate(a.states) if s.face_down == f]
            shares[f] = float(ok[idx].mean())
            if shares[f] < 1.0:
                with_ = Counter(
                    a.face_names[a.states[j].face_down]
                    for i in idx
                    for j in np.nonzero(confused[i])[0]
                )
                losses.append({
                    "part": a.part_id,
                    "face_down": a.face_names[f],
                    "face_up": a.up_names[f],
                    "identifiable": round(shares[f], 3),
                    "confused_with_face_down": sorted(with_, key=lambda k: -with_[k])[:3],
                    "_loss": (1.0 - shares[f]) / len(faces),
                })  # fmt: skip
        per_part[a.part_id] = float(np.mean(list(shares.values())))
        by_class[a.part_class].append(per_part[a.part_id])
    n_parts = len(analyses)
    out: dict = {"overall": round(float(np.mean(list(per_part.values()))), 4)}
    for cls in sorted(by_class):
        out[cls] = round(float(np.mean(by_class[cls])), 4)
    for entry in losses:
        entry["overall_loss"] = round(entry.pop("_loss") / n_parts, 4)
    losses.sort(key=lambda e: -e["overall_loss"])
    out["capped_by"] = losses[:CAPS_LISTED]
    out["by_part"] = {k: round(v, 4) for k, v in per_part.items()}
    return out


def _analyse(config, part_ids, pool, yaws, scale, seed) -> list[_PartAnalysis]:
    from cell.parts import load_part_meta

    if not part_ids:
        raise CellConfigError("the identifiability bound needs at least one part", field="parts")
    if int(yaws) < 1:
        raise CellConfigError("yaws must be >= 1", field="yaws", value=yaws)
    if not 0.1 <= float(scale) <= 1.0:
        raise CellConfigError("scale must be in [0.1, 1]", field="scale", value=scale)
    metas = [load_part_meta(pid) for pid in part_ids]
    renderer = _ArrivalRenderer(config, pool, scale)
    try:
        return [_analyse_part(renderer, meta, int(yaws), seed) for meta in metas]
    finally:
        renderer.close()


def identifiability_bound(
    config: CellConfig,
    part_ids: Sequence[str],
    *,
    yaws: int = 12,
    scale: float = 0.5,
    seed: int = 0,
) -> dict:
    """The bound of the configured layout (camera 1 plus ``[arrival_views]``).

    Args:
        config: The cell layout.
        part_ids: Part types the arrivals are drawn from.
        yaws: Yaws per resting face, evenly spaced.
        scale: Render size relative to the cameras' own (0.5 halves width and height).
        seed: Seed of the noise-floor renders.

    Returns:
        ``{"overall": b, "WP1": ..., "WP2": ..., "WP3": ..., "capped_by": [...], "by_part":
        {...}, "views": [...]}`` for the classes present.
    """
    pool = configured_views(config)
    analyses = _analyse(config, part_ids, pool, yaws, scale, seed)
    out = _bound(analyses, tuple(pool))
    out["views"] = list(pool)
    return out


def compare_layouts(
    config: CellConfig,
    part_ids: Sequence[str],
    layouts: dict[str, tuple[str, ...]] | None = None,
    *,
    yaws: int = 12,
    scale: float = 0.5,
    seed: int = 0,
) -> dict[str, dict]:
    """The bound of each candidate layout (:data:`CANDIDATE_LAYOUTS`), rendered once."""
    layouts = dict(CANDIDATE_LAYOUTS if layouts is None else layouts)
    pool = candidate_views(config)
    for name, views in layouts.items():
        unknown = [v for v in views if v not in pool]
        if unknown:
            raise CellConfigError(
                "unknown view in layout", field=name, value=unknown, choices=sorted(pool)
            )
    used = {v for views in layouts.values() for v in views}
    used_pool = {k: pool[k] for k in pool if k in used}
    analyses = _analyse(config, part_ids, used_pool, yaws, scale, seed)
    return {name: _bound(analyses, views) for name, views in layouts.items()}
