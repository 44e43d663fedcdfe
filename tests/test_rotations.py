"""kinematics.rotations: the single roll/pitch/yaw convention, quaternions, SO(3) helpers.

The independent reference is scipy's Rotation: ``from_euler("xyz", rpy)`` (lower case =
extrinsic, fixed axes x then y then z) is ``Rz(yaw) Ry(pitch) Rx(roll)``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from kinematics.exceptions import KinematicsError, RotationError
from kinematics.rotations import (
    box_rotations,
    exp3,
    invert_T,
    log3,
    make_T,
    matrix_to_quat_xyzw,
    matrix_to_rpy,
    quat_xyzw_to_matrix,
    rotation_distance,
    rpy_to_matrix,
    slerp_matrix,
)

angle = st.floats(-math.pi, math.pi, allow_nan=False)
pitch_any = st.floats(-math.pi / 2, math.pi / 2, allow_nan=False)
# Pitches within 1e-16 .. 1e-2 rad of gimbal lock, either side of zero.
near_lock = st.builds(
    lambda sign, exponent: sign * (math.pi / 2 - 10.0**exponent),
    st.sampled_from([-1.0, 1.0]),
    st.floats(-16.0, -2.0),
)
pitch = st.one_of(pitch_any, near_lock, st.sampled_from([-math.pi / 2, math.pi / 2]))
rpys = st.tuples(angle, pitch, angle).map(np.array)
quats = st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 4).filter(
    lambda q: 0.6 < np.linalg.norm(q) < 1.9
)
rotvecs = st.tuples(*[st.floats(-3.0, 3.0, allow_nan=False)] * 3).map(np.array)
SETTINGS = settings(max_examples=150, deadline=None)


def Rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def Ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def Rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


# ---------------------------------------------------------------- the convention, once


@SETTINGS
@given(rpys)
def test_rpy_is_rz_ry_rx_and_scipy_extrinsic_xyz(rpy):
    roll, pitch_, yaw = rpy
    R = rpy_to_matrix(rpy)
    np.testing.assert_allclose(R, Rz(yaw) @ Ry(pitch_) @ Rx(roll), atol=1e-14)
    np.testing.assert_allclose(R, Rotation.from_euler("xyz", rpy).as_matrix(), atol=1e-14)


def test_rpy_worked_examples():
    # yaw = 90 deg turns world x into world y; pitch = 90 deg turns z into x; roll turns y into z.
    np.testing.assert_allclose(
        rpy_to_matrix([0, 0, math.pi / 2]) @ [1, 0, 0], [0, 1, 0], atol=1e-15
    )
    np.testing.assert_allclose(
        rpy_to_matrix([0, math.pi / 2, 0]) @ [0, 0, 1], [1, 0, 0], atol=1e-15
    )
    np.testing.assert_allclose(
        rpy_to_matrix([math.pi / 2, 0, 0]) @ [0, 1, 0], [0, 0, 1], atol=1e-15
    )
    # Order matters: roll is applied first (about the fixed x), yaw last.
    R = rpy_to_matrix([math.pi / 2, 0, math.pi / 2])
    np.testing.assert_allclose(R @ [0, 1, 0], [0, 0, 1], atol=1e-15)  # y -> z (roll), z stays
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-15)  # x -> x (roll) -> y (yaw)


@SETTINGS
@given(rpys)
def test_rpy_matrix_is_orthonormal(rpy):
    R = rpy_to_matrix(rpy)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)


@SETTINGS
@given(rpys)
def test_rpy_round_trip_including_gimbal_lock(rpy):
    R = rpy_to_matrix(rpy)
    back = matrix_to_rpy(R)
    # The matrix always comes back, even where the angles are not unique.
    np.testing.assert_allclose(rpy_to_matrix(back), R, atol=1e-10)
    assert -math.pi / 2 <= back[1] <= math.pi / 2
    assert -math.pi <= back[0] <= math.pi and -math.pi <= back[2] <= math.pi


@SETTINGS
@given(st.tuples(angle, st.floats(-1.5, 1.5), angle).map(np.array))
def test_rpy_angles_come_back_away_from_gimbal_lock(rpy):
    back = matrix_to_rpy(rpy_to_matrix(rpy))
    # Equal modulo 2 pi (pi and -pi are the same roll).
    np.testing.assert_allclose(np.angle(np.exp(1j * (back - rpy))), 0.0, atol=1e-9)


def test_gimbal_lock_sets_roll_to_zero():
    for p in (math.pi / 2, -math.pi / 2):
        R = rpy_to_matrix([0.4, p, -0.3])
        roll, pitch_, yaw = matrix_to_rpy(R)
        assert roll == 0.0 and pitch_ == pytest.approx(p, abs=1e-12)
        np.testing.assert_allclose(rpy_to_matrix([roll, pitch_, yaw]), R, atol=1e-12)


@SETTINGS
@given(rpys)
def test_matrix_to_rpy_agrees_with_scipy_where_unique(rpy):
    R = rpy_to_matrix(rpy)
    if abs(math.cos(rpy[1])) < 1e-6:
        return  # scipy and we pick different (equally valid) angles at gimbal lock
    ours = matrix_to_rpy(R)
    theirs = Rotation.from_matrix(R).as_euler("xyz")
    np.testing.assert_allclose(np.angle(np.exp(1j * (ours - theirs))), 0.0, atol=1e-8)


# ---------------------------------------------------------------- quaternions (x, y, z, w)


@SETTINGS
@given(quats)
def test_quaternion_to_matrix_matches_scipy_scalar_last(quat):
    expected = Rotation.from_quat(quat).as_matrix()  # scipy's default order is (x, y, z, w)
    np.testing.assert_allclose(quat_xyzw_to_matrix(quat), expected, atol=1e-12)


@SETTINGS
@given(rpys)
def test_quaternion_round_trip_and_sign(rpy):
    R = rpy_to_matrix(rpy)
    quat = matrix_to_quat_xyzw(R)
    assert quat[3] >= 0.0 and np.linalg.norm(quat) == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(quat_xyzw_to_matrix(quat), R, atol=1e-13)
    reference = Rotation.from_matrix(R).as_quat()
    assert min(np.abs(quat - reference).max(), np.abs(quat + reference).max()) < 1e-10


def test_quaternion_of_half_turns():
    for axis in np.eye(3):
        R = exp3(math.pi * axis)
        quat = matrix_to_quat_xyzw(R)
        np.testing.assert_allclose(np.abs(quat[:3]), axis, atol=1e-14)
        np.testing.assert_allclose(quat_xyzw_to_matrix(quat), R, atol=1e-14)


# ---------------------------------------------------------------- log / exp, distance, slerp


@SETTINGS
@given(rotvecs)
def test_exp3_matches_scipy_and_log3_inverts_it(w):
    R = exp3(w)
    np.testing.assert_allclose(R, Rotation.from_rotvec(w).as_matrix(), atol=1e-13)
    np.testing.assert_allclose(exp3(log3(R)), R, atol=1e-12)
    assert np.linalg.norm(log3(R)) <= math.pi + 1e-12


def test_log3_near_identity_and_near_half_turn():
    axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    for theta in (0.0, 1e-12, 1e-8, 1e-5, math.pi - 1e-7, math.pi - 1e-12):
        np.testing.assert_allclose(log3(exp3(theta * axis)), theta * axis, atol=1e-12)


@SETTINGS
@given(rpys, rpys, rpys)
def test_rotation_distance_is_the_geodesic_metric(a, b, c):
    Ra, Rb, Rc = (rpy_to_matrix(x) for x in (a, b, c))
    d_ab = rotation_distance(Ra, Rb)
    expected = (Rotation.from_matrix(Ra).inv() * Rotation.from_matrix(Rb)).magnitude()
    assert d_ab == pytest.approx(expected, abs=1e-9)
    assert d_ab == pytest.approx(rotation_distance(Rb, Ra), abs=1e-12)
    assert 0.0 <= d_ab <= math.pi + 1e-12
    assert rotation_distance(Ra, Ra) < 1e-7
    assert rotation_distance(Ra, Rc) <= d_ab + rotation_distance(Rb, Rc) + 1e-9


def test_rotation_distance_is_accurate_for_tiny_angles():
    # arccos((tr - 1) / 2) would give 0 or ~1.5e-8 noise here.
    assert rotation_distance(np.eye(3), exp3([1e-9, 0.0, 0.0])) == pytest.approx(1e-9, rel=1e-6)


@SETTINGS
@given(rpys, rpys, st.floats(0.0, 1.0))
def test_slerp_matches_scipy(a, b, s):
    R0, R1 = rpy_to_matrix(a), rpy_to_matrix(b)
    if rotation_distance(R0, R1) > math.pi - 1e-6:
        return  # the shortest arc is not unique at a half turn
    reference = Slerp([0.0, 1.0], Rotation.from_matrix([R0, R1]))([s]).as_matrix()[0]
    R = slerp_matrix(R0, R1, s)
    np.testing.assert_allclose(R, reference, atol=1e-9)
    total = rotation_distance(R0, R1)
    assert rotation_distance(R0, R) == pytest.approx(s * total, abs=1e-9)


# ---------------------------------------------------------------- transforms


@SETTINGS
@given(rpys, st.tuples(*[st.floats(-5, 5)] * 3).map(np.array))
def test_make_T_and_invert_T(rpy, p):
    R = rpy_to_matrix(rpy)
    T = make_T(R, p)
    np.testing.assert_array_equal(T[:3, :3], R)
    np.testing.assert_array_equal(T[:3, 3], p)
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    np.testing.assert_allclose(T @ invert_T(T), np.eye(4), atol=1e-12)
    np.testing.assert_allclose(invert_T(T), np.linalg.inv(T), atol=1e-12)


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: rpy_to_matrix([0.0, float("nan"), 0.0]), "finite"),
        (lambda: rpy_to_matrix([0.0, 1.0]), "shape"),
        (lambda: rpy_to_matrix("abc"), "3 numbers"),
        (lambda: matrix_to_rpy(np.ones((3, 3))), "not a rotation"),
        (lambda: matrix_to_rpy(np.diag([1.0, 1.0, -1.0])), "det"),
        (lambda: matrix_to_rpy(np.eye(4)), "shape"),
        (lambda: quat_xyzw_to_matrix([0.0, 0.0, 0.0, 0.0]), "unit quaternion"),
        (lambda: quat_xyzw_to_matrix([0.0, 0.0, 1.0]), "shape"),
        (lambda: make_T(np.eye(3), [0.0, np.inf, 0.0]), "finite"),
        (lambda: invert_T(np.ones((4, 4))), "last row"),
        (lambda: exp3([np.nan, 0.0, 0.0]), "finite"),
        (lambda: slerp_matrix(np.eye(3), np.eye(3), float("nan")), "finite"),
        (lambda: rotation_distance(np.eye(3), 2 * np.eye(3)), "R_b"),
    ],
)
def test_bad_inputs_raise_rotation_error(call, message):
    with pytest.raises(RotationError, match=message) as info:
        call()
    assert isinstance(info.value, KinematicsError) and isinstance(info.value, ValueError)


# ---------------------------------------------------------------------- the box rotation group


def test_box_rotations_are_the_24_proper_signed_permutations():
    rotations = box_rotations()
    assert len(rotations) == 24
    np.testing.assert_array_equal(rotations[0], np.eye(3))
    # Independent reference: every signed permutation matrix of determinant +1.
    reference = set()
    for perm in ((0, 1, 2), (1, 2, 0), (2, 0, 1), (0, 2, 1), (2, 1, 0), (1, 0, 2)):
        for signs in np.ndindex(2, 2, 2):
            M = np.zeros((3, 3))
            for row, col in enumerate(perm):
                M[row, col] = -1.0 if signs[row] else 1.0
            if np.linalg.det(M) > 0:
                reference.add(M.tobytes())
    assert {R.tobytes() for R in rotations} == reference
    for R in rotations:
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=0)
        assert np.linalg.det(R) == pytest.approx(1.0)


def test_box_rotations_form_a_group():
    keys = {R.tobytes() for R in box_rotations()}
    for A in box_rotations():
        assert A.T.tobytes() in keys  # inverse
        for B in box_rotations():
            assert (A @ B).tobytes() in keys  # closure


def test_box_rotations_order_up_axis_then_yaw():
    # Hypothesis indices are positions in this list: +z, -z, +x, -x, +y, -y up, 4 yaws each.
    z = np.array([0.0, 0.0, 1.0])
    ups = [(2, 1.0), (2, -1.0), (0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0)]
    for index, R in enumerate(box_rotations()):
        axis, sign = ups[index // 4]
        box_axis_up = R.T @ z  # the box axis that R maps onto world +z
        np.testing.assert_array_equal(box_axis_up, sign * np.eye(3)[axis])
        first = box_rotations()[4 * (index // 4)]
        yaw = math.atan2(*(R @ np.linalg.inv(first))[[1, 0], 0])
        assert yaw == pytest.approx(
            (index % 4) * math.pi / 2 - (2 * math.pi if index % 4 == 3 else 0)
        )


def test_box_rotations_are_fresh_arrays():
    box_rotations()[0][0, 0] = 5.0
    assert box_rotations()[0][0, 0] == 1.0
