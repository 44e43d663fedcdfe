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

import hashlib
import json
import math
import os
from collections import Counter, defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cell.exceptions import CellConfigError
from cell.experiments.arrival_renders import (
    BLUR_PX,
    CANDIDATE_LAYOUTS,
    DEPTH_LEVELS_PER_MM,
    FOREGROUND_M,
    ArrivalRenderer,
    candidate_views,
    configured_views,
)
from cell.layout import REPO_ROOT, CellConfig

__all__ = [
    "CANDIDATE_LAYOUTS",
    "ArrivalState",
    "candidate_views",
    "compare_layouts",
    "identifiability_bound",
]

ROTATION_TOLERANCE_DEG = 15.0  # [deg] cell.scoring's yaw tolerance: closer rotations are one
JITTER_DEG = 2.0  # [deg] yaw jitter of the noise-floor renders
DEPTH_CLIP_LEVELS = 60.0  # a depth step counts at most this much (silhouette edges)
FLOOR_MARGIN = 1.5  # told apart: distance above this many noise floors
PIXEL_LEVELS = 30.0  # [levels] a pixel differs: far above blurred sensor noise (about 1 level)
MIN_FLOOR_APPEARANCE = 0.02  # a difference covers at least 2 % of the part's pixels
MIN_FLOOR_SILHOUETTE = 0.02  # the outlines differ on at least 2 % of the union
CAPS_LISTED = 12
CACHE_VERSION = 1  # bump when the method changes what a cached analysis holds
DEFAULT_CACHE = REPO_ROOT / ".cache" / "identifiability"  # git-ignored


@dataclass(frozen=True)
class ArrivalState:
    """One arrival state: part type, resting face, yaw of the resting face's texture [rad]."""

    part_id: str
    face_down: int
    yaw_rad: float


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


def _analyse_part(renderer: ArrivalRenderer, meta, yaws: int, seed: int) -> _PartAnalysis:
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


def _cache_key(config: CellConfig, meta, pool, yaws, scale, seed) -> str:
    """What a part's analysis depends on: its files, the views, the marks and the method."""
    digest = hashlib.sha256()
    for name in ("meta.json", "part.urdf", "part.obj", "texture.png"):
        path = meta.folder / name
        digest.update(path.read_bytes() if path.is_file() else b"-")
    setup = {
        "method": CACHE_VERSION,
        "constants": [ROTATION_TOLERANCE_DEG, JITTER_DEG, DEPTH_LEVELS_PER_MM, DEPTH_CLIP_LEVELS,
                      FOREGROUND_M, PIXEL_LEVELS, BLUR_PX, MIN_FLOOR_APPEARANCE,
                      MIN_FLOOR_SILHOUETTE],
        "views": {k: [repr(v.spec), v.frames, v.below_belt] for k, v in pool.items()},
        "marks": [config.camera1_frames, config.cycle.arrival_spacing, repr(config.conveyor),
                  list(config.input_xy), repr(config.table), repr(config.arm)],
        "noise": [config.lighting.rgb_noise_std, config.lighting.depth_noise_std],
        "grid": [int(yaws), float(scale), int(seed)],
    }  # fmt: skip
    digest.update(json.dumps(setup, sort_keys=True).encode())
    return f"{meta.part_id}-{digest.hexdigest()[:20]}"


def _save(path: Path, a: _PartAnalysis) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    header = {
        "part_id": a.part_id, "part_class": a.part_class,
        "states": [[s.face_down, s.yaw_rad] for s in a.states],
        "face_names": {str(k): v for k, v in a.face_names.items()},
        "up_names": {str(k): v for k, v in a.up_names.items()},
        "images": [list(i) for i in a.images],
    }  # fmt: skip
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")  # one writer per process
    np.savez_compressed(
        tmp, header=np.array(json.dumps(header)), distance=a.distance, floor=a.floor,
        conflicts=a.conflicts,
    )  # fmt: skip
    tmp.replace(path)


def _load(path: Path) -> _PartAnalysis | None:
    try:
        with np.load(path) as data:
            h = json.loads(str(data["header"]))
            return _PartAnalysis(
                h["part_id"], h["part_class"],
                [ArrivalState(h["part_id"], int(f), float(y)) for f, y in h["states"]],
                {int(k): v for k, v in h["face_names"].items()},
                {int(k): v for k, v in h["up_names"].items()},
                [(str(n), int(k)) for n, k in h["images"]],
                data["distance"], data["floor"], data["conflicts"],
            )  # fmt: skip
    except (OSError, ValueError, KeyError):
        return None  # a damaged cache entry is measured again


def _analyse(config, part_ids, pool, yaws, scale, seed, cache_dir=None) -> list[_PartAnalysis]:
    from cell.parts import load_part_meta

    if not part_ids:
        raise CellConfigError("the identifiability bound needs at least one part", field="parts")
    if int(yaws) < 1:
        raise CellConfigError("yaws must be >= 1", field="yaws", value=yaws)
    if not 0.1 <= float(scale) <= 1.0:
        raise CellConfigError("scale must be in [0.1, 1]", field="scale", value=scale)
    metas = [load_part_meta(pid) for pid in part_ids]
    out: list[_PartAnalysis | None] = [None] * len(metas)
    paths: list[Path | None] = [None] * len(metas)
    if cache_dir is not None:
        for i, meta in enumerate(metas):
            paths[i] = Path(cache_dir) / f"{_cache_key(config, meta, pool, yaws, scale, seed)}.npz"
            if paths[i].is_file():
                out[i] = _load(paths[i])
    missing = [i for i, a in enumerate(out) if a is None]
    if missing:
        renderer = ArrivalRenderer(config, pool, scale)
        try:
            for i in missing:
                out[i] = _analyse_part(renderer, metas[i], int(yaws), seed)
                if paths[i] is not None:
                    _save(paths[i], out[i])
        finally:
            renderer.close()
    return out


def identifiability_bound(
    config: CellConfig,
    part_ids: Sequence[str],
    *,
    yaws: int = 12,
    scale: float = 0.5,
    seed: int = 0,
    cache_dir: str | Path | None = DEFAULT_CACHE,
) -> dict:
    """The bound of the configured layout (camera 1 plus ``[arrival_views]``).

    Args:
        config: The cell layout.
        part_ids: Part types the arrivals are drawn from.
        yaws: Yaws per resting face, evenly spaced.
        scale: Render size relative to the cameras' own (0.5 halves width and height).
        seed: Seed of the noise-floor renders.
        cache_dir: Each part's analysis is kept here, keyed by everything it depends on (the
            part's files, the views, the marks, the method), so a second call renders nothing;
            ``None`` renders every time.

    Returns:
        ``{"overall": b, "WP1": ..., "WP2": ..., "WP3": ..., "capped_by": [...], "by_part":
        {...}, "views": [...]}`` for the classes present.
    """
    pool = configured_views(config)
    analyses = _analyse(config, part_ids, pool, yaws, scale, seed, cache_dir)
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
    cache_dir: str | Path | None = DEFAULT_CACHE,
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
    analyses = _analyse(config, part_ids, used_pool, yaws, scale, seed, cache_dir)
    return {name: _bound(analyses, views) for name, views in layouts.items()}
