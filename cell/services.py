"""The cell's perception and learning services: small interfaces, chosen by name.

Where it sits: the cycle (:mod:`cell.run`) hands camera 1's arrival series to a
:class:`PerceptionService` (descriptor + part pose), asks a :class:`LearningService` for the
rotation Θ to try, and reports camera 2's verdict back to it. Both are built by name through
:func:`make_perception` / :func:`make_learning`; :func:`perception_names` / :func:`learning_names`
list the known names. Other packages add their own through the entry-point groups
``robot_cell.perception`` and ``robot_cell.learning`` (an entry point names a service class or
factory; in the perception group it may also name a :class:`perception.base.FaceDescriber`, the
same entry points that :func:`perception.base.make_describer` reads, and is then wrapped in a
:class:`DescriberPerception`).

Shipped defaults, vision only:

* ``histogram`` perception: perception's colour-histogram face describer
  (:mod:`perception.baselines.histogram`) plus the depth-based part pose
  (:mod:`perception.pose`); ``mln`` wraps the MLN describer the same way.
* ``eliminate`` learning: per face descriptor it tries rotation hypotheses and eliminates the
  ones camera 2 rejects; a success makes the descriptor a known face with its Θ. Its memory is a
  SQLite file (WAL mode, one transaction per verdict), so a second run resumes what the first
  learned and an aborted cycle (no verdict) changes nothing.

Θ is a world orientation of the *estimated part frame* (:class:`perception.pose.PartEstimate`:
z up, x along the longer side of the top face) at the place station. Hypotheses are the 24
rotations of a box onto itself; the target image (``target.png``, the one prior the cell has)
ranks them: the goal's top face must have the target face's size, and its long side the target's
direction.
"""

from __future__ import annotations

import json
import math
import sqlite3
from abc import ABC, abstractmethod
from collections.abc import Sequence
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from cell.exceptions import MemoryFileError, UnknownServiceError
from learning.rotation.inference import TargetFace

__all__ = [
    "Decision",
    "EliminateLearner",
    "LearningService",
    "Observation",
    "PerceptionService",
    "DescriberPerception",
    "TargetInfo",
    "box_rotations",
    "chroma_histogram",
    "learning_names",
    "make_learning",
    "make_perception",
    "perception_names",
    "register_learning",
    "register_perception",
]

PERCEPTION_GROUP = "robot_cell.perception"
LEARNING_GROUP = "robot_cell.learning"


# ---------------------------------------------------------------------- data


class Observation(NamedTuple):
    """What perception makes of one arrival series.

    Attributes:
        descriptor: The face descriptor (a :class:`perception.base.FaceDescriptor`).
        estimate: The part pose (:class:`perception.pose.PartEstimate`) in the genuine frame.
        genuine: Index of the genuine frame in the series.
        appearance: Chromaticity histogram of the part's pixels in the genuine frame
            (:func:`chroma_histogram`), for ranking part types against target images.
    """

    descriptor: Any
    estimate: Any
    genuine: int
    appearance: np.ndarray | None = None


CHROMA_BINS = 8


def chroma_histogram(rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Normalised 2-D histogram of the chromaticity ``(r, g) / (r + g + b)`` of masked pixels.

    Chromaticity ignores the light's intensity, so camera 1 (random light) and a target image
    (controlled light) compare. Near-black pixels (no colour to speak of) are left out.
    """
    pixels = np.asarray(rgb, np.float64)[np.asarray(mask, bool)]
    total = pixels.sum(axis=1)
    pixels, total = pixels[total > 30], total[total > 30]
    hist = np.zeros((CHROMA_BINS, CHROMA_BINS))
    if len(pixels):
        r, g = pixels[:, 0] / total, pixels[:, 1] / total
        hist, _, _ = np.histogram2d(r, g, bins=CHROMA_BINS, range=[[0, 1], [0, 1]])
    s = hist.sum()
    return (hist / s).ravel() if s > 0 else hist.ravel()


# What the cell reads from one part type's ``target.png`` (vision only: sizes, yaw and colours of
# the target face in camera 2's image) is exactly what the rotation learner knows of a part type,
# so it is one type. The cell fills every field but ``descriptor``, which a describer-backed
# learner adds (:mod:`cell.services_mln`).
TargetInfo = TargetFace


class Decision(NamedTuple):
    """The learner's choice for one attempt.

    Attributes:
        part_type: The part type it believes this is.
        hypothesis: Index into :func:`box_rotations`.
        R_world_goal: Θ as a 3x3 world orientation of the estimated part frame at the goal.
        source: "memory" (a known face) or "explore" (an untried hypothesis).
        face_key: Memory row of the matched face, or -1 for a new one.
        score: Match score of the face in memory (0 for a new one).
    """

    part_type: str
    hypothesis: int
    R_world_goal: np.ndarray
    source: str
    face_key: int
    score: float


def box_rotations() -> list[np.ndarray]:
    """The 24 proper rotations mapping the axis-aligned box frame onto itself, identity first.

    Ordered by which axis ends up on world +z (+z, -z, +x, -x, +y, -y), then by yaw 0, 90, 180,
    270 degrees about world z.
    """
    ups = [
        np.eye(3),
        np.diag([1.0, -1.0, -1.0]),  # half turn about x: -z up
        np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]),  # +x up
        np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]),  # -x up
        np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),  # +y up
        np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),  # -y up
    ]
    out = []
    for R_up in ups:
        for k in range(4):
            c, s = round(math.cos(k * math.pi / 2)), round(math.sin(k * math.pi / 2))
            Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            out.append(Rz @ R_up)
    return out


_BOX = box_rotations()
YAW_STEP_DEG = 30  # hints from camera 2 may turn a goal by any multiple of this


def _turned(k: int, Q: np.ndarray) -> np.ndarray:
    a = math.radians(YAW_STEP_DEG * k)
    Rz = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0, 0, 1.0]])
    return Rz @ Q


# Hypothesis h is _ROTATIONS[h]: the 24 box rotations first (what exploring tries), then each of
# them turned about world z by every multiple of YAW_STEP_DEG (what camera 2's yaw hints may ask
# for: a hexagonal face, or a box estimated 30 degrees off, needs turns a box group lacks).
_ROTATIONS = [_turned(k, Q) for k in range(360 // YAW_STEP_DEG) for Q in _BOX]


# ---------------------------------------------------------------------- perception


class PerceptionService(ABC):
    """Turns camera frames into descriptors and part poses."""

    name: str = ""

    @abstractmethod
    def fit_background(self, camera: str, empty_frames: Sequence) -> None:
        """Learn the empty scene of ``camera`` ("camera1" or "camera2")."""

    @abstractmethod
    def observe(self, frames: Sequence, camera: str = "camera1") -> Observation:
        """Describe a series of ``camera`` (camera 1's arrival series, or one frame of the part
        where it lies) and estimate the part's pose.

        Raises:
            perception.exceptions.PerceptionError: No part in the frames (``NoObjectError``,
                ``NoPartFoundError``) or malformed frames.
        """

    @abstractmethod
    def locate(self, camera: str, frame) -> Any:
        """The part's :class:`perception.pose.PartEstimate` in one frame of ``camera``."""

    @abstractmethod
    def match(self, query, candidates: Sequence) -> list:
        """Rank stored descriptors against ``query`` (:class:`perception.base.Match` list)."""

    @abstractmethod
    def descriptor_to_dict(self, descriptor) -> dict: ...

    @abstractmethod
    def descriptor_from_dict(self, d: dict): ...


class DescriberPerception(PerceptionService):
    """A perception service around one of perception's registered face describers.

    Args:
        describer: Registry name in :func:`perception.base.make_describer`.
    """

    def __init__(self, describer: str = "histogram") -> None:
        from perception.base import make_describer

        self.describer = make_describer(describer)
        self.name = describer
        self.backgrounds: dict[str, Any] = {}

    def fit_background(self, camera: str, empty_frames: Sequence) -> None:
        from perception.segmentation import Background

        self.backgrounds[camera] = Background.fit(list(empty_frames))

    def _background(self, camera: str):
        if camera not in self.backgrounds:
            from perception.exceptions import InvalidInputError

            raise InvalidInputError(f"no empty-scene background for {camera}; fit it first")
        return self.backgrounds[camera]

    def observe(self, frames: Sequence, camera: str = "camera1") -> Observation:
        from perception.pose import estimate_part_pose
        from perception.segmentation import segment_series

        background = self._background(camera)
        series = segment_series(list(frames), background)
        view = series.genuine_view
        descriptor = self.describer.describe(list(frames), background)
        estimate = estimate_part_pose(view.frame, background.depth_m, mask=view.mask)
        appearance = chroma_histogram(view.rgb, view.mask)
        return Observation(descriptor, estimate, view.frame_index, appearance)

    def locate(self, camera: str, frame):
        from perception.pose import estimate_part_pose

        background = self._background(camera)
        return estimate_part_pose(frame, background.depth_m)

    def match(self, query, candidates: Sequence) -> list:
        return self.describer.match(query, list(candidates))

    def descriptor_to_dict(self, descriptor) -> dict:
        return descriptor.to_dict()

    def descriptor_from_dict(self, d: dict):
        return self.describer.descriptor_from_dict(d)


# ---------------------------------------------------------------------- learning


class LearningService(ABC):
    """Decides the rotation Θ for a part and learns from camera 2's verdicts."""

    name: str = ""

    @abstractmethod
    def decide(self, observation: Observation, exclude: Sequence[int] = ()) -> Decision | None:
        """The next attempt for this part, or ``None`` when no hypothesis is left.

        Args:
            observation: Camera 1's observation of the part.
            exclude: Hypotheses already found infeasible (or tried) in this cycle.
        """

    @abstractmethod
    def feedback(
        self, observation: Observation, decision: Decision, success: bool, verdict=None
    ) -> None:
        """Camera 2's verdict on ``decision`` (one transaction); ``verdict`` is the full
        :class:`cell.validation.Verdict` when the learner wants more than success."""

    @property
    @abstractmethod
    def memory_digest(self) -> str:
        """A digest of everything learned (tests compare it across an aborted cycle)."""

    def close(self) -> None:  # noqa: B027 - optional
        """Release files."""


_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS faces (
    id INTEGER PRIMARY KEY,
    describer TEXT NOT NULL,
    descriptor TEXT NOT NULL,
    part_type TEXT,
    hypothesis INTEGER,
    successes INTEGER NOT NULL DEFAULT 0,
    failures INTEGER NOT NULL DEFAULT 0
);
CREATE TABLE IF NOT EXISTS hints (
    face_id INTEGER NOT NULL REFERENCES faces(id),
    part_type TEXT NOT NULL,
    hypothesis INTEGER NOT NULL
);
CREATE TABLE IF NOT EXISTS tried (
    face_id INTEGER NOT NULL REFERENCES faces(id),
    part_type TEXT NOT NULL,
    hypothesis INTEGER NOT NULL,
    success INTEGER NOT NULL
);
"""
_LEARNER_TAG = "robot-cell eliminate learner v1"


class EliminateLearner(LearningService):
    """Tries hypotheses per face and eliminates the ones camera 2 rejects.

    Args:
        perception: The perception service (matching descriptors).
        targets: The part types' target-image facts (:class:`TargetInfo`).
        memory_path: The SQLite file (created when missing).
        size_tolerance: Relative size mismatch at which a hypothesis is ranked last.

    Raises:
        MemoryFileError: The file is not SQLite, or was written by another program.
    """

    name = "eliminate"

    def __init__(
        self,
        perception: PerceptionService,
        targets: Sequence[TargetInfo],
        memory_path: str | Path,
        size_tolerance: float = 0.2,
    ) -> None:
        self.perception = perception
        self.targets = list(targets)
        if not self.targets:
            raise MemoryFileError("the eliminate learner needs at least one target image")
        self.size_tolerance = float(size_tolerance)
        # Weights of the ranking terms: relative size mismatch + yaw_weight * yaw mismatch [rad]
        # + colour_weight * (1 - chromaticity overlap with the target). Measured on 16 arrivals
        # (oracle rank of the right hypothesis), colour only hurts: a part's top face rarely
        # has the target's colours, so it is off by default.
        self.yaw_weight = 0.5
        self.colour_weight = 0.0
        self._ranked: dict[int, tuple] = {}
        self._descriptors: dict[int, Any] = {}  # face id -> descriptor (rows never change)
        self.path = Path(memory_path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self.db = sqlite3.connect(str(self.path))
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.executescript(_SCHEMA)
            row = self.db.execute("SELECT value FROM meta WHERE key='learner'").fetchone()
            if row is None:
                with self.db:
                    self.db.execute("INSERT INTO meta VALUES ('learner', ?)", (_LEARNER_TAG,))
            elif row[0] != _LEARNER_TAG:
                raise MemoryFileError(
                    f"{self.path}: memory written by {row[0]!r}, not by {_LEARNER_TAG!r}"
                )
        except sqlite3.DatabaseError as error:
            raise MemoryFileError(f"{self.path}: not a usable SQLite memory ({error})") from None

    # ------------------------------------------------------------------ ranking

    def _faces(self) -> list[tuple]:
        return self.db.execute(
            "SELECT id, descriptor, part_type, hypothesis FROM faces WHERE describer=?",
            (self.perception.name,),
        ).fetchall()

    def _match(self, observation: Observation) -> tuple[int, float, str | None, int | None]:
        rows = self._faces()
        if not rows:
            return -1, 0.0, None, None
        stored = []
        for r in rows:
            if r[0] not in self._descriptors:
                self._descriptors[r[0]] = self.perception.descriptor_from_dict(json.loads(r[1]))
            stored.append(self._descriptors[r[0]])
        matches = self.perception.match(observation.descriptor, stored)
        best = matches[0]
        if not best.identified:
            return -1, float(best.score), None, None
        row = rows[best.index]
        return int(row[0]), float(best.score), row[2], row[3]

    def ranked_hypotheses(self, observation: Observation) -> list[tuple[str, int]]:
        """Every (part type, hypothesis), most plausible first, from the target images.

        With Θ applied, the estimated box's top face must have the target face's sides and its
        long side must lie along the target's long side (modulo a half turn; any quarter turn
        for a square face). Mismatches are ranked by how far off they are.
        """
        cached = self._ranked.get(id(observation))
        if cached is not None and cached[0] is observation:
            return cached[1]
        extents = np.asarray(observation.estimate.extents_xyz, float)
        scored = []
        for t_index, target in enumerate(self.targets):
            colour = 0.0
            if observation.appearance is not None:
                colour = 1.0 - float(np.minimum(observation.appearance, target.appearance).sum())
            for h, R in enumerate(_BOX):
                up_axis = int(np.argmax(np.abs(R[2])))
                sides = [i for i in range(3) if i != up_axis]
                a, b = extents[sides[0]], extents[sides[1]]
                long_axis = sides[0] if a >= b else sides[1]
                size = (max(a, b), min(a, b))
                want = target.size_at(float(extents[up_axis]))
                size_err = max(abs(size[0] - want[0]) / want[0], abs(size[1] - want[1]) / want[1])
                long_dir = R[:, long_axis]
                yaw = math.atan2(long_dir[1], long_dir[0])
                period = math.pi / 2 if target.square else math.pi
                d = (yaw - target.yaw_rad) % period
                yaw_err = min(d, period - d)
                score = size_err + self.yaw_weight * yaw_err + self.colour_weight * colour
                scored.append((score, t_index, h))
        scored.sort()
        ranked = [(self.targets[t].part_type, h) for _, t, h in scored]
        self._ranked = {id(observation): (observation, ranked)}  # the part in process only
        return ranked

    # ------------------------------------------------------------------ the interface

    def decide(self, observation: Observation, exclude: Sequence[int] = ()) -> Decision | None:
        key, score, part_type, hypothesis = self._match(observation)
        excluded = set(exclude)
        if hypothesis is not None and hypothesis not in excluded:
            return Decision(part_type, hypothesis, _ROTATIONS[hypothesis], "memory", key, score)
        failed = set()
        if key >= 0:
            failed = {
                (r[0], r[1])
                for r in self.db.execute(
                    "SELECT part_type, hypothesis FROM tried WHERE face_id=? AND success=0",
                    (key,),
                )
            }
        if key >= 0:
            # Camera 2 saw the right face turned: its correction comes first.
            for part, h in self.db.execute(
                "SELECT part_type, hypothesis FROM hints WHERE face_id=? ORDER BY rowid DESC",
                (key,),
            ):
                if (part, h) not in failed and h not in excluded:
                    return Decision(part, h, _ROTATIONS[h], "hint", key, score)
        for part, h in self.ranked_hypotheses(observation):
            if (part, h) in failed or h in excluded:
                continue
            return Decision(part, h, _ROTATIONS[h], "explore", key, score)
        return None

    def feedback(
        self, observation: Observation, decision: Decision, success: bool, verdict=None
    ) -> None:
        descriptor = json.dumps(self.perception.descriptor_to_dict(observation.descriptor))
        with self.db:  # one transaction per verdict
            key = decision.face_key
            if key < 0:
                # The same part may come back to this face within one cycle: re-match first.
                key, _, _, _ = self._match(observation)
            if key < 0:
                cursor = self.db.execute(
                    "INSERT INTO faces (describer, descriptor) VALUES (?, ?)",
                    (self.perception.name, descriptor),
                )
                key = int(cursor.lastrowid)
            self.db.execute(
                "INSERT INTO tried VALUES (?, ?, ?, ?)",
                (key, decision.part_type, decision.hypothesis, int(success)),
            )
            if success:
                self.db.execute(
                    "UPDATE faces SET part_type=?, hypothesis=?, successes=successes+1 WHERE id=?",
                    (decision.part_type, decision.hypothesis, key),
                )
            else:
                self.db.execute("UPDATE faces SET failures=failures+1 WHERE id=?", (key,))
                turned = getattr(verdict, "best_any_yaw", 0.0) >= getattr(verdict, "threshold", 1.0)
                if verdict is not None and not turned:
                    # No yaw makes it look like the target: the wrong face is up, so every
                    # hypothesis that puts the same face of the box up fails as well.
                    up_row = decision.R_world_goal[2]
                    for h, Q in enumerate(_ROTATIONS):
                        if h != decision.hypothesis and np.allclose(Q[2], up_row, atol=1e-6):
                            self.db.execute(
                                "INSERT INTO tried VALUES (?, ?, ?, 0)",
                                (key, decision.part_type, h),
                            )
                if verdict is not None and turned and verdict.yaw_offset_deg != 0.0:
                    # The target face is up but turned by the offset: turn the goal back.
                    a = -math.radians(verdict.yaw_offset_deg)
                    Rz = np.array(
                        [[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0],
                         [0.0, 0.0, 1.0]]
                    )  # fmt: skip
                    R = Rz @ decision.R_world_goal
                    nearest = int(np.argmax([np.trace(R.T @ Q) for Q in _ROTATIONS]))
                    self.db.execute(
                        "INSERT INTO hints VALUES (?, ?, ?)", (key, decision.part_type, nearest)
                    )
                # A remembered Θ that camera 2 now rejects is no longer trusted.
                self.db.execute(
                    "UPDATE faces SET hypothesis=NULL WHERE id=? AND hypothesis=? AND part_type=?",
                    (key, decision.hypothesis, decision.part_type),
                )

    @property
    def memory_digest(self) -> str:
        import hashlib

        h = hashlib.sha256()
        for table in ("faces", "tried", "hints"):
            for row in self.db.execute(f"SELECT * FROM {table} ORDER BY rowid"):  # noqa: S608
                h.update(repr(row).encode())
        return h.hexdigest()

    def stats(self) -> dict:
        faces = self.db.execute(
            "SELECT COUNT(*), COUNT(hypothesis) FROM faces WHERE describer=?",
            (self.perception.name,),
        ).fetchone()
        return {"faces": int(faces[0]), "known_faces": int(faces[1])}

    def close(self) -> None:
        self.db.close()


# ---------------------------------------------------------------------- registries

_PERCEPTION: dict[str, Any] = {
    "histogram": lambda **kw: DescriberPerception("histogram", **kw),
    "mln": lambda **kw: DescriberPerception("mln", **kw),
}
_LEARNING: dict[str, Any] = {
    "eliminate": EliminateLearner,
    "mln": lambda *a: __import__("cell.services_mln").services_mln.MLNLearningService(*a),
}


def register_perception(name: str, factory) -> None:
    """Add a perception service factory ``factory(**kwargs) -> PerceptionService``."""
    _PERCEPTION[name] = factory


def register_learning(name: str, factory) -> None:
    """Add a learning service factory ``factory(perception, targets, memory_path)``."""
    _LEARNING[name] = factory


def _entry_points(group: str, registry: dict) -> None:
    for ep in entry_points(group=group):
        if ep.name in registry:
            continue
        obj = ep.load()
        if group == PERCEPTION_GROUP and _is_describer(obj):
            # perception.base reads the same group for face describers: such an entry point
            # becomes a perception service around that describer.
            name = getattr(obj, "name", "") or ep.name
            registry[ep.name] = lambda _name=name, **kw: DescriberPerception(_name, **kw)
        else:
            registry[ep.name] = obj


def _is_describer(obj) -> bool:
    import inspect

    from perception.base import FaceDescriber

    return inspect.isclass(obj) and issubclass(obj, FaceDescriber)


def perception_names() -> list[str]:
    """Known perception services: one per registered face describer (built-in or from an entry
    point: ``mln``, ``histogram``, ``sift``, ...), plus services registered here."""
    from perception.base import describer_names

    for name in describer_names():
        _PERCEPTION.setdefault(name, lambda _name=name, **kw: DescriberPerception(_name, **kw))
    _entry_points(PERCEPTION_GROUP, _PERCEPTION)
    return sorted(_PERCEPTION)


def learning_names() -> list[str]:
    _entry_points(LEARNING_GROUP, _LEARNING)
    return sorted(_LEARNING)


def make_perception(name: str, **kwargs) -> PerceptionService:
    """The perception service called ``name``.

    Raises:
        UnknownServiceError: No such name (the message lists the known ones).
    """
    if name not in perception_names():
        raise UnknownServiceError("perception", name, perception_names())
    return _PERCEPTION[name](**kwargs)


def make_learning(name: str, perception, targets, memory_path) -> LearningService:
    """The learning service called ``name``.

    Raises:
        UnknownServiceError: No such name (the message lists the known ones).
    """
    if name not in learning_names():
        raise UnknownServiceError("learning", name, learning_names())
    return _LEARNING[name](perception, targets, memory_path)
