"""The MLN-based face descriptor of seed 000, §III: formulas, weights (eq. 4-6), matching (eq. 7-8).

Where it sits: camera 1's arrival series -> :mod:`perception.segmentation` (object, genuine frame,
colour correction) -> :mod:`perception.quantize` (labels 1..64) -> :mod:`perception.predicates`
(key atoms, ``ne``) -> here: an :class:`MLNDescriptor` that learning stores (as a plain dict) and
matches, and whose shared key atoms give learning its displacement vectors V = V^T - V^in (eq. 9).

The Markov logic network of one descriptor.
    *Ground atoms* are the neighbour relations ``ne(a, b)`` seen in any frame of the series, as
    unordered label pairs {a, b} (``ne(1,2)`` and ``ne(2,1)`` are one relation, Algorithm 1).
    A frame is a *world* x in {0, 1}^J: which relations hold in it. Each key atom gives a
    *formula* F_i = AND_{b in N_i} ne(a_i, b) (Table I); n_i(x) = 1 when all its atoms hold.
    P(x) = exp(sum_i w_i n_i(x)) / Z (eq. 4).

Weights (eq. 5-6). The pseudo-log-likelihood of the series' worlds x^k,
    PLL(w) = sum_k sum_j log P(X_j = x^k_j | MB(X_j)) - |w|^2 / (2 sigma^2),
    P(X_j = 1 | MB) = sigmoid(s_j),  s_j = sum_{i : j in F_i} w_i m_ij(x),
where m_ij(x) = n_i(x with X_j = 1) (all other atoms of F_i hold; a conjunction is false when
X_j = 0, so n_i(x with X_j = 0) = 0). Its gradient is eq. 6,
    dPLL/dw_i = sum_k sum_{j in F_i} [n_i(x^k) - P(X_j=0|MB) n_i(X_j=0) - P(X_j=1|MB) n_i(X_j=1)]
              - w_i / sigma^2,
maximised with scipy's L-BFGS. The Gaussian prior (as in Alchemy's PLL learning) keeps the
weight of a formula that holds in every frame finite; such a formula ends up heavier than one
seen once, which the frames where it fails pull down.

Labels of a series. Each frame is quantised with the fixed palette; touching segments of one
colour split by a palette threshold are merged (:func:`perception.quantize.merge_similar`), and
labels whose mean colours over the whole series are closer than ``merge_tolerance`` become one
label, so that noise and light do not break one paint into two labels from frame to frame.

Matching (eq. 7-8). The query's labels are first aligned to the candidate's (:meth:`align`: a
label the candidate lacks takes the candidate label of nearest mean colour, within
``colour_tolerance``). The query's worlds are then scored under the candidate's MLN over both
descriptors' atoms: an atom of the candidate's world contributes log P_c(X_j = x_j | MB) (its
Markov blanket is the candidate's formulas that contain it, evaluated on the query's world); a
query atom the candidate never saw contributes log ``p_unseen`` (the candidate's world is
closed). The mean over atoms and query frames is the log pseudo-likelihood per atom. Two
attribute terms (of :class:`perception.mln_describer.MLNDescriber`) make faces with the same
neighbour relations separable:
    * geometry (:meth:`MLNDescriber.log_geometry`): footprint area, length and width on the
      table and the height above it, all metric from depth, so they do not change with the
      camera's distance;
    * layout (:meth:`MLNDescriber.log_attributes`): per label, its share of the area, the
      spread of its pixels along and across the object's long axis and the orientation of its
      key atoms (stripes along or across a face).
The similarity is exp(PLL + geometry + layout); the argmax over candidates is the match (eq. 8),
below ``threshold`` the query is unidentified, and :meth:`MLNDescriber.co_clusters` ranks
candidates by the KL divergence of predicate distributions when nothing matches. The 2-D
baselines see no depth; ``geometry_weight=0`` gives the MLN descriptor without it.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import NamedTuple

import numpy as np

from perception.base import (
    BoxViews,
    FaceDescriptor,
    YawEstimate,
)
from perception.exceptions import InvalidInputError
from perception.mln_weights import (
    CompiledMLN,
    compile_formulas,
)
from perception.quantize import (
    GLOBAL_PALETTE,
    Palette,
)
from perception.segmentation import ObjectGeometry

__all__ = [
    "AtomRecord",
    "CoCluster",
    "Formula",
    "MLNDescriptor",
    "YawEstimate",
    "relative_yaw",
]

PALETTES = ("global", "series")


class AtomRecord(NamedTuple):
    """One key atom in one frame.

    Attributes:
        frame: Index of the frame in the input series.
        label: Colour label 1..64.
        neighbours: Labels of its formula ``ne(label, b)``, background 0 last.
        area_px: Area [px].
        area_m2: Area on the table plane, sum of (z/fx)(z/fy) over its pixels [m^2].
        centroid_px: Centroid relative to the object centre in that frame (du, dv) [px].
        centroid_m: Centroid relative to the object centre on the table plane (dx, dy), world
            axes [m].
        rgb: Mean colour-corrected colour [8-bit levels].
        moments_m2: Second moments (xx, xy, yy) of its pixels about the object centre on the
            table plane, world axes [m^2].
    """

    frame: int
    label: int
    neighbours: tuple[int, ...]
    area_px: int
    area_m2: float
    centroid_px: tuple[float, float]
    centroid_m: tuple[float, float]
    rgb: tuple[float, float, float]
    moments_m2: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def key(self) -> tuple[int, tuple[int, ...]]:
        return (self.label, self.neighbours)

    def to_list(self) -> list:
        return [
            self.frame,
            self.label,
            list(self.neighbours),
            self.area_px,
            self.area_m2,
            list(self.centroid_px),
            list(self.centroid_m),
            list(self.rgb),
            list(self.moments_m2),
        ]

    @classmethod
    def from_list(cls, v: list) -> AtomRecord:
        return cls(
            int(v[0]),
            int(v[1]),
            tuple(int(b) for b in v[2]),
            int(v[3]),
            float(v[4]),
            (float(v[5][0]), float(v[5][1])),
            (float(v[6][0]), float(v[6][1])),
            (float(v[7][0]), float(v[7][1]), float(v[7][2])),
            (float(v[8][0]), float(v[8][1]), float(v[8][2])),
        )


class Formula(NamedTuple):
    """One weighted formula: the conjunction of one key atom's predicates.

    Attributes:
        label: The key atom's colour label.
        neighbours: Labels b of its predicates ``ne(label, b)``.
        weight: Learned weight (eq. 5).
        frames: Number of frames in which a key atom with this formula was seen.
        multiplicity: Key atoms with this formula in the representative frame (pairs of
            centroids are unambiguous only when it is 1).
        atom: The representative key atom (genuine frame if seen there, else the largest).
    """

    label: int
    neighbours: tuple[int, ...]
    weight: float
    frames: int
    multiplicity: int
    atom: AtomRecord

    @property
    def key(self) -> tuple[int, tuple[int, ...]]:
        return (self.label, self.neighbours)

    @property
    def pairs(self) -> tuple[tuple[int, int], ...]:
        """Its ground atoms as unordered label pairs."""
        return tuple(_pair(self.label, b) for b in self.neighbours)

    def predicates(self) -> list[str]:
        return [f"ne({self.label},{b})" for b in self.neighbours]


class CoCluster(NamedTuple):
    """A stored descriptor close to the query in predicate distribution (KL divergence)."""

    index: int
    kl: float


def _pair(a: int, b: int) -> tuple[int, int]:
    return (a, b) if a <= b else (b, a)


def _aspect(geometry: ObjectGeometry) -> float:
    """Length over width of a footprint (>= 1)."""
    return geometry.size_m[0] / max(geometry.size_m[1], 1e-9)


def _mapped_keys(descriptor, mapping: dict[int, int]) -> dict:
    """The descriptor's formulas keyed by relabelled (label, neighbours), heaviest kept."""
    out: dict = {}
    for f in sorted(descriptor.formulas, key=lambda f: f.weight):
        label = mapping.get(f.label, f.label)
        nb = {mapping.get(b, b) for b in f.neighbours} - {label}
        key = (label, tuple(sorted(nb - {0})) + ((0,) if 0 in nb else ()))
        out[key] = f
    return out


@dataclass(frozen=True, eq=False)
class MLNDescriptor(FaceDescriptor):
    """The MLN-based descriptor of one face (one arrival series).

    Attributes:
        geometry: The object's geometry in the genuine frame.
        formulas: Weighted formulas, one per distinct key-atom formula of the series.
        frames: Key atoms of every frame used, in frame order (the oblique arrival frames show
            side faces; learning uses them too).
        genuine: Index into ``frames`` of the genuine frame.
        palette: The colour palette the labels come from.
        box_views: What the arrival views saw of each face of the part's estimated box
            (:class:`perception.base.BoxViews`; ``None`` from camera 1 alone).
    """

    describer = "mln"
    geometry: ObjectGeometry
    formulas: tuple[Formula, ...]
    frames: tuple[tuple[AtomRecord, ...], ...]
    genuine: int
    palette: Palette = field(default=GLOBAL_PALETTE)
    box_views: BoxViews | None = None

    def with_box_views(self, box_views: BoxViews | None) -> MLNDescriptor:
        """This descriptor holding ``box_views`` (the :class:`BoxViewDescriptor` interface)."""
        return replace(self, box_views=box_views)

    @property
    def key_atoms(self) -> tuple[AtomRecord, ...]:
        """Key atoms of the genuine frame."""
        return self.frames[self.genuine]

    def predicates(self, frame: int | None = None) -> list[str]:
        """``ne(a,b)`` strings of a frame's key atoms (default: the genuine frame)."""
        atoms = self.frames[self.genuine if frame is None else frame]
        return [f"ne({a.label},{b})" for a in atoms for b in a.neighbours]

    @cached_property
    def worlds(self) -> np.ndarray:
        """(K, J) truth of the descriptor's ground atoms (``model.atoms``) in each frame."""
        model = self.model
        worlds = np.zeros((len(self.frames), len(model.atoms)), bool)
        for k, atoms in enumerate(self.frames):
            for a in atoms:
                for b in a.neighbours:
                    worlds[k, model.index[_pair(a.label, b)]] = True
        return worlds

    @cached_property
    def frame_pairs(self) -> tuple[frozenset, ...]:
        return tuple(
            frozenset(_pair(a.label, b) for a in atoms for b in a.neighbours)
            for atoms in self.frames
        )

    @cached_property
    def model(self) -> CompiledMLN:
        return compile_formulas([f.pairs for f in self.formulas], [f.weight for f in self.formulas])

    @cached_property
    def by_key(self) -> dict:
        return {f.key: f for f in self.formulas}

    @cached_property
    def label_stats(self) -> dict[int, tuple[float, ...]]:
        """Per label, averaged over frames: (area fraction, std along and across the object's
        long axis [m], orientation (e cos 2t, e sin 2t) of its key atoms).

        The long axis is the genuine footprint's (``geometry.yaw_rad``). A key atom's
        orientation is the angle t of its own principal axis from that long axis, with
        elongation e = (l1 - l2) / (l1 + l2) of its covariance; doubling the angle makes it
        indifferent to the long axis' half-turn ambiguity. Stripes along and across a face
        differ here even when their neighbour relations are the same.
        """
        c, s_ = math.cos(self.geometry.yaw_rad), math.sin(self.geometry.yaw_rad)
        acc: dict[int, np.ndarray] = defaultdict(lambda: np.zeros(6))
        n_frames = 0
        for atoms in self.frames:
            total = float(sum(a.area_px for a in atoms))
            if total <= 0:
                continue
            n_frames += 1
            for a in atoms:
                xx, xy, yy = a.moments_m2
                along = c * c * xx + 2 * c * s_ * xy + s_ * s_ * yy
                across = s_ * s_ * xx - 2 * c * s_ * xy + c * c * yy
                # own covariance in the object frame (u along the long axis, v across)
                mx, my = a.centroid_m
                cu, cv = c * mx + s_ * my, -s_ * mx + c * my
                cross = (c * c - s_ * s_) * xy + c * s_ * (yy - xx)
                suu, svv, suv = along - cu * cu, across - cv * cv, cross - cu * cv
                trace = suu + svv
                if trace > 1e-12:
                    # e cos 2t = (suu - svv) / trace, e sin 2t = 2 suv / trace
                    o_cos, o_sin = (suu - svv) / trace, 2.0 * suv / trace
                else:
                    o_cos = o_sin = 0.0
                w = a.area_px
                acc[a.label] += np.array(
                    [w / total, along * w, across * w, o_cos * w, o_sin * w, w]
                )
        out = {}
        for label, (frac, along, across, o_cos, o_sin, area) in acc.items():
            out[label] = (
                frac / max(n_frames, 1),
                math.sqrt(max(along / area, 0.0)),
                math.sqrt(max(across / area, 0.0)),
                o_cos / area,
                o_sin / area,
            )
        return out

    @cached_property
    def label_colours(self) -> dict[int, tuple[float, float, float]]:
        """Area-weighted mean colour of each label over all frames [8-bit levels]."""
        sums: dict[int, np.ndarray] = {}
        areas: dict[int, float] = defaultdict(float)
        for atoms in self.frames:
            for a in atoms:
                sums[a.label] = sums.get(a.label, np.zeros(3)) + np.asarray(a.rgb) * a.area_px
                areas[a.label] += a.area_px
        return {k: tuple(float(c) for c in v / max(areas[k], 1.0)) for k, v in sums.items()}

    def predicate_distribution(self) -> dict[tuple[int, int], float]:
        """Frequency of each ground atom over the frames, normalised to sum 1."""
        counts: dict[tuple[int, int], float] = defaultdict(float)
        for pairs in self.frame_pairs:
            for p in pairs:
                counts[p] += 1.0
        total = sum(counts.values())
        return {p: c / total for p, c in counts.items()}

    def to_dict(self) -> dict:
        return {
            "describer": self.describer,
            "version": 1,
            "geometry": self.geometry.to_dict(),
            "palette": self.palette.to_dict(),
            "genuine": self.genuine,
            "frames": [[a.to_list() for a in atoms] for atoms in self.frames],
            "formulas": [
                {
                    "label": f.label,
                    "neighbours": list(f.neighbours),
                    "weight": f.weight,
                    "frames": f.frames,
                    "multiplicity": f.multiplicity,
                    "atom": f.atom.to_list(),
                }
                for f in self.formulas
            ],
            "box_views": None if self.box_views is None else self.box_views.to_list(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> MLNDescriptor:
        if not isinstance(d, dict) or d.get("describer") != cls.describer:
            raise InvalidInputError("MLNDescriptor.from_dict: not an 'mln' descriptor dict")
        try:
            formulas = tuple(
                Formula(
                    int(f["label"]),
                    tuple(int(b) for b in f["neighbours"]),
                    float(f["weight"]),
                    int(f["frames"]),
                    int(f["multiplicity"]),
                    AtomRecord.from_list(f["atom"]),
                )
                for f in d["formulas"]
            )
            frames = tuple(tuple(AtomRecord.from_list(a) for a in atoms) for atoms in d["frames"])
            return cls(
                geometry=ObjectGeometry.from_dict(d["geometry"]),
                formulas=formulas,
                frames=frames,
                genuine=int(d["genuine"]),
                palette=Palette.from_dict(d["palette"]),
                box_views=None
                if d.get("box_views") is None
                else BoxViews.from_list(d["box_views"]),
            )
        except (KeyError, IndexError, TypeError, ValueError) as exc:
            raise InvalidInputError(f"MLNDescriptor.from_dict: malformed dict ({exc!r})") from None


def relative_yaw(query: MLNDescriptor, reference: MLNDescriptor) -> YawEstimate:
    """In-plane yaw between two descriptors from their shared key atoms' centroids.

    With shared key atoms c (unambiguous, away from the centre) at q_c (query) and r_c
    (reference), relative to each object's centre on the table plane, the weighted 2-D
    Procrustes angle is yaw = atan2(sum w (q x r), sum w (q . r)). With fewer than two such atoms
    it falls back to the difference of the footprints' long axes (ambiguous by pi).
    """
    q_list, r_list, w_list = [], [], []
    for f in reference.formulas:
        g = query.by_key.get(f.key)
        if g is None or f.multiplicity != 1 or g.multiplicity != 1:
            continue
        q, r = np.asarray(g.atom.centroid_m), np.asarray(f.atom.centroid_m)
        if np.linalg.norm(q) < 0.002 or np.linalg.norm(r) < 0.002:
            continue  # too close to the centre to carry an angle
        q_list.append(q)
        r_list.append(r)
        w_list.append(max(f.weight, 0.0) + 0.1)
    if len(q_list) >= 2:
        Q, R, W = np.array(q_list), np.array(r_list), np.array(w_list)
        cross = float(np.sum(W * (Q[:, 0] * R[:, 1] - Q[:, 1] * R[:, 0])))
        dot = float(np.sum(W * np.sum(Q * R, axis=1)))
        yaw = math.atan2(cross, dot)
        c, s = math.cos(yaw), math.sin(yaw)
        rotated = Q @ np.array([[c, s], [-s, c]])
        residual = float(np.sqrt(np.mean(np.sum((rotated - R) ** 2, axis=1))))
        return YawEstimate(yaw, len(q_list), residual, False)
    yaw = reference.geometry.yaw_rad - query.geometry.yaw_rad
    yaw = (yaw + math.pi / 2) % math.pi - math.pi / 2
    return YawEstimate(yaw, 0, float("nan"), True)
