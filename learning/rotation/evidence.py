"""Evidence from camera 1's descriptor for the rotation learner (seed 000 §II, §IV eq. 9).

Where it sits: :mod:`learning.rotation.inference` asks this module what the query descriptor
says about a hypothesis: the in-plane yaw between two descriptors, the eq. 9 votes of the key
atoms shared with a part type's target descriptor, and the colour-label overlap (co-cluster)
with a part type's known faces. It reads perception only through the Protocols of
:mod:`perception.base` (:class:`~perception.base.KeyAtomDescriptor`,
:class:`~perception.base.LabelAligner`, :class:`~perception.base.YawEstimator`); a describer or
descriptor without them gives no such evidence, and the footprint still gives a yaw.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import NamedTuple

import numpy as np

from perception.base import FaceDescriber, KeyAtomDescriptor, LabelAligner, YawEstimator

__all__ = [
    "SideAtom",
    "atom_alignment",
    "descriptor_yaw",
    "eq9_votes",
    "label_mapping",
    "label_shares",
    "object_overlap",
    "rank_by_alignment",
    "side_yaw_agreement",
    "tilt_bringing_up",
]


def label_mapping(describer, query, reference) -> dict[int, int]:
    """The describer's map of the query's colour labels onto the reference's ({} without one)."""
    return describer.align(query, reference) if isinstance(describer, LabelAligner) else {}


def descriptor_yaw(describer, query, stored) -> tuple[float, bool]:
    """In-plane yaw taking ``query``'s view onto ``stored``'s [rad], and whether it is known
    only modulo a half turn (the footprints' long axes)."""
    if (
        isinstance(describer, FaceDescriber)
        and isinstance(describer, YawEstimator)
        and isinstance(query, describer.descriptor_type)
        and isinstance(stored, describer.descriptor_type)
    ):
        est = describer.relative_yaw(query, stored)
        return float(est.yaw_rad), bool(est.ambiguous)
    yaw = float(stored.geometry.yaw_rad - query.geometry.yaw_rad)
    return (yaw + math.pi / 2) % math.pi - math.pi / 2, True


def label_shares(descriptor) -> dict[int, float] | None:
    """Each colour label's share of the object's area over the series (None without atoms)."""
    if not isinstance(descriptor, KeyAtomDescriptor):
        return None
    return {int(k): float(v[0]) for k, v in descriptor.label_stats.items()}


def object_overlap(describer, descriptor, references: dict[str, Iterable]) -> dict[str, float]:
    """Per part type, the best colour-label overlap of ``descriptor`` with its references (the
    target descriptor and the identified faces O^C): sum over labels of min(area shares), after
    mapping the query's labels onto each reference's."""
    share_q = label_shares(descriptor)
    if share_q is None:
        return {}
    out = {}
    for part_type, ds in references.items():
        best = 0.0
        for d in ds:
            share_r = label_shares(d)
            if share_r is None:
                continue
            mapping = label_mapping(describer, descriptor, d)
            mapped: dict[int, float] = {}
            for label, v in share_q.items():
                m = mapping.get(label, label)
                mapped[m] = mapped.get(m, 0.0) + v
            best = max(best, sum(min(v, share_r.get(k, 0.0)) for k, v in mapped.items()))
        out[part_type] = best
    return out


def tilt_bringing_up(axis: int, sign: int) -> str:
    """Name of the quarter-turn tilt that brings estimated axis ``sign * e_axis`` up."""
    # rot_y(-90) takes +x to +z, rot_y(+90) takes -x up; rot_x(a) e_y = (0, cos a, sin a):
    # a = +90 puts +y on +z.
    if axis == 0:
        return "y-90" if sign > 0 else "y+90"
    return "x+90" if sign > 0 else "x-90"


def eq9_votes(describer, descriptor, target_descriptor, R_pick: np.ndarray, extents) -> dict:
    """Eq. 9 votes of the key atoms shared with the target descriptor.

    Atoms of the genuine frame shared with the target vote for "the target face is up" (by
    their area share) and, when they carry it, their Procrustes angle is the yaw. An atom that
    an oblique arrival frame shows beyond the top face, with a target colour the top face
    lacks, votes for the quarter-turn tilt that brings that side up (the side facing -V^in).

    The serial frames are whatever the descriptor holds besides the genuine one (none for a
    single top view: then only the top face votes).

    Returns:
        ``{"tilt": {tilt name: vote}, "psi": yaw or None, "vectors": (...), "sides": (...)}``;
        the vectors are (label, weight, V = V^T - V^in) of the heaviest shared atoms, for the
        logs; the sides are :class:`SideAtom` records of the side atoms that voted, which
        :func:`side_yaw_agreement` turns into an order of the voted tilt's yaws.
    """
    votes: dict[str, float] = {}
    sides: list[SideAtom] = []
    out = {"tilt": votes, "psi": None, "vectors": (), "sides": ()}
    T = target_descriptor
    if (
        T is None
        or not isinstance(descriptor, KeyAtomDescriptor)
        or type(T) is not type(descriptor)
    ):
        return out
    frames = descriptor.frames
    genuine = descriptor.genuine
    if not 0 <= genuine < len(frames):
        return out
    target_labels = {f.label: f for f in T.formulas}
    if not target_labels:
        return out
    mapping = label_mapping(describer, descriptor, T)
    half = extents[:2] / 2
    top_area = 0.0
    shared_area = 0.0
    vectors = []
    t_area = sum(f.atom.area_px for f in T.formulas) or 1.0
    for k, atoms in enumerate(frames):
        for a in sorted(atoms, key=lambda a: -a.area_px):
            label = mapping.get(a.label, a.label)
            uv = R_pick[:2, :2].T @ np.asarray(a.centroid_m)  # estimated-frame (x, y)
            beyond = np.abs(uv) / np.maximum(half, 1e-3)
            on_side = bool(beyond.max() > 0.8) and k != genuine
            if k == genuine:
                top_area += a.area_px
                if label in target_labels:
                    f = target_labels[label]
                    shared_area += min(a.area_px, f.atom.area_px * 1.0)
                    V = np.asarray(f.atom.centroid_m) - np.asarray(a.centroid_m)  # eq. 9
                    vectors.append((label, float(f.weight), tuple(np.round(V, 4))))
            elif (
                on_side
                and label in target_labels
                and label not in {mapping.get(b.label, b.label) for b in frames[genuine]}
            ):
                # A side face shows a target colour the top face lacks: the side facing
                # -V^in (away from the centre) is a candidate target face.
                axis = int(np.argmax(beyond))
                sign = 1 if uv[axis] > 0 else -1
                name = tilt_bringing_up(axis, sign)
                w = a.area_px / t_area
                votes[name] = votes.get(name, 0.0) + min(w * 4, 1.0)
                f = target_labels[label]
                along = 1 - axis  # the side's in-plane axis that stays horizontal when it is up
                sides.append(SideAtom(name, label, along, float(uv[along]), min(w * 4, 1.0),
                                      tuple(f.atom.centroid_m)))  # fmt: skip
                V = np.asarray(f.atom.centroid_m) - np.asarray(a.centroid_m)
                vectors.append((label, float(f.weight), tuple(np.round(V, 4))))
    if top_area > 0:
        top_share = min(shared_area / max(top_area, 1.0), shared_area / t_area)
        votes["id"] = votes.get("id", 0.0) + top_share
        if top_share > 0.5:
            psi, ambiguous = descriptor_yaw(describer, descriptor, T)
            if not ambiguous:
                out["psi"] = psi
    vectors.sort(key=lambda v: -v[1])
    out["vectors"] = tuple(vectors[:6])
    out["sides"] = tuple(sides)
    return out


class SideAtom(NamedTuple):
    """A target colour seen on a side face in a serial frame (eq. 9's side evidence).

    Attributes:
        tilt: The quarter-turn tilt that brings that side up.
        label: Its colour label (the target's, after alignment).
        along: Estimated axis (0 = x, 1 = y) along the side, horizontal once the side is up.
        along_m: The atom's coordinate on that axis, from the part's centre [m].
        weight: Its vote.
        target_centroid_m: The target atom's centroid relative to the target face's centre,
            world (x, y) at the place station [m].
    """

    tilt: str
    label: int
    along: int
    along_m: float
    weight: float
    target_centroid_m: tuple[float, float]


def side_yaw_agreement(sides, tilt: str, R_world_goal: np.ndarray) -> float:
    """How well the side atoms seen for ``tilt`` land on the target's atoms of their colour
    with the part turned to ``R_world_goal`` (the goal orientation of the estimated frame).

    Once the side is up, the estimated axis along it lies horizontal, along
    d = (R_world_goal e_along)_xy; a side atom at coordinate a on that axis then lies at a d
    from the centre, so the target atom's projection c^T . d must agree with a in sign (a
    half turn flips it). Returns sum of weight * a * (c^T . d) [m^2]: > 0 for agreement, 0
    without side atoms for this tilt.
    """
    total = 0.0
    for side in sides:
        if side.tilt != tilt:
            continue
        d = np.asarray(R_world_goal)[:2, side.along]
        total += side.weight * side.along_m * float(np.dot(side.target_centroid_m, d))
    return total


def _genuine_atoms(descriptor) -> list:
    return list(descriptor.frames[descriptor.genuine]) if descriptor.frames else []


def atom_alignment(describer, query, reference, yaw: float) -> float | None:
    """How well ALL the top-face key atoms of ``query``, turned by ``yaw``, land on
    ``reference``'s, colour and position: 1 when every atom lies on one of the same colour.

    Each genuine-frame key atom (colour label after :func:`label_mapping`, area, centroid
    relative to the object centre) is scored by the distance d to the nearest atom of its colour
    in the other descriptor, ``1 - min(d, D)^2 / D^2`` with D a third of the longer footprint
    side (D when no atom has its colour); the area-weighted mean is taken both ways (query onto
    reference with R(yaw), reference onto query with R(-yaw)) and averaged. Unlike the
    Procrustes yaw of :func:`perception.mln.relative_yaw`, it needs no pairing of formulas and
    no atom off the centre: it tells the half (or quarter) turns of a footprint apart whenever
    the face's colours are not symmetric under them.

    Returns:
        The score in [0, 1], or ``None`` when either descriptor has no key atoms.
    """
    if not (isinstance(query, KeyAtomDescriptor) and isinstance(reference, KeyAtomDescriptor)):
        return None
    qa, ra = _genuine_atoms(query), _genuine_atoms(reference)
    if not qa or not ra:
        return None
    mapping = label_mapping(describer, query, reference)
    scale = max(max(query.geometry.size_m), max(reference.geometry.size_m), 1e-3) / 3.0
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s], [s, c]])
    q_labels = np.array([mapping.get(a.label, a.label) for a in qa])
    r_labels = np.array([a.label for a in ra])
    q_xy = np.array([a.centroid_m for a in qa], float) @ R.T  # turned into reference's view
    r_xy = np.array([a.centroid_m for a in ra], float)
    q_w = np.array([a.area_px for a in qa], float)
    r_w = np.array([a.area_px for a in ra], float)

    def one_way(src_xy, src_lab, src_w, dst_xy, dst_lab) -> float:
        total = 0.0
        for xy, lab, w in zip(src_xy, src_lab, src_w, strict=True):
            same = dst_lab == lab
            d = float(np.min(np.linalg.norm(dst_xy[same] - xy, axis=1))) if same.any() else scale
            total += w * (1.0 - min(d, scale) ** 2 / scale**2)
        return total / max(float(src_w.sum()), 1e-9)

    return 0.5 * float(
        one_way(q_xy, q_labels, q_w, r_xy, r_labels) + one_way(r_xy, r_labels, r_w, q_xy, q_labels)
    )


def rank_by_alignment(describer, query, reference, yaws, margin: float = 0.05) -> list[int]:
    """Indices of ``yaws`` [rad], best-aligned first (:func:`atom_alignment`); yaws within
    ``margin`` of the best keep their given order, as do all of them without key atoms."""
    scores = [atom_alignment(describer, query, reference, y) for y in yaws]
    if any(v is None for v in scores):
        return list(range(len(yaws)))
    best = max(scores)
    # Near-ties of the best keep the caller's order (the footprint's own), then the rest by score.

    def key(i: int) -> tuple:
        far = best - scores[i] >= margin
        return (far, -scores[i] if far else 0.0, i)

    return sorted(range(len(yaws)), key=key)
