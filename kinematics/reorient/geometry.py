"""Box geometry of the reorientation planner: faces, resting faces, tilts, symmetries, tool poses.

Where it sits: pure functions of a part box's pose and size, used by the leg search
(:mod:`kinematics.reorient.leg`) and the regrasp (:mod:`kinematics.reorient.regrasp`). A face is
named by its outward normal in the part frame (``"+x"`` ... ``"-z"``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from kinematics.rotations import box_rotations, make_T

__all__ = [
    "BOX_SYMMETRIES",
    "DOWN_COS",
    "FACES",
    "axis_angle",
    "down_face",
    "face_tool_pose",
    "low_side_grasp",
    "roll_T",
    "rot_z",
    "tilts",
    "translate",
]

# Faces of a box in its own frame: name -> (axis, sign of the outward normal).
FACES: dict[str, tuple[int, int]] = {
    "+x": (0, 1),
    "-x": (0, -1),
    "+y": (1, 1),
    "-y": (1, -1),
    "+z": (2, 1),
    "-z": (2, -1),
}
DOWN_COS = math.cos(math.radians(10.0))  # a face rests on a support within 10° of straight down


def translate(T: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``T`` moved by ``d`` [m] in the world frame."""
    out = T.copy()
    out[:3, 3] = T[:3, 3] + d
    return out


def roll_T(angle: float) -> np.ndarray:
    """4x4 rotation about the tool's own z axis by ``angle`` [rad]."""
    T = np.eye(4)
    T[:3, :3] = rot_z(angle)
    return T


def rot_z(angle: float) -> np.ndarray:
    """3x3 rotation about z by ``angle`` [rad]."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def axis_angle(axis: Sequence[float], angle: float) -> np.ndarray:
    """3x3 rotation by ``angle`` [rad] about ``axis`` (Rodrigues)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def tilts(R_world_part: np.ndarray) -> dict[str, np.ndarray]:
    """World rotations of 90° about the part's horizontal axes: a regrasp's first steps.

    Tilting about a horizontal box axis keeps a face down, so the intermediate pose rests.
    """
    out = {}
    names = "xyz"
    for axis in range(3):
        direction = R_world_part[:, axis]
        if abs(direction[2]) < 0.1:
            for sign, label in ((1.0, "+"), (-1.0, "-")):
                out[f"tilt {label}90 about part {names[axis]}"] = axis_angle(
                    direction, sign * math.pi / 2
                )
    return out


# The 24 rotations that map the axes of a box onto its axes (one group for the whole project).
BOX_SYMMETRIES = box_rotations()


def down_face(R_world_part: np.ndarray) -> str | None:
    """The face whose outward normal points down (within 10°), or ``None``."""
    for face, (axis, sign) in FACES.items():
        if sign * R_world_part[2, axis] < -DOWN_COS:
            return face
    return None


def low_side_grasp(
    T_world_part: np.ndarray, face: str, extents: np.ndarray, min_height: float
) -> bool:
    """Whether ``face`` is a side face (normal more than 45° from vertical) whose centre is
    below ``min_height`` [m] above the table top (world z = 0)."""
    axis, sign = FACES[face]
    normal_z = sign * T_world_part[2, axis]
    centre_z = T_world_part[2, 3] + normal_z * extents[axis] / 2.0
    return abs(normal_z) < math.sqrt(0.5) and centre_z < min_height


def face_tool_pose(face: str, roll: float, extents: np.ndarray, inset: float) -> np.ndarray:
    """``T_part_tool`` of a tool on ``face``: tool z = -normal, tool x along the next part axis
    turned by ``roll`` [rad], the tool point ``inset`` [m] inside the face (negative: short of
    it)."""
    axis, sign = FACES[face]
    n = np.zeros(3)
    n[axis] = sign
    z = -n
    x = np.zeros(3)
    x[(axis + 1) % 3] = 1.0
    y = np.cross(z, x)
    R = np.column_stack([x, y, z]) @ rot_z(roll)
    p = n * extents[axis] / 2.0 + z * inset
    return make_T(R, p)
