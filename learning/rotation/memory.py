"""The rotation learner's memory: one SQLite file (WAL), one transaction per cycle, no pickle.

Where it sits: the MLN learner (:mod:`learning.rotation.inference`, wrapped for the cell by
:mod:`cell.services_mln`) reads it to decide the rotation Θ for a new part and writes camera 2's
verdict into it. It holds seed 000's two parallel layers (§II, Fig. 3):

* **O^C, identified objects** (``objects``): one row per part type that has a known face.
* **D^C, identified face descriptors** (``faces`` rows with an ``object_id``): each with its
  rotations Θ^C to the target pose (``hypotheses`` rows with ``successes > 0``) and its evidence
  count (camera 2 successes).
* **D^U, unidentified descriptors** (``faces`` rows without ``object_id``): each with the
  hypotheses tried and the ones camera 2 rejected (``hypotheses`` rows with ``failures > 0``).

A success moves a descriptor from D^U to D^C (the latent edge to its object becomes visible).

Θ is stored as ``R_delta``: the world rotation that took the part, as it lay in the stored
descriptor's arrival series, to the target pose (row-major 3x3 JSON). Descriptors are stored as
JSON through their ``to_dict``; nothing is pickled, so a file never runs code when read.

Schema identification: ``PRAGMA application_id`` = :data:`APPLICATION_ID` and
``PRAGMA user_version`` = :data:`SCHEMA_VERSION`. A file that is not SQLite, another program's
database, or a newer schema raises a :class:`learning.exceptions.MemoryFileError` subclass that
names the file; it is never silently reused or overwritten.

Durability: WAL journal with ``synchronous=FULL``; a cycle's writes are one ``BEGIN IMMEDIATE``
... ``COMMIT``, so a crash (even ``kill -9``) in the middle of a cycle loses that cycle only.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import sqlite3
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

import numpy as np

from learning.exceptions import (
    CorruptMemoryError,
    ForeignMemoryError,
    MemoryFileError,
    MemoryVersionError,
    RotationInputError,
)

__all__ = [
    "APPLICATION_ID",
    "SCHEMA_VERSION",
    "FaceRecord",
    "HypothesisRecord",
    "RotationMemory",
    "rotation_angle_deg",
]

APPLICATION_ID = 0x52435254  # "RCRT": robot-cell rotation memory
SCHEMA_VERSION = 1
_SQLITE_MAGIC = b"SQLite format 3\x00"
_TABLES = {"objects", "faces", "hypotheses", "state"}
_HYPOTHESIS_SQL = "SELECT id, face_id, part_type, R_delta, successes, failures FROM hypotheses"

_SCHEMA = """
CREATE TABLE objects (
    id INTEGER PRIMARY KEY,
    part_type TEXT NOT NULL UNIQUE
);
CREATE TABLE faces (
    id INTEGER PRIMARY KEY,
    describer TEXT NOT NULL,
    descriptor TEXT NOT NULL,
    object_id INTEGER REFERENCES objects(id),
    evidence INTEGER NOT NULL DEFAULT 0,
    seen INTEGER NOT NULL DEFAULT 0
);
CREATE TABLE hypotheses (
    id INTEGER PRIMARY KEY,
    face_id INTEGER NOT NULL REFERENCES faces(id),
    part_type TEXT NOT NULL,
    R_delta TEXT NOT NULL,
    successes INTEGER NOT NULL DEFAULT 0,
    failures INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX hypotheses_face ON hypotheses(face_id);
CREATE TABLE state (key TEXT PRIMARY KEY, value TEXT NOT NULL);
"""


class FaceRecord(NamedTuple):
    """One stored face descriptor.

    Attributes:
        id: Row id.
        describer: Name of the describer that made it.
        descriptor: Its ``to_dict`` form.
        part_type: The object O^C it belongs to, or ``None`` while unidentified (D^U).
        evidence: Camera 2 successes on this face.
        seen: Cycles that matched this face.
    """

    id: int
    describer: str
    descriptor: dict
    part_type: str | None
    evidence: int
    seen: int


class HypothesisRecord(NamedTuple):
    """One rotation hypothesis of a face, with camera 2's record.

    Attributes:
        id: Row id.
        face_id: The face it belongs to.
        part_type: The part type (target image) it was judged against.
        R_delta: (3, 3) world rotation from the face's stored arrival pose to the target pose.
        successes: Camera 2 successes.
        failures: Camera 2 rejections.
    """

    id: int
    face_id: int
    part_type: str
    R_delta: np.ndarray
    successes: int
    failures: int


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle of the rotation ``R_a^T R_b`` [deg] (0 when they are equal)."""
    c = (float(np.trace(np.asarray(R_a).T @ np.asarray(R_b))) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def _check_rotation(R: np.ndarray) -> np.ndarray:
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise RotationInputError(f"R_delta must be a finite 3x3 matrix, got shape {R.shape}")
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise RotationInputError("R_delta must be a proper rotation (orthonormal, det +1)")
    return R


class RotationMemory:
    """The SQLite memory of the rotation learner (see the module docstring).

    Args:
        path: The file; created (with its folder) when missing or empty.
        merge_deg: Two hypotheses of one face and part type closer than this are one [deg].

    Raises:
        CorruptMemoryError: The file is not an SQLite database.
        ForeignMemoryError: An SQLite database of another program.
        MemoryVersionError: A rotation memory of another schema version.
        MemoryFileError: The file cannot be created or opened.
    """

    def __init__(self, path: str | Path, merge_deg: float = 20.0) -> None:
        if not 0.0 < float(merge_deg) < 90.0:
            raise RotationInputError(f"merge_deg must be in (0, 90) deg, got {merge_deg!r}")
        self.merge_deg = float(merge_deg)
        self.path = Path(path)
        self._in_transaction = False
        self._faces_read: dict = {}  # describer -> ((changes, data_version), faces): faces()
        fresh = not self.path.exists() or self.path.stat().st_size == 0
        if not fresh:
            self._check_magic()
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise MemoryFileError(f"cannot create the folder ({error.strerror})", path) from None
        try:
            self.db = sqlite3.connect(str(self.path), isolation_level=None)
        except sqlite3.Error as error:
            raise MemoryFileError(f"cannot open the memory ({error})", path) from None
        try:
            self._open(fresh)
        except (sqlite3.DatabaseError, UnicodeDecodeError) as error:
            self.db.close()
            raise CorruptMemoryError(f"not a usable SQLite memory ({error})", path) from None
        except MemoryFileError:
            self.db.close()
            raise

    # ------------------------------------------------------------------ opening

    def _check_magic(self) -> None:
        try:
            with self.path.open("rb") as f:
                head = f.read(len(_SQLITE_MAGIC))
        except OSError as error:
            raise MemoryFileError(f"cannot read the memory ({error.strerror})", self.path) from None
        if head != _SQLITE_MAGIC:
            raise CorruptMemoryError(
                "not an SQLite database (bad header); move it away or pass another --memory",
                self.path,
            )

    def _open(self, fresh: bool) -> None:
        db = self.db
        app_id = int(db.execute("PRAGMA application_id").fetchone()[0])
        version = int(db.execute("PRAGMA user_version").fetchone()[0])
        tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if app_id == 0 and not tables:
            fresh = True
        elif app_id != APPLICATION_ID:
            raise ForeignMemoryError(
                f"an SQLite database of another program (application_id {app_id:#x}, tables "
                f"{', '.join(sorted(tables)) or 'none'}), not a rotation memory "
                f"(application_id {APPLICATION_ID:#x})",
                self.path,
            )
        elif version != SCHEMA_VERSION:
            raise MemoryVersionError(
                f"rotation memory schema version {version}; this code reads version "
                f"{SCHEMA_VERSION} only",
                self.path,
                version,
                SCHEMA_VERSION,
            )
        elif not tables >= _TABLES:
            raise CorruptMemoryError(
                f"rotation memory lacks tables {', '.join(sorted(_TABLES - tables))}", self.path
            )
        if not fresh:
            # Every check reads only, before the switch to WAL below writes the file's header:
            # a memory that is refused is left byte for byte as it was.
            # A damaged page shows up here rather than in the middle of a cycle (the full
            # integrity check: quick_check passes an index page cut short by a truncation).
            check = db.execute("PRAGMA integrity_check").fetchone()[0]
            if check != "ok":
                raise CorruptMemoryError(f"integrity check failed ({check})", self.path)
            self._check_rows()
        db.execute("PRAGMA journal_mode=WAL")
        db.execute("PRAGMA synchronous=FULL")
        db.execute("PRAGMA foreign_keys=ON")
        if fresh:
            db.execute("BEGIN IMMEDIATE")
            for statement in _SCHEMA.split(";"):
                if statement.strip():
                    db.execute(statement)
            db.execute(f"PRAGMA application_id={APPLICATION_ID}")
            db.execute(f"PRAGMA user_version={SCHEMA_VERSION}")
            db.execute("COMMIT")

    def _check_rows(self) -> None:
        """Decode every row once at opening, so a damaged one is refused before any cycle."""
        self.faces()
        for r in self.db.execute(f"{_HYPOTHESIS_SQL} ORDER BY id"):
            self._hypothesis(r)
        for key, value in self.db.execute("SELECT key, value FROM state"):
            self._json("state", key, "value", value)
        self.digest()  # every row of every table in rowid order, as a digest reads them later

    # ------------------------------------------------------------------ transactions

    @contextlib.contextmanager
    def transaction(self) -> Iterator[RotationMemory]:
        """One cycle's writes: all of them are committed, or none (exception or crash)."""
        if self._in_transaction:
            raise MemoryFileError("nested transaction", self.path)
        self.db.execute("BEGIN IMMEDIATE")
        self._in_transaction = True
        try:
            yield self
        except BaseException:
            self.db.execute("ROLLBACK")
            self._faces_read.clear()  # it may hold rows read inside the transaction
            raise
        else:
            self.db.execute("COMMIT")
        finally:
            self._in_transaction = False

    def _require_transaction(self) -> None:
        if not self._in_transaction:
            raise MemoryFileError("writes need a transaction (use `with memory.transaction()`)",
                                  self.path)  # fmt: skip

    # ------------------------------------------------------------------ reading

    def faces(self, describer: str | None = None) -> list[FaceRecord]:
        """Every stored face (of one describer when given), in insertion order.

        Read once per change of the file: a decision asks for them several times, and parsing
        every descriptor's JSON again took about a third of it (100 faces). The cache is keyed
        by this connection's row changes and SQLite's ``data_version`` (another connection's
        commits), so a write by anyone is seen."""
        version = (self.db.total_changes, self.db.execute("PRAGMA data_version").fetchone()[0])
        hit = self._faces_read.get(describer)
        if hit is not None and hit[0] == version:
            return list(hit[1])
        out = self._read_faces(describer)
        self._faces_read[describer] = (version, out)
        return list(out)

    def _read_faces(self, describer: str | None) -> list[FaceRecord]:
        sql = (
            "SELECT f.id, f.describer, f.descriptor, o.part_type, f.evidence, f.seen FROM faces f "
            "LEFT JOIN objects o ON o.id = f.object_id"
        )
        args: tuple = ()
        if describer is not None:
            sql += " WHERE f.describer = ?"
            args = (describer,)
        rows = self.db.execute(sql + " ORDER BY f.id", args).fetchall()
        out = []
        for r in rows:
            descriptor = self._json("faces", r[0], "descriptor", r[2])
            if not isinstance(descriptor, dict):
                self._corrupt("faces", r[0], "descriptor", r[2], "a JSON object")
            self._integers("faces", r[0], ("evidence", r[4]), ("seen", r[5]))
            if not isinstance(r[1], str) or not (r[3] is None or isinstance(r[3], str)):
                self._corrupt("faces", r[0], "describer/part_type", (r[1], r[3]), "text")
            out.append(FaceRecord(r[0], r[1], descriptor, r[3], r[4], r[5]))
        return out

    def _corrupt(self, table: str, row_id, column: str, value, expected: str):
        shown = repr(value) if len(repr(value)) <= 80 else repr(value)[:77] + "..."
        raise CorruptMemoryError(
            f"table {table}, row {row_id}: column {column} holds {shown}, expected {expected} "
            "(the file was damaged or edited; it is left as it is)",
            self.path,
        )

    def _json(self, table: str, row_id, column: str, text):
        if not isinstance(text, str):
            self._corrupt(table, row_id, column, text, "JSON text")
        try:
            return json.loads(text)
        except ValueError:
            self._corrupt(table, row_id, column, text, "JSON text")

    def _integers(self, table: str, row_id, *columns: tuple[str, object]) -> None:
        for column, value in columns:
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                self._corrupt(table, row_id, column, value, "an integer >= 0")

    def face(self, face_id: int) -> FaceRecord:
        for f in self.faces():
            if f.id == face_id:
                return f
        raise RotationInputError(f"no face {face_id} in {self.path}")

    def hypotheses(self, face_id: int) -> list[HypothesisRecord]:
        """The hypotheses of one face, most successful first."""
        rows = self.db.execute(
            f"{_HYPOTHESIS_SQL} WHERE face_id = ? ORDER BY successes - failures DESC, id",
            (face_id,),
        ).fetchall()
        return [self._hypothesis(r) for r in rows]

    def _hypothesis(self, r: tuple) -> HypothesisRecord:
        R = self._json("hypotheses", r[0], "R_delta", r[3])
        try:
            R = np.array(R, float).reshape(3, 3)
        except (TypeError, ValueError):
            R = None
        if R is None or not np.all(np.isfinite(R)):
            self._corrupt("hypotheses", r[0], "R_delta", r[3], "9 finite numbers")
        if not isinstance(r[2], str):
            self._corrupt("hypotheses", r[0], "part_type", r[2], "text")
        self._integers("hypotheses", r[0], ("successes", r[4]), ("failures", r[5]))
        return HypothesisRecord(r[0], r[1], r[2], R, r[4], r[5])

    def objects(self) -> dict[str, list[int]]:
        """O^C: every identified part type with the ids of its known faces."""
        out: dict[str, list[int]] = {}
        for f in self.faces():
            if f.part_type is not None:
                out.setdefault(f.part_type, []).append(f.id)
        return out

    def state(self, key: str, default=None):
        row = self.db.execute("SELECT value FROM state WHERE key = ?", (key,)).fetchone()
        return self._json("state", key, "value", row[0]) if row is not None else default

    def counts(self) -> dict[str, int]:
        """Sizes of the layers: objects, identified and unidentified faces, hypotheses."""
        faces = self.db.execute("SELECT COUNT(*), COUNT(object_id) FROM faces").fetchone()
        n_obj = self.db.execute("SELECT COUNT(*) FROM objects").fetchone()[0]
        n_hyp = self.db.execute("SELECT COUNT(*) FROM hypotheses").fetchone()[0]
        return {
            "objects": int(n_obj),
            "identified_faces": int(faces[1]),
            "unidentified_faces": int(faces[0] - faces[1]),
            "hypotheses": int(n_hyp),
        }

    def digest(self, include_state: bool = True) -> str:
        """SHA-256 over every row of every table (equal digests: nothing was learned).

        ``include_state=False`` leaves out the bookkeeping (the accuracy window)."""
        h = hashlib.sha256()
        tables = ("objects", "faces", "hypotheses") + (("state",) if include_state else ())
        for table in tables:
            for row in self.db.execute(f"SELECT * FROM {table} ORDER BY rowid"):  # noqa: S608
                h.update(repr(row).encode())
        return h.hexdigest()

    # ------------------------------------------------------------------ writing

    def add_face(self, describer: str, descriptor: dict) -> int:
        """A new unidentified descriptor (D^U); returns its id."""
        self._require_transaction()
        text = json.dumps(descriptor, allow_nan=False)
        cur = self.db.execute(
            "INSERT INTO faces (describer, descriptor) VALUES (?, ?)", (describer, text)
        )
        return int(cur.lastrowid)

    def touch(self, face_id: int) -> None:
        """Count one more sighting of a face."""
        self._require_transaction()
        self.db.execute("UPDATE faces SET seen = seen + 1 WHERE id = ?", (face_id,))

    def record(self, face_id: int, part_type: str, R_delta: np.ndarray, success: bool) -> int:
        """Camera 2's verdict on a hypothesis of a face; returns the hypothesis id.

        A hypothesis of the same part type within ``merge_deg`` of an existing one counts as
        that one. A success identifies the face as belonging to ``part_type`` (D^U -> D^C);
        a failure that leaves no rotation succeeding at least as often as it fails makes it
        unidentified again.
        """
        self._require_transaction()
        R_delta = _check_rotation(R_delta)
        row_id = None
        for h in self.hypotheses(face_id):
            if h.part_type == part_type and rotation_angle_deg(h.R_delta, R_delta) < self.merge_deg:
                row_id = h.id
                break
        if row_id is None:
            cur = self.db.execute(
                "INSERT INTO hypotheses (face_id, part_type, R_delta) VALUES (?, ?, ?)",
                (face_id, part_type, json.dumps(R_delta.ravel().tolist())),
            )
            row_id = int(cur.lastrowid)
        column = "successes" if success else "failures"
        self.db.execute(f"UPDATE hypotheses SET {column} = {column} + 1 WHERE id = ?", (row_id,))  # noqa: S608
        if success:
            self.db.execute("INSERT OR IGNORE INTO objects (part_type) VALUES (?)", (part_type,))
            (object_id,) = self.db.execute(
                "SELECT id FROM objects WHERE part_type = ?", (part_type,)
            ).fetchone()
            self.db.execute(
                "UPDATE faces SET object_id = ?, evidence = evidence + 1 WHERE id = ?",
                (object_id, face_id),
            )
        else:
            # Still identified while a rotation of it succeeds as often as it fails: one
            # appearance can be several physical faces, each right for a different rotation.
            good = [h for h in self.hypotheses(face_id) if 0 < h.successes >= h.failures]
            if not good:
                self.db.execute("UPDATE faces SET object_id = NULL WHERE id = ?", (face_id,))
        return row_id

    def set_state(self, key: str, value) -> None:
        self._require_transaction()
        self.db.execute(
            "INSERT INTO state (key, value) VALUES (?, ?) "
            "ON CONFLICT(key) DO UPDATE SET value = excluded.value",
            (key, json.dumps(value, allow_nan=False)),
        )

    def close(self) -> None:
        with contextlib.suppress(sqlite3.Error):
            self.db.close()
