"""The rotation learner's hypothesis space: tilts, yaw variants, hypothesis ids and candidates.

Where it sits: :mod:`learning.rotation.inference` ranks :class:`Candidate` rotations built from
this module's pieces; the cell sees each candidate's ``hypothesis`` int (its exclusion lists
and the feedback that names the decision it judged), which :class:`HypothesisId` encodes and
decodes losslessly.

A hypothesis for an unknown face is (part type P, tilt, yaw variant): the tilt brings one face
of the estimated box up, the yaw variant turns the new top face's long side onto the target's.
A memory hypothesis is (stored rotation record, yaw variant); a hint is camera 2's correction.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from learning.exceptions import RotationInputError

__all__ = [
    "Candidate",
    "HypothesisId",
    "TILTS",
    "TargetFace",
    "Tilt",
    "goal_kind_of",
    "in_plane_yaws",
    "rot_x",
    "rot_y",
    "rot_z",
    "tilts",
]

# Encoded ranges of the cell-visible hypothesis int (stable across versions: memory files and
# logs carry it). infer: part * 10000 + tilt * 10 + variant; memory: MEMORY_BASE + 4 * record
# + variant, or for the two further variants of a prism cap's sixth turns MEMORY_CAP_BASE +
# 2 * record + variant - 4; hint: HINT_BASE + ordinal.
MEMORY_BASE = 1_000_000
HINT_BASE = 2_000_000
MEMORY_CAP_BASE = 3_000_000
MEASURED_YAW = 9  # the infer variant whose yaw the shared key atoms measured
_SOURCES = ("infer", "memory", "hint")


def rot_x(a: float) -> np.ndarray:
    """Rotation about x by ``a`` [rad]."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    """Rotation about y by ``a`` [rad]."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    """Rotation about z by ``a`` [rad]."""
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


TILTS = tuple(tilts())


def in_plane_yaws(square: bool, sixths: bool = False) -> list[float]:
    """Yaw variants of a face: a half turn apart, quarter turns for a square face, or sixth
    turns for a prism's cap (a triangle or hexagon: its bounding rectangle lies along any of
    its edges), the half turn first [rad]."""
    if sixths:
        return [k * math.pi / 3 for k in (0, 3, 1, 4, 2, 5)]
    return [k * math.pi / 2 for k in range(4)] if square else [0.0, math.pi]


class HypothesisId(NamedTuple):
    """Which hypothesis a candidate is, and its lossless int code for the cell.

    Attributes:
        source: "infer", "memory" or "hint".
        index: infer: index of the part type in the learner's targets; memory: the stored
            rotation record's id; hint: ordinal of the correction in the part's cycle.
        tilt: infer: index into :data:`TILTS` (0 otherwise).
        variant: infer: yaw variant (:data:`MEASURED_YAW` for the yaw the shared key atoms
            measured); memory: yaw variant of an ambiguous sighting (0..3, 0..5 for a prism's
            cap); 0 for hints.
    """

    source: str
    index: int
    tilt: int = 0
    variant: int = 0

    def encode(self) -> int:
        """The int the cell sees (the same codes as before ids were tuples).

        Raises:
            RotationInputError: A field outside its encodable range.
        """
        s, i, t, v = self
        if s == "infer":
            if not (0 <= i < 100 and 0 <= t < 1000 and 0 <= v < 10):
                raise RotationInputError(f"infer hypothesis out of range: {tuple(self)!r}")
            return i * 10000 + t * 10 + v
        if s == "memory":
            if not (0 <= i < (HINT_BASE - MEMORY_BASE) // 4 and 0 <= v < 6 and t == 0):
                raise RotationInputError(f"memory hypothesis out of range: {tuple(self)!r}")
            return MEMORY_BASE + 4 * i + v if v < 4 else MEMORY_CAP_BASE + 2 * i + v - 4
        if s == "hint":
            if not (0 <= i < MEMORY_CAP_BASE - HINT_BASE and t == 0 and v == 0):
                raise RotationInputError(f"hint hypothesis out of range: {tuple(self)!r}")
            return HINT_BASE + i
        raise RotationInputError(
            f"hypothesis source must be one of {', '.join(_SOURCES)}, got {s!r}"
        )

    @classmethod
    def decode(cls, code: int) -> HypothesisId:
        """Inverse of :meth:`encode`.

        Raises:
            RotationInputError: A negative or non-integer code.
        """
        if not isinstance(code, int | np.integer) or isinstance(code, bool) or code < 0:
            raise RotationInputError(f"hypothesis code must be an integer >= 0, got {code!r}")
        code = int(code)
        if code >= MEMORY_CAP_BASE:
            record, variant = divmod(code - MEMORY_CAP_BASE, 2)
            return cls("memory", record, 0, 4 + variant)
        if code >= HINT_BASE:
            return cls("hint", code - HINT_BASE)
        if code >= MEMORY_BASE:
            record, variant = divmod(code - MEMORY_BASE, 4)
            return cls("memory", record, 0, variant)
        part, rest = divmod(code, 10000)
        tilt, variant = divmod(rest, 10)
        return cls("infer", part, tilt, variant)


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
        """The target face's (long, short) size for a part of this height [m]."""
        d = self.camera_height - part_height
        return (self.size_norm[0] * d, self.size_norm[1] * d)


class Candidate(NamedTuple):
    """One ranked rotation for a part.

    Attributes:
        hypothesis: Stable int id within this part's cycle (:meth:`HypothesisId.encode`).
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

    @property
    def id(self) -> HypothesisId:
        """The hypothesis as a tuple (:meth:`HypothesisId.decode` of ``hypothesis``)."""
        return HypothesisId.decode(self.hypothesis)


BOX_UP_COS = math.cos(math.radians(10.0))  # a goal this close to a box axis rests on a box face


def goal_kind_of(R_world_goal: np.ndarray) -> str:
    """The kind of rest a goal orientation (of the estimated part frame) asks for, from Θ alone.

    A goal whose world up direction lies along one of the estimated box's axes rests on a box
    face ("box"); any other goal is a turn about a level axis that only a prism lying on a side
    can rest in ("prism-side": the sixth and third turns of :data:`TILTS`).
    """
    up_in_part = np.asarray(R_world_goal).T @ np.array([0.0, 0.0, 1.0])
    return "box" if float(np.max(np.abs(up_in_part))) >= BOX_UP_COS else "prism-side"
