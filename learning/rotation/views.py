"""What the side views and the camera below the belt say about a rotation hypothesis.

Where it sits: the cell's perception puts into a descriptor what the input station's cameras saw
of each face of the part's estimated box (:class:`perception.base.BoxViews`, read through the
:class:`perception.base.BoxViewDescriptor` Protocol). A hypothesis is a goal orientation of the
estimated frame, ``R_world_goal``: it sends each seen face's outward normal n to the world
direction ``g = R_world_goal n`` it will face once placed. It predicts what that face shows:

* the face it sends up (g = +z) is the target face, whose colours camera 2's target image shows;
* every identified part (a success pins the whole pose: camera 1 the top, the oblique cameras
  the sides, the camera below the belt the face lying down) is kept as a signature, its faces
  by the direction each faced at the goal (:class:`FaceModels`, in the memory's state); a
  hypothesis of part type P predicts each seen face to look like the face of P's
  best-matching signature that faced the direction the hypothesis sends it to (or, where none
  faced it exactly, like that signature's faces around it, pooled: a prism's sides).

:func:`view_agreement` scores a hypothesis by how well the seen faces agree with its
predictions: colours are compared by chromaticity (shading of a side changes its brightness, not
its hue), share-weighted, both ways.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import NamedTuple

import numpy as np
from numba import njit

from perception.base import BoxViewDescriptor, BoxViews, KeyAtomDescriptor

__all__ = [
    "ColourSet",
    "FaceModels",
    "ViewScore",
    "box_views_of",
    "colour_agreement",
    "face_agreement",
    "faces_alike",
    "target_colours",
    "up_face_agreement",
    "view_agreement",
]

CHROMA_SIGMA = 0.05  # chromaticity difference of one colour seen twice [1]
POSITION_SIGMA_M = 0.012  # offset of one colour's centroid seen twice (partial views) [m]
# The same, for telling one face's turns apart against the target image (whose places are a
# top view's, exact): half the above orders a tilt's yaws better (dev seeds 0/1 without memory:
# 0.81 -> 0.82 first decisions) where comparing part types at it would mistake look-alikes.
YAW_POSITION_SIGMA_M = 0.006
SAME_DIRECTION = 0.9  # cosine from which two goal directions are the same face (30 deg apart: not)
# Cosine within which a signature's faces are pooled to predict a face none of them faces
# exactly (a prism's sides, labelled by the estimated box's axes, turn by sixths between
# sightings): the colours' places, in the goal's axes, still tell where each mark must lie.
NEAR_DIRECTION = 0.45
MIN_FACE_PX = 40  # fewer seen pixels: the face says nothing


# (share, chromaticity, centroid in the goal's world axes [m]; NaN where unknown)
Colours = list[tuple[float, tuple[float, float, float], tuple[float, float, float]]]
_NO_POSITION = (math.nan, math.nan, math.nan)


class ViewScore(NamedTuple):
    """How a hypothesis' predictions fare against the seen faces.

    Attributes:
        score: Mean over the compared faces of ``2 a - 1`` (a in [0, 1] the agreement); 0 when
            nothing could be compared.
        compared: Faces compared.
    """

    score: float
    compared: int


def _chroma(rgb) -> tuple[float, float, float]:
    r, g, b = (float(v) for v in rgb)
    s = max(r + g + b, 1.0)
    return (r / s, g / s, b / s)


def box_views_of(descriptor) -> BoxViews | None:
    if isinstance(descriptor, BoxViewDescriptor):
        return descriptor.box_views
    return None


def _face_colours(face, R_world_goal: np.ndarray | None = None) -> Colours:
    """A seen face's colours, each centroid turned into the goal's world axes (the hypothesis
    ``R_world_goal`` applied to the estimated frame)."""
    out = []
    for c in face.colours:
        pos = _NO_POSITION
        if R_world_goal is not None:
            pos = tuple(float(v) for v in np.asarray(R_world_goal) @ np.asarray(c.centroid_m))
        out.append((float(c.share), _chroma(c.rgb), pos))
    return out


def target_colours(descriptor) -> Colours | None:
    """The target face's colours (its genuine frame's key atoms, by area)."""
    if not isinstance(descriptor, KeyAtomDescriptor) or not descriptor.frames:
        return None
    atoms = list(descriptor.frames[descriptor.genuine])
    total = float(sum(a.area_px for a in atoms))
    if total <= 0:
        return None
    # The target image shows the face up at the goal: its atoms' (x, y) are goal positions.
    return [
        (a.area_px / total, _chroma(a.rgb), (*map(float, a.centroid_m), math.nan)) for a in atoms
    ]


class ColourSet(NamedTuple):
    """A colour list as arrays (what the comparisons run on): shares (n,), chromaticities
    (n, 3), centroids (n, 3; NaN where unknown)."""

    share: np.ndarray
    chroma: np.ndarray
    pos: np.ndarray

    @classmethod
    def of(cls, colours: Colours) -> ColourSet:
        if isinstance(colours, ColourSet):
            return colours
        if not colours:
            return cls(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)))
        return cls(
            np.array([x[0] for x in colours], float),
            np.array([x[1] for x in colours], float),
            np.array([x[2] for x in colours], float),
        )

    def select(self, keep: np.ndarray) -> ColourSet:
        return ColourSet(self.share[keep], self.chroma[keep], self.pos[keep])

    def without_positions(self) -> ColourSet:
        return ColourSet(self.share, self.chroma, np.full_like(self.pos, np.nan))


@njit(cache=True)
def _set_agreement_arrays(a_share, a_chroma, a_pos, b_share, b_chroma, b_pos, sigma, sigma_m,
                          both):  # fmt: skip
    # Every (a, b) colour pair: this runs thousands of times per decision (every hypothesis
    # against every seen face), on a few colours each, where numpy's per-call overhead was most
    # of a decision's time. The kernel is symmetric, so one pass serves both ways: each colour
    # of a by its best in b, each colour of b by its best in a. Unknown coordinates (NaN) of a
    # centroid are left out of its offset.
    na, nb = a_share.shape[0], b_share.shape[0]
    if na == 0 or nb == 0:
        return 0.0
    row = np.full(na, -1.0)
    col = np.full(nb, -1.0)
    for i in range(na):
        for j in range(nb):
            dc2 = 0.0
            d2 = 0.0
            for d in range(3):
                x = a_chroma[i, d] - b_chroma[j, d]
                dc2 += x * x
                y = b_pos[j, d] - a_pos[i, d]
                if np.isfinite(y):
                    d2 += y * y
            k = math.exp(-0.5 * dc2 / sigma**2 - 0.5 * d2 / sigma_m**2)
            row[i] = max(row[i], k)
            col[j] = max(col[j], k)
    ab = 0.0
    for i in range(na):
        ab += a_share[i] * row[i]
    ab /= max(a_share.sum(), 1e-9)
    if not both:
        return ab
    ba = 0.0
    for j in range(nb):
        ba += b_share[j] * col[j]
    ba /= max(b_share.sum(), 1e-9)
    return 0.5 * (ab + ba)


def _set_agreement(a: ColourSet, b: ColourSet, sigma: float, sigma_m: float,
                   both: bool = True) -> float:  # fmt: skip
    return _set_agreement_arrays(a.share, a.chroma, a.pos, b.share, b.chroma, b.pos,
                                 float(sigma), float(sigma_m), bool(both))  # fmt: skip


def colour_agreement(a: Colours | ColourSet, b: Colours | ColourSet, sigma: float = CHROMA_SIGMA,
                     sigma_m: float = POSITION_SIGMA_M) -> float:  # fmt: skip
    """Share-weighted agreement of two colour sets in [0, 1]: each colour of one set scored by
    the best colour of the other, ``exp(-dc^2 / 2 sigma^2) exp(-dp^2 / 2 sigma_m^2)`` (dc the
    chromaticity difference, dp the centroids' offset over the coordinates both know),
    averaged both ways. Where a face shows marks, their place tells its turns apart."""
    return _set_agreement(ColourSet.of(a), ColourSet.of(b), sigma, sigma_m)


def _base_colour(box: BoxViews) -> tuple[float, float, float] | None:
    """The part's body colour: the chromaticity with the most seen pixels over all faces."""
    best, best_px = None, 0.0
    for face in box.faces:
        for c in face.colours:
            px = c.share * face.px
            if px > best_px:
                best, best_px = _chroma(c.rgb), px
    return best


def face_agreement(seen: Colours | ColourSet, predicted: Colours | ColourSet, base,
                   min_share: float = 0.05, both: bool = True,
                   sigma_m: float = POSITION_SIGMA_M) -> float:  # fmt: skip
    """Agreement of a seen face with a predicted one in [0, 1]: half the whole colour sets'
    (:func:`colour_agreement`), half their marks' (the colours other than the body colour
    ``base``): both plain agree, marks against a plain face do not, marks against marks by
    colour and place. The body colour covers most of a face, so without the second half a
    part's faces would all look alike. ``both=False`` scores the seen colours only (each by
    the best predicted one): a prediction pooled from several faces shows more than one face.
    """
    a, b = ColourSet.of(seen), ColourSet.of(predicted)
    has_base = base is not None
    base_arr = np.asarray(base, float) if has_base else _NO_BASE
    return _face_agreement_arrays(a.share, a.chroma, a.pos, b.share, b.chroma, b.pos, base_arr,
                                  has_base, float(min_share), bool(both), CHROMA_SIGMA,
                                  float(sigma_m))  # fmt: skip


_NO_BASE = np.zeros(3)


@njit(cache=True)
def _marks_arrays(chroma, base, has_base, sigma):
    keep = np.ones(chroma.shape[0], np.bool_)
    if has_base:
        for i in range(chroma.shape[0]):
            d2 = 0.0
            for d in range(3):
                x = chroma[i, d] - base[d]
                d2 += x * x
            keep[i] = d2 > (2 * sigma) ** 2
    return keep


@njit(cache=True)
def _face_agreement_arrays(a_share, a_chroma, a_pos, b_share, b_chroma, b_pos, base, has_base,
                           min_share, both, sigma, sigma_m):  # fmt: skip
    # face_agreement on arrays, compiled (see _set_agreement_arrays for why).
    whole = _set_agreement_arrays(a_share, a_chroma, a_pos, b_share, b_chroma, b_pos, sigma,
                                  sigma_m, both)  # fmt: skip
    ka = _marks_arrays(a_chroma, base, has_base, sigma)
    kb = _marks_arrays(b_chroma, base, has_base, sigma)
    ss = a_share[ka].sum()
    sp = b_share[kb].sum()
    if ss < min_share and sp < min_share:
        marks = 1.0
    elif ss < min_share or sp < min_share:
        marks = 0.0
    else:
        marks = _set_agreement_arrays(a_share[ka], a_chroma[ka], a_pos[ka], b_share[kb],
                                      b_chroma[kb], b_pos[kb], sigma, sigma_m, both)  # fmt: skip
    return 0.5 * (whole + marks)


class FaceModels:
    """What every identified part looked like, face by face, by the world direction each face
    faced at the goal (target face up at the target yaw): one signature per part, with the
    part type the learner held (JSON-able for the memory's state).

    A hypothesis "part type P, goal R" is compared with P's own signatures only, those that
    look most like the part whatever its orientation (:meth:`shortlist`, a few per type):
    compared with any type's, a look-alike type's signature (the same designs on other faces)
    outscores the right pose of a type that has none yet, and that type is then never learned.
    """

    def __init__(self, data: dict | None = None, keep: int = 400, shortlist: int = 3) -> None:
        parts = (data or {}).get("parts", []) if isinstance(data, dict) else []
        self.parts: list[dict] = [p for p in parts if isinstance(p, dict) and "faces" in p]
        self.keep = int(keep)
        self.k = int(shortlist)
        self._shortlist: tuple | None = None
        self._by_goal: tuple | None = None  # (box, {goal key: seen faces and signature score})
        self._sets: dict[int, tuple] = {}  # id(part) -> (part, its faces as ColourSets, placeless)
        self._directions: dict[int, tuple] = {}  # id(signature) -> (it, its face directions)

    def to_json(self) -> dict:
        return {"parts": self.parts}

    def __len__(self) -> int:
        return len(self.parts)

    def add(self, part_type: str, box: BoxViews, R_world_goal: np.ndarray) -> None:
        """Every seen face of an identified part, by the direction ``R_world_goal`` sends it."""
        R = np.asarray(R_world_goal, float)
        faces = []
        for face in box.faces:
            if face.px < MIN_FACE_PX or not face.colours:
                continue
            g = R @ np.asarray(face.normal_xyz)
            colours = [[round(s, 4), [round(v, 4) for v in c], [round(v, 5) for v in p]]
                       for s, c, p in _face_colours(face, R)]  # fmt: skip
            faces.append([[round(float(v), 4) for v in g], colours])
        if len(faces) >= 2:
            self.parts.append({"type": part_type, "faces": faces})
            del self.parts[: max(0, len(self.parts) - self.keep)]
        self._shortlist = None
        self._by_goal = None

    def goal_cache(self, box: BoxViews) -> dict:
        """Per-sighting cache of what the goal orientation decides (the seen faces turned to the
        goal, and per part type its best signature's agreement): every hypothesis with the same
        tilt and yaw shares it, and a decision ranks thousands of them."""
        if self._by_goal is None or self._by_goal[0] is not box:
            self._by_goal = (box, {})
        return self._by_goal[1]

    def directions(self, sig) -> np.ndarray:
        """A shortlisted signature's face directions at its goal, (m, 3), made once per
        signature while the shortlist stands."""
        hit = self._directions.get(id(sig))
        if hit is None or hit[0] is not sig:
            hit = (sig, np.array([gs for gs, _ in sig], float).reshape(-1, 3))
            self._directions[id(sig)] = hit
        return hit[1]

    def _signature(self, k: int) -> list[tuple[np.ndarray, ColourSet]]:
        part = self.parts[k]
        hit = self._sets.get(id(part))
        if hit is None or hit[0] is not part:
            sig = [
                (np.asarray(g, float), ColourSet.of([(float(s), tuple(c), tuple(p))
                                                     for s, c, p in cols]))
                for g, cols in part["faces"]
            ]  # fmt: skip
            # The part dict is kept with its arrays: an id is only reused once it is freed.
            hit = (part, sig, [c.without_positions() for _, c in sig])
            self._sets[id(part)] = hit
        return hit[1]

    def _placeless(self, k: int) -> list[ColourSet]:
        self._signature(k)
        return self._sets[id(self.parts[k])][2]

    def shortlist(self, box: BoxViews) -> dict[str, list[list[tuple[np.ndarray, ColourSet]]]]:
        """Per part type, its ``k`` signatures most like ``box`` whatever the orientation: each
        seen face scored by the best face of the signature (colours only, no places),
        averaged."""
        if self._shortlist is not None and self._shortlist[0] is box:
            return self._shortlist[1]
        base = _base_colour(box)
        seen = [ColourSet.of(_face_colours(f)) for f in box.faces
                if f.px >= MIN_FACE_PX and f.colours]  # fmt: skip
        live = {id(p) for p in self.parts}
        self._sets = {k: v for k, v in self._sets.items() if k in live}
        self._directions = {}
        scored: dict[str, list[tuple[float, int]]] = {}
        for k in range(len(self.parts)):
            sig = self._placeless(k)
            if not seen or not sig:
                continue
            a = np.mean([max(face_agreement(f, g, base) for g in sig) for f in seen])
            scored.setdefault(str(self.parts[k]["type"]), []).append((float(a), k))
        out = {}
        for part_type, ks in scored.items():
            ks.sort(key=lambda t: -t[0])
            out[part_type] = [self._signature(k) for _, k in ks[: self.k]]
        self._shortlist = (box, out)
        return out


def _seen_at(box: BoxViews, R: np.ndarray, models: FaceModels, faces=None) -> tuple:
    """The seen faces turned to the goal ``R`` (colours, goal direction), and the per-type
    memo of signature agreements, from the sighting's cache."""
    wanted = None if faces is None else set(faces)
    cache = models.goal_cache(box)
    key = (np.round(R, 9).tobytes(), None if wanted is None else tuple(sorted(wanted)))
    if key not in cache:
        seen = []
        for face, colours, centroids, normal in _box_faces(box, cache):
            if wanted and face.face not in wanted:
                continue
            # Each centroid turned into the goal's axes (as _face_colours does, all at once).
            pos = np.array([R @ c for c in centroids]) if len(centroids) else centroids
            seen.append((colours._replace(pos=pos), R @ normal))
        cache[key] = (seen, {})
    return cache[key]


def _box_faces(box: BoxViews, cache: dict) -> list:
    """The sighting's comparable faces as arrays, made once per sighting (every hypothesis
    turns the same faces): (face, its colours placeless, centroids (n, 3) in the estimated
    frame, outward normal)."""
    hit = cache.get("faces")
    if hit is None:
        hit = []
        for face in box.faces:
            if face.px < MIN_FACE_PX or not face.colours:
                continue
            centroids = np.array([np.asarray(c.centroid_m, float) for c in face.colours])
            hit.append((face, ColourSet.of(_face_colours(face)), centroids,
                        np.asarray(face.normal_xyz)))  # fmt: skip
        cache["faces"] = hit
    return hit


def faces_alike(box: BoxViews, models: FaceModels, names: Iterable[str]) -> bool | None:
    """Whether the seen faces ``names`` all show one body colour: each one's most-seen
    chromaticity within two :data:`CHROMA_SIGMA` of every other's. ``None`` below two faces
    seen. Only the body colour counts: a neighbouring face's colours bleed into a seen face
    where the estimated box does not fit the part (a triangle's sides), so marks would mislead."""
    wanted = set(names)
    body = [colours.chroma[int(np.argmax(colours.share))]
            for face, colours, _, _ in _box_faces(box, models.goal_cache(box))
            if face.face in wanted and len(colours.share)]  # fmt: skip
    if len(body) < 2:
        return None
    body = np.asarray(body, float)
    spread = np.linalg.norm(body[:, None, :] - body[None, :, :], axis=-1)
    return bool(spread.max() <= 2.0 * CHROMA_SIGMA)


def _box_base_colour(box: BoxViews, models: FaceModels):
    """:func:`_base_colour`, once per sighting."""
    cache = models.goal_cache(box)
    if "base" not in cache:
        cache["base"] = _base_colour(box)
    return cache["base"]


def _predicted_agreement(colours: ColourSet, sig, base, dots: np.ndarray) -> float | None:
    """A seen face (colours in the goal's axes) against a signature, given ``dots``, the
    signature's face directions dotted with the seen face's direction at the goal: its face
    facing the same way, else its faces within :data:`NEAR_DIRECTION` pooled (the seen
    colours scored against them, one way); ``None`` when none faces near it."""
    if not len(dots):
        return None
    best = int(np.argmax(dots))
    if dots[best] <= NEAR_DIRECTION:
        return None
    if dots[best] > SAME_DIRECTION:
        return face_agreement(colours, sig[best][1], base)
    near = [sig[i][1] for i in np.flatnonzero(dots > NEAR_DIRECTION)]
    pooled = ColourSet(*(np.concatenate([getattr(c, f) for c in near]) for f in ColourSet._fields))
    return face_agreement(colours, pooled, base, both=False)


def up_face_agreement(
    box: BoxViews | None,
    R_world_goal: np.ndarray,
    target: Colours | ColourSet | None,
    models: FaceModels,
) -> float | None:
    """Agreement in [0, 1] of the seen face that the goal ``R_world_goal`` sends up with the
    target face's colours and places (:func:`face_agreement`), or ``None`` when no seen face
    goes up or there is no target. The places tell the turns of one face apart wherever its
    marks are off its centre: the yaw of a tilt from the views alone."""
    if box is None or target is None:
        return None
    target = ColourSet.of(target)
    if not len(target.share):
        return None
    seen, _ = _seen_at(box, np.asarray(R_world_goal, float), models)
    ups = [c for c, g in seen if g[2] > SAME_DIRECTION]
    if not ups:
        return None
    base = _box_base_colour(box, models)
    return face_agreement(ups[0], target, base, sigma_m=YAW_POSITION_SIGMA_M)


def view_agreement(
    box: BoxViews | None,
    R_world_goal: np.ndarray,
    part_type: str,
    target: Colours | ColourSet | None,
    models: FaceModels,
    faces: Iterable[str] | None = None,
) -> ViewScore:
    """How well the seen faces agree with what the hypothesis ``R_world_goal`` (part type
    ``part_type``) predicts for them (see the module docstring): the face it sends up against
    the target's colours and places, and every seen face against the face of the best of the
    shortlisted signatures of ``part_type`` (:meth:`FaceModels.shortlist`) that faced the same
    way at the goal. ``score`` is the mean of ``2 a - 1`` over the faces compared."""
    if box is None:
        return ViewScore(0.0, 0)
    R = np.asarray(R_world_goal, float)
    base = _box_base_colour(box, models)
    seen, by_type = _seen_at(box, R, models, faces)
    if part_type not in by_type:
        best, best_n = None, 0
        seen_g = np.array([g for _, g in seen], float).reshape(-1, 3)
        for sig in models.shortlist(box).get(part_type, ()) if len(models) else ():
            t, m = 0.0, 0
            # Every seen face's direction against every face of the signature, at once.
            dots = models.directions(sig) @ seen_g.T
            for j, (colours, _) in enumerate(seen):
                a = _predicted_agreement(colours, sig, base, dots[:, j])
                if a is not None:
                    t += 2.0 * a - 1.0
                    m += 1
            if m >= 2 and (best is None or t > best):
                best, best_n = t, m
        by_type[part_type] = (best, best_n)
    best, best_n = by_type[part_type]
    total, n = 0.0, 0
    target = None if target is None else ColourSet.of(target)
    if target is not None and len(target.share):
        for colours, g in seen:
            if g[2] > SAME_DIRECTION:
                total += 2.0 * face_agreement(colours, target, base) - 1.0
                n += 1
    if best is not None:
        total += best
        n += best_n
    return ViewScore(total / n if n else 0.0, n)
