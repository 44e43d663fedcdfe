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
attribute terms make faces with the same neighbour relations separable:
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
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import NamedTuple

import cv2
import numpy as np

from perception.base import (
    BoxViews,
    FaceDescriber,
    FaceDescriptor,
    Match,
    SharedAtom,
    YawEstimate,
    register_describer,
)
from perception.exceptions import InvalidInputError
from perception.frames import RGBDFrame
from perception.mln_weights import (
    CompiledMLN,
    blanket_terms,
    compile_formulas,
    learn_weights,
    pseudo_log_likelihood,
)
from perception.predicates import segment_atoms
from perception.quantize import (
    GLOBAL_PALETTE,
    N_LABELS,
    Palette,
    fit_palette,
    label_image,
    merge_similar,
)
from perception.segmentation import Background, ObjectGeometry, ObjectView, segment_series

__all__ = [
    "AtomRecord",
    "CoCluster",
    "Formula",
    "MLNDescriber",
    "MLNDescriptor",
    "YawEstimate",
    "learn_weights",
    "pseudo_log_likelihood",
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


def _frame_labels(
    view: ObjectView, palette: Palette, min_segment_frac: float, merge_tolerance: float
) -> tuple[np.ndarray, int]:
    """Label image of one view (speckle and threshold splits merged) and the speckle size."""
    rgb = cv2.medianBlur(view.rgb, 3)  # quantisation speckle from sensor noise
    mask = cv2.erode(view.mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    if mask.sum() < 4:
        mask = view.mask  # anti-aliased rim off only when the object is big enough
    labels = label_image(rgb, mask, palette)
    min_px = max(4, int(round(min_segment_frac * mask.sum())))
    return merge_similar(labels, rgb, palette, merge_tolerance, min_px), min_px


def _series_label_map(
    views: Sequence[ObjectView], label_images: Sequence[np.ndarray], palette: Palette, tol: float
) -> np.ndarray:
    """One label per colour across the series: labels whose mean colours over the series are
    closer than ``tol`` become the palette label of their joint mean colour. Returns a lookup
    table label -> label."""
    sums = np.zeros((N_LABELS + 1, 3))
    counts = np.zeros(N_LABELS + 1)
    for view, labels in zip(views, label_images, strict=True):
        flat = labels.ravel()
        colours = view.rgb.reshape(-1, 3).astype(np.float64)
        counts += np.bincount(flat, minlength=N_LABELS + 1)
        for c in range(3):
            sums[:, c] += np.bincount(flat, weights=colours[:, c], minlength=N_LABELS + 1)
    present = [int(i) for i in np.nonzero(counts[1:])[0] + 1]
    means = {i: sums[i] / counts[i] for i in present}
    parent = {i: i for i in present}

    def root(i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    for x in present:
        for y in present:
            if x < y and np.linalg.norm(means[x] - means[y]) < tol:
                parent[root(x)] = root(y)
    table = np.arange(N_LABELS + 1)
    groups: dict[int, list[int]] = defaultdict(list)
    for i in present:
        groups[root(i)].append(i)
    for members in groups.values():
        mean = sum(sums[i] for i in members) / sum(counts[i] for i in members)
        table[members] = int(palette.labels(mean[None, :])[0])
    return table


def _frame_atoms(view: ObjectView, labels: np.ndarray, min_px: int) -> list[AtomRecord]:
    atoms, segments = segment_atoms(labels, min_px)
    if not atoms:
        return []
    K = view.frame.K
    flat = segments.ravel()
    n = int(segments.max()) + 1
    z = view.frame.depth_m.astype(np.float64).ravel()
    area_m2 = np.bincount(flat, weights=z * z, minlength=n) / (K[0, 0] * K[1, 1])
    xyz = view.xyz_world.reshape(-1, 3)
    counts = np.maximum(np.bincount(flat, minlength=n), 1)
    cx = np.bincount(flat, weights=xyz[:, 0], minlength=n) / counts
    cy = np.bincount(flat, weights=xyz[:, 1], minlength=n) / counts
    colours = view.rgb.reshape(-1, 3).astype(np.float64)
    mean_rgb = np.stack(
        [np.bincount(flat, weights=colours[:, c], minlength=n) / counts for c in range(3)], axis=1
    )
    u0, v0 = view.centre_px
    x0, y0 = view.centre_world[0], view.centre_world[1]
    dx, dy = xyz[:, 0] - x0, xyz[:, 1] - y0
    mxx = np.bincount(flat, weights=dx * dx, minlength=n) / counts
    mxy = np.bincount(flat, weights=dx * dy, minlength=n) / counts
    myy = np.bincount(flat, weights=dy * dy, minlength=n) / counts
    return [
        AtomRecord(
            frame=view.frame_index,
            label=a.label,
            neighbours=a.neighbours,
            area_px=a.area_px,
            area_m2=float(area_m2[a.segment]),
            centroid_px=(a.centroid_px[0] - u0, a.centroid_px[1] - v0),
            centroid_m=(float(cx[a.segment] - x0), float(cy[a.segment] - y0)),
            rgb=tuple(float(c) for c in mean_rgb[a.segment]),
            moments_m2=(float(mxx[a.segment]), float(mxy[a.segment]), float(myy[a.segment])),
        )
        for a in atoms
    ]


@register_describer("mln")
class MLNDescriber(FaceDescriber):
    """Seed 000's MLN-based descriptor (see the module docstring for the maths).

    Args:
        threshold: Similarity below which a query is unidentified.
        palette: "global" (fixed 4-level grid per channel, comparable across descriptors) or
            "series" (1-D k-means per channel fitted on the series); see
            :mod:`perception.quantize`.
        min_segment_frac: Segments smaller than this fraction of the object are merged into a
            neighbour (quantisation speckle).
        prior_var: Gaussian prior variance sigma^2 of the weights.
        p_unseen: Probability that a relation the stored descriptor never saw holds.
        area_sigma: Std-dev of the log-ratio of footprint areas.
        length_sigma_m: Std-dev of footprint length, width and height differences [m].
        geometry_weight: Weight of the geometry term.
        attribute_weight: Weight of the shared key atoms' attribute term.
        colour_tolerance: Largest mean-colour distance at which a query label is mapped onto
            a different candidate label (:meth:`align`) [8-bit levels].
        merge_tolerance: Touching segments closer than this in mean colour are one segment
            (:func:`perception.quantize.merge_similar`) [8-bit levels].
        orientation_sigma: Std-dev of the key atoms' orientation terms (e cos 2t, e sin 2t).
        square_aspect: Footprints with length / width below this have no reliable long axis;
            their layout terms are also compared a quarter turn apart.
        border_frames: Also learn from frames in which the object touches the image border.
    """

    descriptor_type = MLNDescriptor

    def __init__(
        self,
        threshold: float = 0.3,
        palette: str = "global",
        min_segment_frac: float = 0.02,
        prior_var: float = 1.0,
        p_unseen: float = 0.1,
        area_sigma: float = 0.015,
        length_sigma_m: float = 0.0008,
        geometry_weight: float = 1.0,
        attribute_weight: float = 1.0,
        colour_tolerance: float = 30.0,
        merge_tolerance: float = 20.0,
        orientation_sigma: float = 0.25,
        square_aspect: float = 1.08,
        border_frames: bool = False,
    ) -> None:
        super().__init__(threshold)
        if palette not in PALETTES:
            raise InvalidInputError(
                f"palette must be one of {', '.join(PALETTES)}, got {palette!r}"
            )
        if not 0.0 <= min_segment_frac < 0.5:
            raise InvalidInputError(f"min_segment_frac must be in [0, 0.5), got {min_segment_frac}")
        if not prior_var > 0:
            raise InvalidInputError(f"prior_var must be > 0, got {prior_var}")
        if not 0.0 < p_unseen < 1.0:
            raise InvalidInputError(f"p_unseen must be in (0, 1), got {p_unseen}")
        if not area_sigma > 0:
            raise InvalidInputError(f"area_sigma must be > 0, got {area_sigma}")
        if not length_sigma_m > 0:
            raise InvalidInputError(f"length_sigma_m must be > 0 m, got {length_sigma_m}")
        if not geometry_weight >= 0:
            raise InvalidInputError(f"geometry_weight must be >= 0, got {geometry_weight}")
        if not attribute_weight >= 0:
            raise InvalidInputError(f"attribute_weight must be >= 0, got {attribute_weight}")
        if not square_aspect >= 1.0:
            raise InvalidInputError(f"square_aspect must be >= 1, got {square_aspect}")
        if not orientation_sigma > 0:
            raise InvalidInputError(f"orientation_sigma must be > 0, got {orientation_sigma}")
        if not merge_tolerance >= 0:
            raise InvalidInputError(f"merge_tolerance must be >= 0, got {merge_tolerance}")
        if not colour_tolerance >= 0:
            raise InvalidInputError(f"colour_tolerance must be >= 0, got {colour_tolerance}")
        self.palette = palette
        self.min_segment_frac = float(min_segment_frac)
        self.prior_var = float(prior_var)
        self.p_unseen = float(p_unseen)
        self.area_sigma = float(area_sigma)
        self.length_sigma_m = float(length_sigma_m)
        self.geometry_weight = float(geometry_weight)
        self.attribute_weight = float(attribute_weight)
        self.colour_tolerance = float(colour_tolerance)
        self.merge_tolerance = float(merge_tolerance)
        self.orientation_sigma = float(orientation_sigma)
        self.square_aspect = float(square_aspect)
        self.border_frames = bool(border_frames)

    def describe(
        self, frames: Sequence[RGBDFrame], background: Background | None = None
    ) -> MLNDescriptor:
        series = segment_series(frames, background)
        views = [v for v in series.views if self.border_frames or not v.touches_border]
        if not views:  # every view is clipped by the border: better than nothing
            views = list(series.views)
        genuine_index = series.genuine_view.frame_index
        if self.palette == "series":
            pixels = np.concatenate([v.rgb[v.mask] for v in views])
            palette = fit_palette(pixels)
        else:
            palette = GLOBAL_PALETTE
        labelled = [
            _frame_labels(v, palette, self.min_segment_frac, self.merge_tolerance) for v in views
        ]
        table = _series_label_map(
            views, [lab for lab, _ in labelled], palette, self.merge_tolerance
        )
        per_frame = [
            _frame_atoms(v, table[lab], min_px)
            for v, (lab, min_px) in zip(views, labelled, strict=True)
        ]
        kept = [(v, atoms) for v, atoms in zip(views, per_frame, strict=False) if atoms]
        if not kept:
            kept = [(views[0], [])]
        genuine = next((k for k, (v, _) in enumerate(kept) if v.frame_index == genuine_index), 0)
        frame_atoms = [tuple(atoms) for _, atoms in kept]
        formulas = self._formulas(frame_atoms, genuine)
        return MLNDescriptor(
            geometry=series.geometry,
            formulas=formulas,
            frames=tuple(frame_atoms),
            genuine=genuine,
            palette=palette,
        )

    def _formulas(self, frame_atoms, genuine: int) -> tuple[Formula, ...]:
        groups: dict[tuple, list[tuple[int, AtomRecord]]] = defaultdict(list)
        for k, atoms in enumerate(frame_atoms):
            for a in atoms:
                groups[a.key].append((k, a))
        keys = sorted(groups)
        if not keys:
            return ()
        pairs = [tuple(_pair(label, b) for b in nb) for label, nb in keys]
        model = compile_formulas(pairs, np.zeros(len(keys)))
        worlds = np.zeros((len(frame_atoms), len(model.atoms)), bool)
        for k, atoms in enumerate(frame_atoms):
            for a in atoms:
                for b in a.neighbours:
                    worlds[k, model.index[_pair(a.label, b)]] = True
        weights = learn_weights(pairs, worlds, self.prior_var)
        formulas = []
        for key, w in zip(keys, weights, strict=False):
            members = groups[key]
            in_genuine = [a for k, a in members if k == genuine]
            pool = in_genuine or [a for _, a in members]
            rep = max(pool, key=lambda a: a.area_px)
            multiplicity = sum(1 for _, a in members if a.frame == rep.frame)
            formulas.append(
                Formula(key[0], key[1], float(w), len({k for k, _ in members}), multiplicity, rep)
            )
        return tuple(formulas)

    # -- matching ---------------------------------------------------------------------------

    def align(self, query: MLNDescriptor, candidate: MLNDescriptor) -> dict[int, int]:
        """Map the query's colour labels onto the candidate's (soft grounding of predicates).

        A fixed palette cuts colour space at fixed thresholds, so a colour near a threshold
        can land in the neighbouring label under another light. A query label that the
        candidate does not have is mapped to the candidate label with the nearest mean colour
        when that is within ``colour_tolerance``; other labels stay as they are.
        """
        mapping = {0: 0}
        own = candidate.label_colours
        for label, rgb in query.label_colours.items():
            if label in own:
                mapping[label] = label
                continue
            best, best_d = label, self.colour_tolerance
            for other, orgb in own.items():
                d = math.dist(rgb, orgb)
                if d < best_d:
                    best, best_d = other, d
            mapping[label] = best
        return mapping

    def log_pseudo_likelihood(
        self,
        query: MLNDescriptor,
        candidate: MLNDescriptor,
        mapping: dict[int, int] | None = None,
    ) -> float:
        """Mean log pseudo-likelihood per ground atom of the query's frames under the candidate.

        Atoms of the candidate's world: log P_c(X_j = x_j | MB_c(X_j)) on the query's world;
        query atoms outside it: log ``p_unseen`` (eq. 7, Markov blanket of shared predicates).
        ``mapping`` relabels the query first (:meth:`align`).
        """
        model = candidate.model
        if not model.atoms:
            return math.log(self.p_unseen)
        worlds = np.zeros((len(query.frames), len(model.atoms)), bool)
        outside = np.zeros(len(query.frames))
        for k, pairs in enumerate(query.frame_pairs):
            if mapping is not None:
                pairs = {_pair(mapping[a], mapping[b]) for a, b in pairs}
                pairs = {pq for pq in pairs if pq[0] != pq[1]}
            for pq in pairs:
                j = model.index.get(pq)
                if j is None:
                    outside[k] += 1
                else:
                    worlds[k, j] = True
        m, _ = blanket_terms(model, worlds)
        wm = m * model.weights[model.inc_formula][None, :]
        total = 0.0
        for k in range(worlds.shape[0]):
            s = np.bincount(model.inc_atom, weights=wm[k], minlength=len(model.atoms))
            ll = float(np.sum(worlds[k] * s - np.logaddexp(0.0, s)))
            ll += outside[k] * math.log(self.p_unseen)
            total += ll / (len(model.atoms) + outside[k])
        return total / worlds.shape[0]

    def log_geometry(self, query: MLNDescriptor, candidate: MLNDescriptor) -> float:
        """Gaussian log-kernel on the footprint (area, length, width) and the height.

        ``-1/2 [(log(A_q/A_c)/s_A)^2 + ((L_q-L_c)/s_L)^2 + ((W_q-W_c)/s_L)^2 + ((H_q-H_c)/s_L)^2]``
        with s_A = ``area_sigma`` and s_L = ``length_sigma_m``; the height term is left out
        when either descriptor has no height (no background).
        """
        gq, gc = query.geometry, candidate.geometry
        z = [
            math.log(max(gq.area_m2, 1e-9) / max(gc.area_m2, 1e-9)) / self.area_sigma,
            (gq.size_m[0] - gc.size_m[0]) / self.length_sigma_m,
            (gq.size_m[1] - gc.size_m[1]) / self.length_sigma_m,
        ]
        if math.isfinite(gq.height_m) and math.isfinite(gc.height_m):
            z.append((gq.height_m - gc.height_m) / self.length_sigma_m)
        return -0.5 * sum(v * v for v in z)

    def log_attributes(
        self,
        query: MLNDescriptor,
        candidate: MLNDescriptor,
        mapping: dict[int, int] | None = None,
    ) -> float:
        """Log-kernel on the key atoms' attributes, label by label (after :meth:`align`).

        With f(l) a label's share of the object's area, (a(l), c(l)) the spread of its
        pixels along and across the object's long axis and o(l) its key atoms' orientation
        (:attr:`MLNDescriptor.label_stats`):
        ``-1/2 [(sum_l |f_q(l) - f_c(l)|) / 0.3]^2
        - 1/2 sum_l min(f_q, f_c) (|d spread(l)|^2 / s^2 + |d o(l)|^2 / s_o^2)``
        with s = 1.5 ``length_sigma_m`` and s_o = ``orientation_sigma``. Spreads and
        orientations tell a pattern's layout on the face (stripes along or across), which
        neighbour relations alone cannot.
        """
        mapping = mapping or {}
        sq: dict[int, np.ndarray] = {}
        for label, stats in query.label_stats.items():
            m = mapping.get(label, label)
            v = np.asarray(stats)
            if m in sq:  # two query labels on one candidate label: area-weighted merge
                f0, f = sq[m][0], v[0]
                merged = (sq[m] * f0 + v * f) / max(f0 + f, 1e-12)
                merged[0] = f0 + f
                sq[m] = merged
            else:
                sq[m] = v
        sc = {k: np.asarray(v) for k, v in candidate.label_stats.items()}
        l1 = 0.0
        sigma = 1.5 * self.length_sigma_m
        zero = np.zeros(5)
        # A (nearly) square footprint has no long axis: its "along" may be the other's
        # "across". Then the layout terms are also tried a quarter turn apart (spreads swap,
        # doubled angles turn by pi) and the better fit counts.
        turns = [False]
        if min(_aspect(query.geometry), _aspect(candidate.geometry)) < self.square_aspect:
            turns.append(True)
        spread = [0.0] * len(turns)
        for label in set(sq) | set(sc):
            q, c = sq.get(label, zero), sc.get(label, zero)
            l1 += abs(q[0] - c[0])
            if label in sq and label in sc:
                w = min(q[0], c[0])
                for t, turned in enumerate(turns):
                    qa, qc, qo = (q[2], q[1], -q[3:5]) if turned else (q[1], q[2], q[3:5])
                    spread[t] += w * ((qa - c[1]) ** 2 + (qc - c[2]) ** 2) / sigma**2
                    spread[t] += w * float(np.sum((qo - c[3:5]) ** 2)) / self.orientation_sigma**2
        return -0.5 * (l1 / 0.3) ** 2 - 0.5 * min(spread)

    def log_similarity(self, query: MLNDescriptor, candidate: MLNDescriptor) -> float:
        """PLL per atom + geometry + attributes (the log of :meth:`similarity`)."""
        mapping = self.align(query, candidate)
        return (
            self.log_pseudo_likelihood(query, candidate, mapping)
            + self.geometry_weight * self.log_geometry(query, candidate)
            + self.attribute_weight * self.log_attributes(query, candidate, mapping)
        )

    def similarity(self, query: MLNDescriptor, candidate: MLNDescriptor) -> float:
        return float(math.exp(max(self.log_similarity(query, candidate), -700.0)))

    def shared_atoms(
        self, query: MLNDescriptor, candidate: MLNDescriptor
    ) -> tuple[SharedAtom, ...]:
        """Formulas of both descriptors with their key atoms' centroids, heaviest first."""
        shared = []
        for f in candidate.formulas:
            g = query.by_key.get(f.key)
            if g is not None:
                shared.append(
                    SharedAtom(
                        f.label,
                        f.neighbours,
                        f.weight,
                        g.atom.centroid_px,
                        f.atom.centroid_px,
                        g.atom.centroid_m,
                        f.atom.centroid_m,
                    )
                )
        shared.sort(key=lambda s: -s.weight)
        return tuple(shared)

    def match(self, query: MLNDescriptor, candidates: Sequence[MLNDescriptor]) -> list[Match]:
        """Rank candidates by similarity (eq. 8), with the shared key atoms of each."""
        ranked = super().match(query, candidates)
        return [m._replace(shared=self.shared_atoms(query, candidates[m.index])) for m in ranked]

    def relative_yaw(self, query: MLNDescriptor, reference: MLNDescriptor) -> YawEstimate:
        """In-plane yaw between two descriptors (:func:`relative_yaw`; the
        :class:`perception.base.YawEstimator` interface)."""
        self._check(query, "query")
        self._check(reference, "reference")
        return relative_yaw(query, reference)

    def co_clusters(
        self,
        query: MLNDescriptor,
        candidates: Sequence[MLNDescriptor],
        max_kl: float | None = None,
        eps: float = 1e-3,
    ) -> list[CoCluster]:
        """Candidates ranked by KL(P_query || P_candidate) of their predicate distributions.

        ``KL = sum_p P_q(p) log(P_q(p) / P_c(p))`` over the union of ground atoms, both
        distributions smoothed by ``eps`` and renormalised. Used when nothing is identified:
        the closest stored descriptors form the query's co-cluster.
        """
        self._check(query, "query")
        pq = query.predicate_distribution()
        out = []
        for i, c in enumerate(candidates):
            self._check(c, f"candidates[{i}]")
            pc = c.predicate_distribution()
            support = sorted(set(pq) | set(pc))
            a = np.array([pq.get(p, 0.0) for p in support]) + eps
            b = np.array([pc.get(p, 0.0) for p in support]) + eps
            a, b = a / a.sum(), b / b.sum()
            kl = float(np.sum(a * np.log(a / b)))
            if max_kl is None or kl <= max_kl:
                out.append(CoCluster(i, kl))
        out.sort(key=lambda c: c.kl)
        return out
