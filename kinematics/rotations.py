"""Rotations and rigid transforms: the one place the project's angle conventions live.

Every other module (arm configs, grasp geometry, the PyBullet bridge in :mod:`cell`) converts
orientations through these functions, so the convention is stated and tested exactly once.

Convention (roll/pitch/yaw):
    ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``

    i.e. rotate about the fixed world x axis by roll, then about the fixed world y axis by pitch,
    then about the fixed world z axis by yaw (extrinsic x-y-z, the URDF ``rpy`` convention and
    ``scipy.spatial.transform.Rotation.from_euler("xyz", [roll, pitch, yaw])``).
    :func:`matrix_to_rpy` returns ``pitch`` in ``[-pi/2, pi/2]`` and ``roll``, ``yaw`` in
    ``(-pi, pi]``; at gimbal lock (``|pitch| = pi/2``) only ``yaw - roll`` (or ``yaw + roll``) is
    defined, so it returns ``roll = 0``.

Quaternions are ``(x, y, z, w)``, PyBullet's order, with ``w >= 0`` on output.

Transforms are 4x4 homogeneous matrices named ``T_a_b`` (pose of frame ``b`` in frame ``a``), so
``T_a_c = T_a_b @ T_b_c``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kinematics.exceptions import RotationError

__all__ = [
    "box_rotations",
    "exp3",
    "invert_T",
    "log3",
    "make_T",
    "matrix_to_quat_xyzw",
    "matrix_to_rpy",
    "quat_xyzw_to_matrix",
    "rotation_distance",
    "rpy_to_matrix",
    "slerp_matrix",
]

# Below this value of cos(pitch) the roll and yaw are no longer separable to double precision.
_GIMBAL_EPS = 1e-12
# How far from orthonormal (max |R^T R - I| entry, |det R - 1|) an input rotation may be.
_ORTHO_TOL = 1e-6


def _as_vector(value: ArrayLike, size: int, name: str) -> NDArray[np.float64]:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as error:
        raise RotationError(f"{name} must be {size} numbers", value=value) from error
    if array.shape != (size,):
        raise RotationError(f"{name} must have shape ({size},), not {array.shape}", value=value)
    if not np.all(np.isfinite(array)):
        raise RotationError(f"{name} must be finite", value=array.tolist())
    return array


def _as_rotation(value: ArrayLike, name: str = "R") -> NDArray[np.float64]:
    try:
        R = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as error:
        raise RotationError(f"{name} must be a 3x3 rotation matrix", value=value) from error
    if R.shape != (3, 3):
        raise RotationError(f"{name} must have shape (3, 3), not {R.shape}")
    if not np.all(np.isfinite(R)):
        raise RotationError(f"{name} must be finite", value=R.tolist())
    ortho_error = np.max(np.abs(R.T @ R - np.eye(3)))
    if ortho_error > _ORTHO_TOL or abs(np.linalg.det(R) - 1.0) > _ORTHO_TOL:
        raise RotationError(
            f"{name} is not a rotation matrix (max |R^T R - I| = {ortho_error:.3g}, "
            f"det = {np.linalg.det(R):.6g}; need orthonormal with det +1)"
        )
    return R


def _as_transform(value: ArrayLike, name: str = "T") -> NDArray[np.float64]:
    try:
        T = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as error:
        raise RotationError(f"{name} must be a 4x4 homogeneous transform", value=value) from error
    if T.shape != (4, 4):
        raise RotationError(f"{name} must have shape (4, 4), not {T.shape}")
    if not np.all(np.isfinite(T)):
        raise RotationError(f"{name} must be finite", value=T.tolist())
    if np.max(np.abs(T[3] - [0.0, 0.0, 0.0, 1.0])) > _ORTHO_TOL:
        raise RotationError(f"{name} last row must be [0, 0, 0, 1]", value=T[3].tolist())
    _as_rotation(T[:3, :3], f"{name}[:3, :3]")
    return T


def rpy_to_matrix(rpy: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix of roll/pitch/yaw angles.

    .. math:: R = R_z(\\text{yaw})\\, R_y(\\text{pitch})\\, R_x(\\text{roll})

    Args:
        rpy: ``(roll, pitch, yaw)`` [rad].

    Returns:
        The 3x3 rotation matrix.

    Raises:
        RotationError: ``rpy`` is not three finite numbers.
    """
    roll, pitch, yaw = _as_vector(rpy, 3, "rpy")
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def matrix_to_rpy(R: ArrayLike) -> NDArray[np.float64]:
    """Roll/pitch/yaw angles of a rotation matrix, the inverse of :func:`rpy_to_matrix`.

    With ``R = Rz(y) Ry(p) Rx(r)``: ``R[2,0] = -sin p``, ``R[2,1] = cos p sin r``,
    ``R[2,2] = cos p cos r``, ``R[1,0] = sin y cos p``, ``R[0,0] = cos y cos p``. Pitch is taken
    with ``atan2`` against ``hypot(R[0,0], R[1,0]) = |cos p|`` (accurate near ``+-pi/2``, unlike
    ``asin``). At gimbal lock, roll is set to 0 and yaw absorbs the whole rotation about z:
    ``yaw = atan2(-R[0,1], R[1,1])``.

    Args:
        R: 3x3 rotation matrix.

    Returns:
        ``(roll, pitch, yaw)`` [rad], pitch in ``[-pi/2, pi/2]``, roll and yaw in ``(-pi, pi]``.

    Raises:
        RotationError: ``R`` is not a finite orthonormal 3x3 matrix with determinant +1.
    """
    R = _as_rotation(R)
    cos_pitch = math.hypot(R[0, 0], R[1, 0])
    pitch = math.atan2(-R[2, 0], cos_pitch)
    if cos_pitch > _GIMBAL_EPS:
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
    else:
        roll = 0.0
        yaw = math.atan2(-R[0, 1], R[1, 1])
    return np.array([roll, pitch, yaw])


def make_T(R: ArrayLike, p: ArrayLike) -> NDArray[np.float64]:
    """Homogeneous transform from a rotation and a translation.

    Args:
        R: 3x3 rotation matrix ``R_a_b``.
        p: Translation ``p_a_b`` [m], shape (3,).

    Returns:
        ``T_a_b = [[R, p], [0, 1]]``, shape (4, 4).

    Raises:
        RotationError: ``R`` is not a rotation matrix or ``p`` is not three finite numbers.
    """
    T = np.eye(4)
    T[:3, :3] = _as_rotation(R)
    T[:3, 3] = _as_vector(p, 3, "p")
    return T


def invert_T(T: ArrayLike) -> NDArray[np.float64]:
    """Inverse of a rigid transform, ``T_b_a`` from ``T_a_b``, without a general matrix inverse.

    .. math:: T^{-1} = \\begin{bmatrix} R^T & -R^T p \\\\ 0 & 1 \\end{bmatrix}

    Raises:
        RotationError: ``T`` is not a finite rigid 4x4 transform.
    """
    T = _as_transform(T)
    R = T[:3, :3]
    T_inv = np.eye(4)
    T_inv[:3, :3] = R.T
    T_inv[:3, 3] = -R.T @ T[:3, 3]
    return T_inv


def matrix_to_quat_xyzw(R: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternion ``(x, y, z, w)`` of a rotation matrix, with ``w >= 0``.

    Uses Shepperd's method (pivot on the largest of ``w^2, x^2, y^2, z^2``), which is accurate for
    every rotation, including half turns.

    Raises:
        RotationError: ``R`` is not a rotation matrix.
    """
    R = _as_rotation(R)
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    candidates = (trace, R[0, 0], R[1, 1], R[2, 2])
    pivot = int(np.argmax(candidates))
    if pivot == 0:
        s = 2.0 * math.sqrt(max(1.0 + trace, 0.0))
        quat = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, s / 4]
    elif pivot == 1:
        s = 2.0 * math.sqrt(max(1.0 + R[0, 0] - R[1, 1] - R[2, 2], 0.0))
        quat = [s / 4, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif pivot == 2:
        s = 2.0 * math.sqrt(max(1.0 - R[0, 0] + R[1, 1] - R[2, 2], 0.0))
        quat = [(R[0, 1] + R[1, 0]) / s, s / 4, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(max(1.0 - R[0, 0] - R[1, 1] + R[2, 2], 0.0))
        quat = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, s / 4, (R[1, 0] - R[0, 1]) / s]
    quat = np.array(quat)
    quat /= np.linalg.norm(quat)
    return -quat if quat[3] < 0 else quat


def quat_xyzw_to_matrix(quat_xyzw: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix of a quaternion ``(x, y, z, w)`` (PyBullet's order).

    The quaternion is normalised first, so PyBullet's single-precision quaternions are accepted.

    Raises:
        RotationError: not four finite numbers, or a norm far from 1 (below 0.5 or above 2), which
            means a wrong argument rather than rounding.
    """
    quat = _as_vector(quat_xyzw, 4, "quat_xyzw")
    norm = float(np.linalg.norm(quat))
    if not 0.5 < norm < 2.0:
        raise RotationError(
            f"quat_xyzw must be a unit quaternion (x, y, z, w); its norm is {norm:.6g}",
            value=quat.tolist(),
        )
    x, y, z, w = quat / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def exp3(rotvec: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix of a rotation vector ``theta * axis`` (Rodrigues' formula).

    .. math:: R = I + \\frac{\\sin\\theta}{\\theta} [w]_\\times
        + \\frac{1 - \\cos\\theta}{\\theta^2} [w]_\\times^2

    with Taylor expansions of the coefficients below ``theta = 1e-4`` rad.

    Args:
        rotvec: Rotation vector [rad], shape (3,).
    """
    w = _as_vector(rotvec, 3, "rotvec")
    theta_sq = float(w @ w)
    theta = math.sqrt(theta_sq)
    W = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if theta < 1e-4:
        a = 1.0 - theta_sq / 6.0
        b = 0.5 - theta_sq / 24.0
    else:
        a = math.sin(theta) / theta
        b = (1.0 - math.cos(theta)) / theta_sq
    return np.eye(3) + a * W + b * (W @ W)


def log3(R: ArrayLike) -> NDArray[np.float64]:
    """Rotation vector ``theta * axis`` of a rotation matrix, ``theta`` in ``[0, pi]``.

    Computed through the quaternion ``(v, w)``, ``w >= 0``: ``theta = 2 atan2(|v|, w)``, which is
    accurate near both 0 and pi (where ``arccos((tr R - 1) / 2)`` loses precision). At exactly
    ``theta = pi`` the sign of the axis is arbitrary.

    Raises:
        RotationError: ``R`` is not a rotation matrix.
    """
    x, y, z, w = matrix_to_quat_xyzw(R)
    v = np.array([x, y, z])
    sin_half = float(np.linalg.norm(v))
    if sin_half < 1e-12:
        return 2.0 * v  # theta ~ 2 |v| and axis ~ v / |v|
    theta = 2.0 * math.atan2(sin_half, w)
    return v * (theta / sin_half)


def rotation_distance(R_a: ArrayLike, R_b: ArrayLike) -> float:
    """Angle [rad] of the relative rotation ``R_a^T R_b``, in ``[0, pi]``.

    Symmetric, zero only for equal rotations, and a metric on SO(3) (the geodesic distance).

    Raises:
        RotationError: either argument is not a rotation matrix.
    """
    R_rel = _as_rotation(R_a, "R_a").T @ _as_rotation(R_b, "R_b")
    # |vee(R - R^T)| = 2 sin(theta), tr(R) - 1 = 2 cos(theta): atan2 is accurate at 0 and pi.
    sin_2 = math.hypot(
        R_rel[2, 1] - R_rel[1, 2], R_rel[0, 2] - R_rel[2, 0], R_rel[1, 0] - R_rel[0, 1]
    )
    cos_2 = R_rel[0, 0] + R_rel[1, 1] + R_rel[2, 2] - 1.0
    return math.atan2(sin_2, cos_2)


def slerp_matrix(R_start: ArrayLike, R_goal: ArrayLike, s: float) -> NDArray[np.float64]:
    """Spherical linear interpolation between rotations: ``R_start exp(s log(R_start^T R_goal))``.

    Constant angular velocity about a fixed axis along the shortest rotation; ``s = 0`` gives
    ``R_start``, ``s = 1`` gives ``R_goal``.

    Args:
        R_start: Rotation at ``s = 0``.
        R_goal: Rotation at ``s = 1``.
        s: Path parameter, any finite number (values outside [0, 1] extrapolate).

    Raises:
        RotationError: a bad rotation or a non-finite ``s``.
    """
    if not math.isfinite(s):
        raise RotationError("slerp parameter s must be finite", value=s)
    R_start = _as_rotation(R_start, "R_start")
    return R_start @ exp3(s * log3(R_start.T @ _as_rotation(R_goal, "R_goal")))


def box_rotations() -> list[NDArray[np.float64]]:
    """The 24 proper rotations mapping an axis-aligned box frame onto itself, identity first.

    They are the signed permutation matrices of determinant +1 (the rotation group of the cube).
    Ordered by which box axis ends up on world +z (+z, -z, +x, -x, +y, -y), then by a yaw of 0,
    90, 180, 270 degrees about world z: ``R = Rz(k * pi / 2) @ R_up``. Hypothesis indices of
    the rotation learners are positions in this list, so the order is part of the contract.

    Returns:
        A new list of (3, 3) float arrays with entries in {-1, 0, 1}.
    """
    ups = (
        ((1, 0, 0), (0, 1, 0), (0, 0, 1)),  # +z up
        ((1, 0, 0), (0, -1, 0), (0, 0, -1)),  # half turn about x: -z up
        ((0, 0, -1), (0, 1, 0), (1, 0, 0)),  # +x up
        ((0, 0, 1), (0, 1, 0), (-1, 0, 0)),  # -x up
        ((1, 0, 0), (0, 0, -1), (0, 1, 0)),  # +y up
        ((1, 0, 0), (0, 0, 1), (0, -1, 0)),  # -y up
    )
    quarter_turns = (
        ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
        ((0, -1, 0), (1, 0, 0), (0, 0, 1)),
        ((-1, 0, 0), (0, -1, 0), (0, 0, 1)),
        ((0, 1, 0), (-1, 0, 0), (0, 0, 1)),
    )
    return [
        np.array(Rz, dtype=float) @ np.array(R_up, dtype=float)
        for R_up in ups
        for Rz in quarter_turns
    ]
