"""Part orientations from faces and back: spawning poses and ground-truth scoring.

Where it sits: the cell spawns parts with :func:`orientation_with_face_down` (a stable rest) and
scores outcomes with :func:`face_up_from_orientation` and :func:`face_yaw` on simulator ground
truth. Perception and learning never call these; they only see camera images.

Yaw convention: with a face up (or down), ``yaw`` is the world-frame angle about +z of the face's
texture ``up_axis``, measured from world +x. Camera 2's image "up" is world +x, so the target face
at yaw 0 looks exactly like ``target.png``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cell.exceptions import PartError
from cell.parts.meta import PartMeta
from kinematics.rotations import matrix_to_quat_xyzw, quat_xyzw_to_matrix

__all__ = [
    "face_down_from_orientation",
    "face_tilt_deg",
    "face_up_from_orientation",
    "face_yaw",
    "orientation_with_face_down",
    "orientation_with_face_up",
    "yaw_error_deg",
]

_Z = np.array([0.0, 0.0, 1.0])


def _face(meta: PartMeta, face: int):
    if not (isinstance(face, int | np.integer) and 0 <= face < len(meta.faces)):
        raise PartError(
            f"{meta.part_id}: face index out of range", value=face, choices=range(len(meta.faces))
        )
    return meta.faces[int(face)]


def _R_world_part(meta: PartMeta, face: int, yaw: float, up: bool) -> NDArray[np.float64]:
    f = _face(meta, face)
    n, v = f.normal_array, f.up_array
    r = np.cross(v, n)
    a = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    z = _Z if up else -_Z
    # R maps (v, r, n) to (a, a x z, z); rotations preserve cross products, so r = v x n
    # lands on a x z.
    target = np.column_stack([a, np.cross(a, z), z])
    return target @ np.column_stack([v, r, n]).T


def orientation_with_face_up(meta: PartMeta, face_up: int, yaw_rad: float) -> NDArray[np.float64]:
    """Quaternion xyzw that turns face ``face_up`` to world +z, its texture up at ``yaw_rad``."""
    return matrix_to_quat_xyzw(_R_world_part(meta, face_up, yaw_rad, up=True))


def orientation_with_face_down(
    meta: PartMeta, face_down: int, yaw_rad: float
) -> NDArray[np.float64]:
    """Quaternion xyzw that turns face ``face_down`` to world -z (resting on it), texture up at
    ``yaw_rad``. Spawn the part with its centre of mass ``faces[face_down].distance_m`` above the
    support."""
    return matrix_to_quat_xyzw(_R_world_part(meta, face_down, yaw_rad, up=False))


def _world_normals(meta: PartMeta, quat_xyzw: ArrayLike) -> NDArray[np.float64]:
    return meta.normals() @ quat_xyzw_to_matrix(quat_xyzw).T


def face_up_from_orientation(meta: PartMeta, quat_xyzw: ArrayLike) -> int:
    """Scoring only: the face whose outward normal points closest to world +z.

    For a triangular prism lying on a side no face is horizontal on top (two sides tie at 60
    degrees); use :func:`face_tilt_deg` to require a level face.
    """
    return int(np.argmax(_world_normals(meta, quat_xyzw)[:, 2]))


def face_down_from_orientation(meta: PartMeta, quat_xyzw: ArrayLike) -> int:
    """Scoring only: the face whose outward normal points closest to world -z (resting face)."""
    return int(np.argmin(_world_normals(meta, quat_xyzw)[:, 2]))


def face_tilt_deg(meta: PartMeta, quat_xyzw: ArrayLike, face: int, up: bool = True) -> float:
    """Angle between face ``face``'s outward normal and world +z (``up``) or -z [deg]."""
    n = _world_normals(meta, quat_xyzw)[_face(meta, face).index]
    c = float(n[2]) if up else -float(n[2])
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def face_yaw(meta: PartMeta, quat_xyzw: ArrayLike, face: int) -> float:
    """Yaw [rad] of face ``face``'s texture up axis in the world xy plane, in (-pi, pi]."""
    a = quat_xyzw_to_matrix(quat_xyzw) @ _face(meta, face).up_array
    return math.atan2(float(a[1]), float(a[0]))


def yaw_error_deg(meta: PartMeta, face: int, yaw_a: float, yaw_b: float) -> float:
    """Smallest angle [deg] between two yaws of face ``face``, modulo its ``symmetry_deg``."""
    period = float(_face(meta, face).symmetry_deg)
    diff = math.degrees(yaw_a - yaw_b) % period
    return min(diff, period - diff)
