"""Ground-truth scoring of the cell's outcomes: used ONLY to score, never to decide.

Where it sits: after camera 2's verdict, :mod:`cell.run` asks :func:`score_placement` whether the
part *really* lies on the place station with its target face up at the target yaw (modulo the
face's symmetry), from the simulator's pose and the part's ``meta.json``. The result goes to
``summary.json`` (``true_successes``) next to the cell's own verdict (``self_judged_successes``);
nothing here flows back into perception, learning or planning.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from kinematics.rotations import quat_xyzw_to_matrix

__all__ = ["TrueOutcome", "rotation_kind", "score_placement"]

TILT_TOLERANCE_DEG = 15.0
YAW_TOLERANCE_DEG = 15.0
XY_TOLERANCE_M = 0.04


class TrueOutcome(NamedTuple):
    """Ground truth of one placement.

    Attributes:
        success: On the station, target face up within the tilt tolerance, at the target yaw.
        face_up: The face that is up.
        tilt_deg: Tilt of the target face from straight up [deg].
        yaw_error_deg: Yaw error of the target face, modulo its symmetry [deg].
        on_station: The part's centre is over the pedestal top.
    """

    success: bool
    face_up: int
    tilt_deg: float
    yaw_error_deg: float
    on_station: bool


def score_placement(world, body: int, meta, place_xy, place_top_z: float) -> TrueOutcome:
    """Score where ``body`` lies now against its target (simulator ground truth)."""
    from cell.parts import face_tilt_deg, face_up_from_orientation, face_yaw, yaw_error_deg

    xyz, quat = world.part_pose(body)
    face_up = face_up_from_orientation(meta, quat)
    tilt = face_tilt_deg(meta, quat, meta.target_face)
    yaw_err = yaw_error_deg(meta, meta.target_face, face_yaw(meta, quat, meta.target_face), 0.0)
    on_station = bool(
        math.hypot(xyz[0] - place_xy[0], xyz[1] - place_xy[1]) < XY_TOLERANCE_M
        and xyz[2] > place_top_z
    )
    success = bool(on_station and tilt < TILT_TOLERANCE_DEG and yaw_err < YAW_TOLERANCE_DEG)
    return TrueOutcome(success, int(face_up), float(tilt), float(yaw_err), on_station)


def rotation_kind(quat_before, quat_after) -> str:
    """The reorientation's size, rounded to "0", "90" or "180" degrees (ground truth).

    The angle is that of the part's rotation between the two orientations, ignoring the yaw
    about world z (a pure turn on the table is a "0" reorientation: no face changes).
    """
    R0 = quat_xyzw_to_matrix(quat_before)
    R1 = quat_xyzw_to_matrix(quat_after)
    # Which body axis points up before and after: the tilt between them is the face change.
    up0 = R0.T @ np.array([0.0, 0.0, 1.0])
    up1 = R1.T @ np.array([0.0, 0.0, 1.0])
    angle = math.degrees(math.acos(float(np.clip(up0 @ up1, -1.0, 1.0))))
    return min(("0", "90", "180"), key=lambda k: abs(float(k) - angle))
