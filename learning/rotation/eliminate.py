"""The eliminate learner: per face, try rotation hypotheses and rule out what camera 2 rejects.

Where it sits: it is the cell's learning service ``eliminate``. For each part the cell hands it
camera 1's observation (``descriptor``: a :class:`perception.base.FaceDescriptor`; ``estimate``:
the part pose with ``extents_xyz``; ``appearance``: a chromaticity histogram or ``None``), it
answers a :class:`Decision` (the rotation Θ to try), and camera 2's verdict comes back through
:meth:`EliminateLearner.feedback`. A success makes the descriptor a known face with its Θ. Its
memory is a SQLite file (WAL mode, one transaction per verdict), so a second run resumes what
the first learned and an aborted cycle (no verdict) changes nothing.

Θ is a world orientation of the *estimated part frame* (z up, x along the longer side of the top
face) at the place station. Hypotheses are the 24 rotations of a box onto itself
(:func:`kinematics.rotations.box_rotations`), then each of them turned about world z by every
multiple of :data:`YAW_STEP_DEG`; the target image (the one prior the cell has) ranks them: the
goal's top face must have the target face's size, and its long side the target's direction.
"""

from __future__ import annotations

import json
import math
import sqlite3
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from kinematics.rotations import box_rotations
from learning.exceptions import MemoryFileError, RotationInputError
from learning.rotation.hypotheses import TargetFace

__all__ = ["Decision", "EliminateLearner", "YAW_STEP_DEG", "rotation_hypotheses"]


class Decision(NamedTuple):
    """The learner's choice for one attempt.

    Attributes:
        part_type: The part type it believes this is.
        hypothesis: Index into :func:`rotation_hypotheses` (the first 24 are
            :func:`kinematics.rotations.box_rotations`).
        R_world_goal: Θ as a 3x3 world orientation of the estimated part frame at the goal.
        source: "memory" (a known face) or "explore" (an untried hypothesis).
        face_key: Memory row of the matched face, or -1 for a new one.
        score: Match score of the face in memory (0 for a new one).
        goal_kind: What the goal rests on: "box" (a face of the part's box down) or
            "prism-side" (a prism lying on a side, turned about its axis by a multiple of its
            side angle); the planner accepts side rests only for the latter.
    """

    part_type: str
    hypothesis: int
    R_world_goal: np.ndarray
    source: str
    face_key: int
    score: float
    goal_kind: str = "box"


_BOX = box_rotations()  # what exploring tries
YAW_STEP_DEG = 30  # hints from camera 2 may turn a goal by any multiple of this


def _turned(k: int, Q: np.ndarray) -> np.ndarray:
    a = math.radians(YAW_STEP_DEG * k)
    Rz = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0, 0, 1.0]])
    return Rz @ Q


# Hypothesis h is _ROTATIONS[h]: the 24 box rotations first (what exploring tries), then each of
# them turned about world z by every multiple of YAW_STEP_DEG (what camera 2's yaw hints may ask
# for: a hexagonal face, or a box estimated 30 degrees off, needs turns a box group lacks).
_ROTATIONS = [_turned(k, Q) for k in range(360 // YAW_STEP_DEG) for Q in _BOX]


def rotation_hypotheses() -> list[np.ndarray]:
    """Every hypothesis' world orientation, by index (a new list)."""
    return [R.copy() for R in _ROTATIONS]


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


class EliminateLearner:
    """Tries hypotheses per face and eliminates the ones camera 2 rejects.

    It is the cell's learning service ``eliminate`` (the cell's ``LearningService`` interface:
    :meth:`decide`, :meth:`feedback`, :attr:`memory_digest`, :meth:`close`).

    Args:
        describer: The face describer (:class:`perception.base.FaceDescriber`: ``match`` ranks
            the memory's faces, ``descriptor_from_dict`` reads them back).
        targets: The part types' target-image facts (:class:`TargetFace`).
        memory_path: The SQLite file (created when missing).
        size_tolerance: Relative size mismatch at which a hypothesis is ranked last.
        describer_name: The name the memory files faces under (default ``describer.name``), so
            that one file can hold the faces of several describers.

    Raises:
        RotationInputError: No target.
        MemoryFileError: The file is not SQLite, or was written by another program (the message
            names the file).
    """

    name = "eliminate"

    def __init__(
        self,
        describer,
        targets: Sequence[TargetFace],
        memory_path: str | Path,
        size_tolerance: float = 0.2,
        describer_name: str | None = None,
    ) -> None:
        self.describer = describer
        self.describer_name = str(describer_name or describer.name)
        self.targets = list(targets)
        if not self.targets:
            raise RotationInputError("the eliminate learner needs at least one target image")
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
                    f"memory written by {row[0]!r}, not by {_LEARNER_TAG!r}", self.path
                )
        except sqlite3.DatabaseError as error:
            raise MemoryFileError(f"not a usable SQLite memory ({error})", self.path) from None

    # ------------------------------------------------------------------ ranking

    def _faces(self) -> list[tuple]:
        return self.db.execute(
            "SELECT id, descriptor, part_type, hypothesis FROM faces WHERE describer=?",
            (self.describer_name,),
        ).fetchall()

    def _match(self, observation) -> tuple[int, float, str | None, int | None]:
        rows = self._faces()
        if not rows:
            return -1, 0.0, None, None
        stored = []
        for r in rows:
            if r[0] not in self._descriptors:
                self._descriptors[r[0]] = self.describer.descriptor_from_dict(json.loads(r[1]))
            stored.append(self._descriptors[r[0]])
        matches = self.describer.match(observation.descriptor, stored)
        best = matches[0]
        if not best.identified:
            return -1, float(best.score), None, None
        row = rows[best.index]
        return int(row[0]), float(best.score), row[2], row[3]

    def ranked_hypotheses(self, observation) -> list[tuple[str, int]]:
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

    def decide(self, observation, exclude: Sequence[int] = ()) -> Decision | None:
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

    def feedback(self, observation, decision: Decision, success: bool, verdict=None) -> None:
        descriptor = json.dumps(observation.descriptor.to_dict())
        with self.db:  # one transaction per verdict
            key = decision.face_key
            if key < 0:
                # The same part may come back to this face within one cycle: re-match first.
                key, _, _, _ = self._match(observation)
            if key < 0:
                cursor = self.db.execute(
                    "INSERT INTO faces (describer, descriptor) VALUES (?, ?)",
                    (self.describer_name, descriptor),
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
            (self.describer_name,),
        ).fetchone()
        return {"faces": int(faces[0]), "known_faces": int(faces[1])}

    def close(self) -> None:
        self.db.close()
