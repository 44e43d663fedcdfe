"""The workpiece library (seed 000, Table II): 20 generated parts in three classes.

Where it sits: ``cell parts generate`` writes ``urdf/parts/<ID>/`` (URDF, textured OBJ, texture
atlas, ``target.png``, ``meta.json``); the cell spawns parts with :func:`spawn_part`, and scoring
code reads ground truth with :func:`load_part_meta`, :func:`face_up_from_orientation` and
:func:`face_yaw`. Perception and learning see only ``target.png`` and camera frames.

Part frame: origin at the centre of mass. Boxes: faces 0..5 = +x, -x, +y, -y, +z, -z. Prisms:
axis along z, faces ``cap+z``, ``cap-z``, ``side0`` ... (see :mod:`cell.parts.meta`).

Example::

    meta = load_part_meta("WP3.1")
    face = meta.stable_faces[0]
    quat = orientation_with_face_down(meta, face, yaw_rad=0.3)
    body = spawn_part(client, "WP3.1", (0.45, -0.3, 0.02 + meta.faces[face].distance_m), quat)
"""

from __future__ import annotations

import functools
from pathlib import Path

from cell.exceptions import PartError
from cell.parts.catalog import CLASSES, PART_IDS
from cell.parts.meta import FaceMeta, PartMeta, read_part_meta
from cell.parts.pose import (
    face_down_from_orientation,
    face_tilt_deg,
    face_up_from_orientation,
    face_yaw,
    orientation_with_face_down,
    orientation_with_face_up,
    yaw_error_deg,
)
from cell.parts.spawn import spawn_part

__all__ = [
    "CLASSES",
    "FaceMeta",
    "PART_IDS",
    "PartMeta",
    "face_down_from_orientation",
    "face_tilt_deg",
    "face_up_from_orientation",
    "face_yaw",
    "load_part_meta",
    "orientation_with_face_down",
    "orientation_with_face_up",
    "part_ids",
    "parts_dir",
    "resting_orientation",
    "spawn_part",
    "yaw_error_deg",
]

_PARTS_DIR = Path(__file__).resolve().parent.parent.parent / "urdf" / "parts"


def parts_dir() -> Path:
    """The committed part library, ``urdf/parts``."""
    return _PARTS_DIR


def part_ids(part_class: str | None = None) -> list[str]:
    """Part ids in catalogue order, optionally of one class ("WP1", "WP2", "WP3")."""
    if part_class is None or part_class == "all":
        return list(PART_IDS)
    if part_class not in CLASSES:
        raise PartError("unknown part class", value=part_class, choices=(*CLASSES, "all"))
    return [i for i in PART_IDS if i.startswith(part_class + ".")]


@functools.lru_cache(maxsize=64)
def _load_cached(part_id: str, folder: str) -> PartMeta:
    return read_part_meta(Path(folder) / part_id / "meta.json")


def load_part_meta(part_id: str, folder: str | Path | None = None) -> PartMeta:
    """Ground truth of one part from ``<folder>/<part_id>/meta.json`` (default ``urdf/parts``).

    Raises:
        PartError: Unknown id (the message lists the valid ids) or a missing/malformed file.
    """
    if part_id not in PART_IDS:
        raise PartError("unknown part id", value=part_id, choices=PART_IDS)
    root = Path(folder) if folder is not None else parts_dir()
    return _load_cached(part_id, str(root.resolve()))


def resting_orientation(meta: PartMeta, face_down: int, yaw_rad: float):
    """Alias of :func:`orientation_with_face_down`: the part rests on ``face_down``."""
    return orientation_with_face_down(meta, face_down, yaw_rad)
