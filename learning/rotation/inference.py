"""The decision for a new part: match against the memory, infer Θ for unknown faces (seed 000 §IV).

Where it sits: :class:`RotationLearner` is the MLN learner behind the cell's learning service
(:mod:`cell.services_mln`). For each part it gets camera 1's descriptor and the part's estimated
box (a ``perception.pose.PartEstimate``: z up, x along the longer side of the top face, yaw
folded into (-pi/2, pi/2]) and returns ranked rotations; camera 2's verdict comes back through
:meth:`RotationLearner.feedback`. It uses perception only through the describer's public
``match`` / ``shared`` atoms and :func:`perception.mln.relative_yaw`, never the simulator.

A rotation is ``R_delta``: the world rotation to apply to the part as it lies (the cell turns it
into a goal pose of its estimated frame: ``R_world_goal = R_delta @ R_world_part``).

Decision, in order (eq. 8, 9, 11):

1. **Camera 2's correction.** After a rejection in which camera 2 saw the target face up but
   turned (``yaw_offset_deg``), the same rotation turned back comes first.
2. **Known faces (D^C).** The query is matched against the stored descriptors (the describer's
   ``match``). An identified face gives its Θ^C, carried into this sighting by the in-plane yaw
   ψ measured from the image: R_delta = R_delta_stored Rz(ψ), ψ from the shared key atoms
   (:func:`perception.mln.relative_yaw`; the footprint's long axis, ambiguous by a half turn,
   when fewer than two atoms are shared). Hypotheses of one face rank by their success rate
   (eq. 10): (s + 1) / (s + f + 2).
3. **Unknown faces: inference.** The hypothesis space is discrete: part type P (whose target
   image is the only label) x the tilts that bring a face of the estimated box up (quarter and
   half turns about its x and y axes; sixth turns about a lying prism's axis; quarter turns
   about the 60/120 degree in-plane axes for a prism standing on a cap), with the in-plane yaw
   chosen so that the new top face's long side lies along the target's (two yaws, four for a
   square target; the other yaws come after every tilt's first, since camera 2 says when the
   right face is up but turned). The box is the estimate's top face widened to the footprint
   (slanted prism sides show there). Each hypothesis costs:

   * size: the new top face against the target face's size at the new height (target image
     size / focal length x camera distance); once P has a known face, also the whole box;
   * object (seed §II, co-clusters): colour-label overlap with P's target descriptor and with
     P's identified faces O^C, so a new face of a known object is recognised by its colours;
   * colour: chromaticity-histogram distance to the target image;
   * eq. 9 evidence: key atoms shared with the target descriptor, highest weight first, as
     displacement vectors V_c = V_c^T - V_c^in. Atoms on the top face (genuine frame) vote for
     "the target face is up" and their Procrustes angle is the yaw; an atom that the oblique
     arrival frames show beyond the top face, on the side facing -V^in, votes for the tilt
     that brings that side up;
   * tilt prior: tilts that put an edge up (a quarter turn about a lying prism's axis) or fit
     only prisms when the image shows a box cost extra; keeping a top face that shares next
     to no key atoms with the target costs extra (camera 1 saw it);
   * eq. 11 over part types: each rejection under a part type in this cycle removes one of
     its faces, so the type's cost rises by -log((n - k) / n).

   The argmax of eq. 11 is the cheapest hypothesis left after removing every one that camera 2
   rejected for this face (in this cycle, or stored with the face's D^U record when its yaw
   was measured), and every hypothesis, of any part type, that brings up a face on which
   camera 2 found no target at all (``Verdict.no_target_up``). Memory rotations are ranked
   by eq. 10's success rate and never dropped: one appearance can be several physical faces.

4. **Camera 2 naming the type.** When camera 2 recognises another part type's target face
   (``Verdict.part_type``), the hint or the success is that type's.

Learning on/off (seed §V) is :class:`learning.rotation.window.WindowAccuracy` over camera 2's
verdicts: when off, decisions still use memory and inference and retries still skip rejected
hypotheses within the cycle, but nothing is written.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from learning.exceptions import RotationInputError
from learning.rotation.memory import RotationMemory, rotation_angle_deg
from learning.rotation.window import WindowAccuracy

__all__ = [
    "Candidate",
    "RotationLearner",
    "TargetFace",
    "Tilt",
    "in_plane_yaws",
    "rot_x",
    "rot_y",
    "rot_z",
    "tilts",
]

HINT_BASE = 2_000_000
# A size mismatch costs at most this: target silhouettes of prisms lose their shaded slanted
# sides, so a large mismatch is evidence, not proof.
MAX_SIZE_COST = 8.0
MEMORY_BASE = 1_000_000
# Whole-box size error [in dims_sigma_m] beyond which a part type's known size costs no more.
MAX_DIMS_ERR = 2.5
# The top face's share of key atoms with the target descriptor from which it may be the target,
# and the extra cost of keeping a top face that shares none.
TOP_SHARE_LIKE_TARGET = 0.3
TOP_NOT_TARGET_COST = 2.0
# Faces a part type is assumed to have in eq. 11's per-type elimination (a box's six).
UP_FACES = 6


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class Tilt(NamedTuple):
    """A rotation of the estimated part frame that brings one of its faces up.

    Attributes:
        name: e.g. "x+90" (about the estimated x axis by +90 deg).
        R: (3, 3) rotation in the estimated frame.
        up_axis: Index of the estimated axis whose extent is the new height (2 when the height
            is kept: identity, half turns and the sixth turns of a prism).
        kind: "box" (fits every part), "prism-side" (a prism lying on a side) or "prism-cap"
            (a prism standing on a cap); the prism kinds cost extra unless the image says prism.
    """

    name: str
    R: np.ndarray
    up_axis: int
    kind: str


def _about(axis_xy: tuple[float, float], a: float) -> np.ndarray:
    """Rotation by ``a`` about the horizontal axis (x, y, 0) (Rodrigues)."""
    k = np.array([axis_xy[0], axis_xy[1], 0.0])
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K


def tilts() -> list[Tilt]:
    """The tilts of the hypothesis space, identity first.

    Quarter and half turns about the estimated x and y axes bring a box's faces up; sixth and
    third turns about them bring up the sides of a prism lying on a side; quarter turns about
    the in-plane axes at 60 and 120 degrees bring up the sides of a prism standing on a cap
    (hexagon or triangle), whose side normals are 30 degrees off the box axes.
    """
    out = [Tilt("id", np.eye(3), 2, "box")]
    for axis, rot in (("x", rot_x), ("y", rot_y)):
        for deg in (90, -90, 180, 60, -60, 120, -120):
            if axis == "y" and deg == 180:
                continue  # same up face as x+180, differs only by yaw
            R = rot(math.radians(deg))
            up = int(np.argmax(np.abs(R.T @ np.array([0.0, 0.0, 1.0]))))
            kind = "prism-side" if abs(deg) in (60, 120) else "box"
            out.append(Tilt(f"{axis}{deg:+d}", R, up if abs(deg) == 90 else 2, kind))
    for phi in (60, 120):
        axis_xy = (math.cos(math.radians(phi)), math.sin(math.radians(phi)))
        for deg in (90, -90):
            # The size check is the y side's: a prism's silhouette is the same for every side.
            out.append(Tilt(f"a{phi}{deg:+d}", _about(axis_xy, math.radians(deg)), 1, "prism-cap"))
    return out


_TILTS = tilts()


def in_plane_yaws(square: bool) -> list[float]:
    """Yaw variants of a face: a half turn apart, or quarter turns for a square face [rad]."""
    return [k * math.pi / 2 for k in range(4)] if square else [0.0, math.pi]


class TargetFace(NamedTuple):
    """What the learner knows of one part type: its target image (the only label).

    Attributes:
        part_type: The part type's name.
        size_norm: (long, short) side of the target face / camera 2's focal length.
        yaw_rad: Direction of the target face's long side from world +x [rad].
        square: The two sides are within 12 % of each other.
        appearance: Chromaticity histogram of the target face.
        camera_height: Camera 2's eye above the place station's top [m].
        descriptor: The describer's descriptor of the target image (``None`` when unavailable).
    """

    part_type: str
    size_norm: tuple[float, float]
    yaw_rad: float
    square: bool
    appearance: np.ndarray
    camera_height: float
    descriptor: Any = None

    def size_at(self, part_height: float) -> tuple[float, float]:
        d = self.camera_height - part_height
        return (self.size_norm[0] * d, self.size_norm[1] * d)


class Candidate(NamedTuple):
    """One ranked rotation for a part.

    Attributes:
        hypothesis: Stable id within this part's cycle.
        part_type: Part type it is judged against.
        R_delta: (3, 3) world rotation to apply to the part as it lies.
        source: "hint" (camera 2's correction), "memory" (a known face) or "infer".
        cost: Lower is better (within a source).
        face_id: Memory face it came from (-1 for inference).
        psi: In-plane yaw ψ used to carry a stored Θ into this sighting [rad].
        evidence: Displacement vectors (eq. 9) that voted for it, for the logs.
        psi_ambiguous: ψ is known only modulo a half turn (too few shared key atoms).
    """

    hypothesis: int
    part_type: str
    R_delta: np.ndarray
    source: str
    cost: float
    face_id: int = -1
    psi: float = 0.0
    evidence: tuple = ()
    psi_ambiguous: bool = False


class _Cycle:
    """What one part's cycle has learned so far (kept even when learning is off)."""

    def __init__(self, descriptor) -> None:
        # The descriptor itself, not its id(): a freed descriptor's id is reused by the next.
        self.descriptor = descriptor
        self.failed: list[tuple[str, np.ndarray]] = []
        # Faces (as the world up direction in the part's frame as it arrived) that camera 2
        # saw up and compared with every part type's target: none of them is a target face.
        self.failed_up: list[np.ndarray] = []
        self.hints: list[Candidate] = []
        self.success = False
        self.match: tuple | None = None


def _descriptor_yaw(describer, query, stored) -> tuple[float, bool]:
    """In-plane yaw taking ``query``'s view onto ``stored``'s, and whether it is ambiguous."""
    try:
        from perception.mln import MLNDescriptor, relative_yaw

        if isinstance(query, MLNDescriptor) and isinstance(stored, MLNDescriptor):
            est = relative_yaw(query, stored)
            return float(est.yaw_rad), bool(est.ambiguous)
    except ImportError:  # pragma: no cover - perception is a dependency
        pass
    yaw = float(stored.geometry.yaw_rad - query.geometry.yaw_rad)
    return (yaw + math.pi / 2) % math.pi - math.pi / 2, True


class RotationLearner:
    """The MLN learner: memory, inference, feedback (see the module docstring).

    Args:
        describer: A ``perception.base.FaceDescriber`` (its ``match`` and descriptor types).
        targets: One :class:`TargetFace` per part type.
        memory: The SQLite memory.
        window: The learning switch (default: 100 parts, stop at 95 %).
        size_sigma: Relative size error that costs 1.
        dims_sigma_m: Whole-box size error that costs 1 once a part type has a known face [m].
        colour_weight: Weight of the colour distance.
        object_weight: Weight of the co-cluster evidence: colour-label overlap with a part
            type's target and known faces.
        evidence_weight: Weight of the eq. 9 votes.
        reject_deg: A hypothesis within this angle of a rejected one is rejected too [deg].
        min_success_score: A success whose camera 2 score is below this is not learned (it is
            too close to the look-alikes camera 2 also accepts); the part still counts as done.

    Raises:
        RotationInputError: No targets or bad weights.
    """

    name = "mln"

    def __init__(
        self,
        describer,
        targets: Sequence[TargetFace],
        memory: RotationMemory,
        window: WindowAccuracy | None = None,
        size_sigma: float = 0.05,
        dims_sigma_m: float = 0.002,
        colour_weight: float = 0.5,
        object_weight: float = 2.0,
        evidence_weight: float = 2.0,
        reject_deg: float = 20.0,
        min_success_score: float = 0.65,
    ) -> None:
        self.describer = describer
        self.targets = list(targets)
        if not self.targets:
            raise RotationInputError("the rotation learner needs at least one target face")
        for name, v in (("size_sigma", size_sigma), ("dims_sigma_m", dims_sigma_m)):
            if not float(v) > 0:
                raise RotationInputError(f"{name} must be > 0, got {v!r}")
        for name, v in (("colour_weight", colour_weight), ("evidence_weight", evidence_weight),
                        ("object_weight", object_weight)):  # fmt: skip
            if not float(v) >= 0:
                raise RotationInputError(f"{name} must be >= 0, got {v!r}")
        if not 0 < float(reject_deg) < 90:
            raise RotationInputError(f"reject_deg must be in (0, 90), got {reject_deg!r}")
        self.memory = memory
        self.window = (
            window if window is not None else WindowAccuracy(history=memory.state("window", []))
        )
        self.size_sigma = float(size_sigma)
        self.dims_sigma_m = float(dims_sigma_m)
        self.colour_weight = float(colour_weight)
        self.object_weight = float(object_weight)
        self.evidence_weight = float(evidence_weight)
        self.reject_deg = float(reject_deg)
        if not 0.0 <= float(min_success_score) <= 1.0:
            raise RotationInputError(
                f"min_success_score must be in [0, 1], got {min_success_score!r}"
            )
        self.min_success_score = float(min_success_score)
        # Camera 2 tells "right face, turned" apart from "wrong face", so the other yaws of a
        # tilt come after every tilt's first yaw.
        self.yaw_cost = 3.0
        self._cycle: _Cycle | None = None
        self.last_match_score = 0.0  # best memory match of the last ranking (for the logs)
        self._faces_cache: tuple | None = None

    # ------------------------------------------------------------------ cycles

    def _cycle_for(self, descriptor) -> _Cycle:
        if self._cycle is None or self._cycle.descriptor is not descriptor:
            if self._cycle is not None and not self._cycle.success:
                self._close_part(False)
            self._cycle = _Cycle(descriptor)
        return self._cycle

    def _close_part(self, success: bool) -> None:
        self.window.add(success)
        # Bookkeeping, written whether learning is on or off: the switch must survive a restart.
        with self.memory.transaction():
            self.memory.set_state("window", self.window.history())

    @property
    def learning(self) -> bool:
        return self.window.learning

    # ------------------------------------------------------------------ memory matching

    def _stored(self):
        faces = self.memory.faces(self.describer.name)
        ids = tuple(f.id for f in faces)
        if self._faces_cache is None or self._faces_cache[0] != ids:
            descs = [self.describer.descriptor_from_dict(f.descriptor) for f in faces]
            self._faces_cache = (ids, faces, descs)
        return self._faces_cache[1], self._faces_cache[2]

    def match_memory(self, descriptor, top: int = 3) -> list[tuple]:
        """Identified-or-not stored faces that match ``descriptor``: (face, stored, score)."""
        faces, descs = self._stored()
        if not faces:
            return []
        out = []
        for m in self.describer.match(descriptor, descs)[:top]:
            if m.identified:
                out.append((faces[m.index], descs[m.index], float(m.score)))
        return out

    # ------------------------------------------------------------------ ranking

    def _rejected(self, cycle: _Cycle, part_type: str, R: np.ndarray, extra) -> bool:
        for p, Rf in (*cycle.failed, *extra):
            if p == part_type and rotation_angle_deg(Rf, R) < self.reject_deg:
                return True
        if cycle.failed_up:
            up = _up_in_arrival_frame(R)
            cos_limit = math.cos(math.radians(self.reject_deg))
            return any(float(up @ u) > cos_limit for u in cycle.failed_up)
        return False

    def _known_dims(self) -> dict[str, np.ndarray]:
        """Sorted box sizes of part types with a known face (from their stored geometry)."""
        faces, descs = self._stored()
        out: dict[str, list] = {}
        for f, d in zip(faces, descs, strict=True):
            if f.part_type is None:
                continue
            g = d.geometry
            if math.isfinite(getattr(g, "height_m", float("nan"))):
                out.setdefault(f.part_type, []).append(sorted([*g.size_m, g.height_m]))
        return {p: np.median(np.array(v), axis=0) for p, v in out.items()}

    def _object_overlap(self, descriptor) -> dict[str, float]:
        """Per part type, the best colour-label overlap of ``descriptor`` with its target
        descriptor and its identified faces (O^C): sum over labels of min(area shares), after
        mapping the query's labels onto each reference's (:meth:`align`)."""
        share_q = _label_shares(descriptor)
        if share_q is None:
            return {}
        faces, descs = self._stored()
        refs: dict[str, list] = {}
        for t in self.targets:
            if t.descriptor is not None:
                refs.setdefault(t.part_type, []).append(t.descriptor)
        for f, d in zip(faces, descs, strict=True):
            if f.part_type is not None:
                refs.setdefault(f.part_type, []).append(d)
        out = {}
        for part_type, ds in refs.items():
            best = 0.0
            for d in ds:
                share_r = _label_shares(d)
                if share_r is None:
                    continue
                mapping = (
                    self.describer.align(descriptor, d) if hasattr(self.describer, "align") else {}
                )
                mapped: dict[int, float] = {}
                for label, v in share_q.items():
                    m = mapping.get(label, label)
                    mapped[m] = mapped.get(m, 0.0) + v
                best = max(best, sum(min(v, share_r.get(k, 0.0)) for k, v in mapped.items()))
            out[part_type] = best
        return out

    def candidates(self, observation, exclude: Sequence[int] = ()) -> list[Candidate]:
        """Every hypothesis for this part, best first, rejected ones removed (eq. 11)."""
        descriptor = observation.descriptor
        cycle = self._cycle_for(descriptor)
        if cycle.match is None:
            # Unidentified duplicates of a face must not crowd its identified record out.
            cycle.match = tuple(self.match_memory(descriptor, top=8))
        stored_failures: list[tuple[str, np.ndarray]] = []
        memory_cands: list[Candidate] = []
        for face, stored, score in cycle.match:
            psi, ambiguous = _descriptor_yaw(self.describer, descriptor, stored)
            variants = [psi]
            if ambiguous:
                # The footprint gives the yaw modulo its symmetry: a half turn, or a quarter
                # turn for a square footprint (measured: unambiguous yaws were all within 2 deg,
                # ambiguous ones off by these turns half the time).
                step = math.pi / 2 if _square_footprint(descriptor) else math.pi
                variants = [psi + k * step for k in range(int(round(2 * math.pi / step)))]
            for h in self.memory.hypotheses(face.id):
                for v, yaw in enumerate(variants):
                    R = h.R_delta @ rot_z(yaw)
                    if h.successes == 0:
                        if v == 0 and not ambiguous:
                            # A rejection is only recorded against a face whose yaw was
                            # measured (see _learn), so it is excluded at the measured yaw.
                            stored_failures.append((h.part_type, R))
                        continue
                    # Eq. 10's success rate ranks the face's rotations. One appearance can be
                    # several physical faces (a plain box's four sides look alike), each with
                    # its own rotation: a rotation that failed here is still right for one of
                    # them, so it is ranked lower, never dropped.
                    rate = (h.successes + 1) / (h.successes + h.failures + 2)
                    cost = -rate * score - (0.01 if v == 0 else 0.0)
                    memory_cands.append(
                        Candidate(MEMORY_BASE + 4 * h.id + v, h.part_type, R, "memory", cost,
                                  face.id, yaw, (), ambiguous)
                    )  # fmt: skip
        memory_cands.sort(key=lambda c: c.cost)
        self.last_match_score = max((m[2] for m in cycle.match), default=0.0)
        inferred = self.infer(observation)
        out, seen = [], set(int(e) for e in exclude)
        for c in [*cycle.hints, *memory_cands, *inferred]:
            if c.hypothesis in seen or self._rejected(cycle, c.part_type, c.R_delta,
                                                      stored_failures):  # fmt: skip
                continue
            seen.add(c.hypothesis)
            out.append(c)
        return out

    def infer(self, observation) -> list[Candidate]:
        """Inference for an unknown face: every (part type, tilt, yaw) ranked by cost."""
        descriptor = observation.descriptor
        estimate = observation.estimate
        R_pick = np.asarray(estimate.T_world_part)[:3, :3]
        top = np.asarray(estimate.extents_xyz, float)
        extents, prism_side, prism_cap = _box_from_views(top, R_pick, descriptor)
        tilt_cost = {"box": 0.0, "prism-side": 0.0 if prism_side else 3.0,
                     "prism-cap": 0.5 if prism_cap else 3.5}  # fmt: skip
        # A quarter turn about a lying prism's axis (the top's long side, x) or about a standing
        # prism's long footprint axis puts an edge up, not a face: it rolls on release.
        edge_up = ("x+90", "x-90") if prism_side else ("y+90", "y-90") if prism_cap else ()
        dims = np.sort(extents)
        # Prism silhouettes lose their shaded slanted sides in the target image: sizes are
        # looser evidence for them.
        sigma = self.size_sigma * (2.5 if prism_side or prism_cap else 1.0)
        known = self._known_dims()
        cocluster = self._object_overlap(descriptor)
        cycle = self._cycle
        tried = Counter(
            p for p, _ in (cycle.failed if cycle is not None and cycle.descriptor is descriptor
                           else ())
        )  # fmt: skip
        out = []
        for p_index, target in enumerate(self.targets):
            colour = 0.0
            appearance = getattr(observation, "appearance", None)
            if appearance is not None and target.appearance is not None:
                colour = 1.0 - float(np.minimum(appearance, target.appearance).sum())
            type_cost = self.colour_weight * colour
            if target.part_type in cocluster:
                # Seed §II: a face that matches no stored descriptor is assumed to belong to
                # the object whose faces it shares most predicates with (the co-cluster).
                type_cost += self.object_weight * (1.0 - cocluster[target.part_type])
            if target.part_type in known:
                # Capped: a known face's stored geometry can be off (a prism's cap), and an
                # uncapped penalty would rule its own part type out for good.
                err = np.abs(dims - known[target.part_type]).max() / self.dims_sigma_m
                type_cost += min(err, MAX_DIMS_ERR) ** 2 / 2
            # Eq. 11 over part types: every rejection under this type in this cycle removes
            # one of its faces, so the type's probability falls by (n - k) / n (n faces, k
            # tried); without it one look-alike type takes all of a cycle's attempts.
            k = min(tried.get(target.part_type, 0), UP_FACES - 1)
            type_cost += -math.log((UP_FACES - k) / UP_FACES)
            votes = self._votes(descriptor, target, R_pick, extents)
            for t_index, tilt in enumerate(_TILTS):
                up = tilt.up_axis
                sides = [i for i in range(3) if i != up]
                a, b = extents[sides[0]], extents[sides[1]]
                height = extents[up]
                want = target.size_at(float(height))
                size_err = max(
                    abs(max(a, b) - want[0]) / want[0], abs(min(a, b) - want[1]) / want[1]
                )
                size_cost = min((size_err / sigma) ** 2 / 2, MAX_SIZE_COST)
                # A lying prism turns about its axis (x) only.
                off_axis = prism_side and tilt.kind == "prism-side" and tilt.name[0] == "y"
                wrong = tilt.name in edge_up or off_axis
                cost = type_cost + size_cost + tilt_cost[tilt.kind] + 3.0 * wrong
                cost -= self.evidence_weight * votes["tilt"].get(tilt.name, 0.0)
                if tilt.name == "id" and target.descriptor is not None:
                    # Camera 1 saw the top face itself: sharing next to nothing with the
                    # target descriptor (eq. 9), it is the least likely target face.
                    cost += TOP_NOT_TARGET_COST * max(0.0, 1.0 - votes["tilt"].get("id", 0.0)
                                                      / TOP_SHARE_LIKE_TARGET)  # fmt: skip
                long_axis = sides[0] if a >= b else sides[1]
                d = tilt.R @ np.eye(3)[long_axis]
                alpha0 = target.yaw_rad - math.atan2(d[1], d[0])
                yaws = in_plane_yaws(target.square)
                if tilt.name == "id" and votes["psi"] is not None:
                    # The target face is up: the shared atoms' Procrustes angle is the yaw.
                    R_delta = rot_z(votes["psi"])
                    out.append(
                        Candidate(p_index * 10000 + t_index * 10 + 9, target.part_type, R_delta,
                                  "infer", cost - 0.5, -1, votes["psi"], votes["vectors"])
                    )  # fmt: skip
                for k, yaw in enumerate(yaws):
                    R_world_goal = rot_z(alpha0 + yaw) @ tilt.R
                    R_delta = R_world_goal @ R_pick.T
                    out.append(
                        Candidate(p_index * 10000 + t_index * 10 + k, target.part_type, R_delta,
                                  "infer", cost + self.yaw_cost * k)
                    )  # fmt: skip
        out.sort(key=lambda c: c.cost)
        return out

    def _votes(self, descriptor, target: TargetFace, R_pick: np.ndarray, extents) -> dict:
        """Eq. 9 votes of the key atoms shared with the target descriptor.

        Returns ``{"tilt": {tilt name: vote}, "psi": yaw or None, "vectors": (...)}``.
        """
        votes: dict[str, float] = {}
        out = {"tilt": votes, "psi": None, "vectors": ()}
        T = target.descriptor
        frames = getattr(descriptor, "frames", None)
        if T is None or frames is None or type(T) is not type(descriptor):
            return out
        target_labels = {f.label: f for f in T.formulas}
        if not target_labels:
            return out
        try:
            mapping = self.describer.align(descriptor, T)
        except AttributeError:
            mapping = {}
        genuine = descriptor.genuine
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
                    name = _tilt_bringing_up(axis, sign)
                    w = a.area_px / t_area
                    votes[name] = votes.get(name, 0.0) + min(w * 4, 1.0)
                    f = target_labels[label]
                    V = np.asarray(f.atom.centroid_m) - np.asarray(a.centroid_m)
                    vectors.append((label, float(f.weight), tuple(np.round(V, 4))))
        if top_area > 0:
            top_share = min(shared_area / max(top_area, 1.0), shared_area / t_area)
            votes["id"] = votes.get("id", 0.0) + top_share
            if top_share > 0.5:
                psi, ambiguous = _descriptor_yaw(self.describer, descriptor, T)
                if not ambiguous:
                    out["psi"] = psi
        vectors.sort(key=lambda v: -v[1])
        out["vectors"] = tuple(vectors[:6])
        return out

    def decide(self, observation, exclude: Sequence[int] = ()) -> Candidate | None:
        """The next rotation to try for this part, or ``None`` when none is left."""
        ranked = self.candidates(observation, exclude)
        return ranked[0] if ranked else None

    # ------------------------------------------------------------------ feedback

    def feedback(self, observation, candidate: Candidate, success: bool, verdict=None) -> None:
        """Camera 2's verdict on ``candidate`` for this part (one transaction when learning)."""
        descriptor = observation.descriptor
        cycle = self._cycle_for(descriptor)
        # Camera 2 may recognise another part type's target face than the one aimed for: the
        # part is that type (the verdict names it), and the rotation is evidence for it.
        seen_as = getattr(verdict, "part_type", "") or candidate.part_type
        if not success:
            cycle.failed.append((candidate.part_type, np.asarray(candidate.R_delta)))
            if getattr(verdict, "no_target_up", False):
                # Whatever the part's type, the face this rotation brings up is no target face:
                # every hypothesis bringing it up (any type, any yaw) is rejected too.
                cycle.failed_up.append(_up_in_arrival_frame(candidate.R_delta))
            offset = getattr(verdict, "yaw_offset_deg", 0.0) if verdict is not None else 0.0
            turned = verdict is not None and verdict.best_any_yaw >= verdict.threshold
            if turned and offset:
                # Camera 2 saw the target face up, turned by the offset: turn it back.
                R = rot_z(-math.radians(offset)) @ np.asarray(candidate.R_delta)
                cycle.hints.insert(
                    0, Candidate(HINT_BASE + len(cycle.failed), seen_as, R, "hint", -10.0)
                )
        elif seen_as != candidate.part_type:
            candidate = candidate._replace(part_type=seen_as, source="infer", face_id=-1)
        weak = success and verdict is not None and verdict.score < self.min_success_score
        if self.learning and not weak:
            with self.memory.transaction():
                self._learn(cycle, descriptor, candidate, success)
            self._faces_cache = None
        if success:
            cycle.success = True
            self._close_part(True)

    def _learn(self, cycle: _Cycle, descriptor, candidate: Candidate, success: bool) -> None:
        memory = self.memory
        if candidate.source == "memory" and candidate.face_id >= 0:
            face_id, psi, ambiguous = candidate.face_id, candidate.psi, candidate.psi_ambiguous
        else:
            # The best-matching stored face, unless it is another part type's known face: a
            # look-alike face of another object must not collect this object's rotations.
            matches = [
                m for m in self.match_memory(descriptor, top=3)
                if m[0].part_type in (None, candidate.part_type)
            ]  # fmt: skip
            if matches:
                face, stored, _ = matches[0]
                face_id = face.id
                psi, ambiguous = _descriptor_yaw(self.describer, descriptor, stored)
            else:
                face_id = memory.add_face(self.describer.name, descriptor.to_dict())
                psi, ambiguous = 0.0, False
            # Later attempts of this cycle see the face they are adding evidence to.
            cycle.match = None
        if ambiguous and not success:
            # The face's frame is known here only modulo a half turn, so the rejection cannot
            # be placed in it: recorded, it would exclude the right rotation of the next
            # sighting, which lies the other way round. The cycle still excludes it.
            return
        memory.touch(face_id)
        R_stored = np.asarray(candidate.R_delta) @ rot_z(-psi)
        memory.record(face_id, candidate.part_type, _orthonormal(R_stored), success)

    def close(self) -> None:
        if self._cycle is not None and not self._cycle.success:
            self._close_part(False)
            self._cycle = None
        self.memory.close()


def _label_shares(descriptor) -> dict[int, float] | None:
    """Each colour label's share of the object's area over the series (MLN descriptors)."""
    stats = getattr(descriptor, "label_stats", None)
    if stats is None:
        return None
    return {int(k): float(v[0]) for k, v in stats.items()}


def _up_in_arrival_frame(R_delta: np.ndarray) -> np.ndarray:
    """The direction, in the part's orientation as it arrived, that ``R_delta`` turns up: two
    rotations bring the same face up exactly when these agree (whatever their yaw)."""
    return np.asarray(R_delta, float).T @ np.array([0.0, 0.0, 1.0])


def _square_footprint(descriptor, tolerance: float = 0.12) -> bool:
    """The descriptor's footprint has sides within ``tolerance`` of each other."""
    g = getattr(descriptor, "geometry", None)
    if g is None:
        return False
    length, width = float(g.size_m[0]), float(g.size_m[1])
    return abs(length - width) <= tolerance * max(length, width)


def _box_from_views(top: np.ndarray, R_pick: np.ndarray, descriptor) -> tuple:
    """The part's box in the estimated frame, and whether it looks like a prism.

    The estimate measures the top face; the descriptor's footprint (every part pixel on the
    table plane) is wider when slanted sides show (a prism lying on a side: its top is a ridge
    or a narrow flat). A footprint that fills its rectangle poorly (hexagon 0.75, triangle 0.5)
    is a prism standing on a cap.

    Returns:
        (extents, prism_side, prism_cap).
    """
    extents = np.array(top, float)
    g = getattr(descriptor, "geometry", None)
    if g is None:
        return extents, False, False
    length, width = float(g.size_m[0]), float(g.size_m[1])
    est_yaw = math.atan2(R_pick[1, 0], R_pick[0, 0])
    along = abs(math.cos(float(g.yaw_rad) - est_yaw)) >= math.sqrt(0.5)
    fx, fy = (length, width) if along else (width, length)
    extents[0], extents[1] = max(extents[0], fx), max(extents[1], fy)
    prism_side = top[0] * top[1] < 0.75 * extents[0] * extents[1]
    fill = float(getattr(g, "area_m2", length * width)) / max(length * width, 1e-12)
    prism_cap = not prism_side and fill < 0.85
    return extents, bool(prism_side), bool(prism_cap)


def _tilt_bringing_up(axis: int, sign: int) -> str:
    """Name of the quarter-turn tilt that brings estimated axis ``sign * e_axis`` up."""
    # rot_y(-90) takes +x to +z; rot_y(+90) takes -x up; rot_x(+90) takes +y up... check:
    # rot_x(a) e_y = (0, cos a, sin a): a = +90 puts +y on +z.
    if axis == 0:
        return "y-90" if sign > 0 else "y+90"
    return "x+90" if sign > 0 else "x-90"


def _orthonormal(R: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(R)
    R = U @ Vt
    if np.linalg.det(R) < 0:
        U[:, -1] *= -1
        R = U @ Vt
    return R
