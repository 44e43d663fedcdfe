"""kinematics.cartesian on the real Panda: straight tool paths, within the joint limits.

Every sample's tool point is checked by forward kinematics against the straight segment, every
sample against the joint limits, and IK failures and branch jumps must come back as typed errors
with the path fraction where they happened.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinematics.cartesian import cartesian_segment, track_cartesian_path
from kinematics.exceptions import CartesianPathError, TrajectoryError
from kinematics.ik import make_ik
from kinematics.model import RobotModel
from kinematics.rotations import exp3, rotation_distance, slerp_matrix
from kinematics.trajectory import JointLimits, check_limits


@pytest.fixture(scope="module")
def panda():
    model = RobotModel.load("panda")
    return model, make_ik(model, "qp"), JointLimits.from_model(model)


def moved(T: np.ndarray, dp, rotvec=(0.0, 0.0, 0.0)) -> np.ndarray:
    """``T`` translated by ``dp`` [m] (world axes) and turned by ``rotvec`` [rad] (world axes)."""
    goal = T.copy()
    goal[:3, 3] += dp
    goal[:3, :3] = exp3(rotvec) @ T[:3, :3]
    return goal


def assert_straight(model, trajectory, T_start, T_goal, tolerance=1e-3):
    """Every sample's tool point within ``tolerance`` [m] of the segment, and its orientation on
    the slerp geodesic (within 2e-3 rad of the slerp at its own angle along it)."""
    p0, p1 = T_start[:3, 3], T_goal[:3, 3]
    R0, R1 = T_start[:3, :3], T_goal[:3, :3]
    d = p1 - p0
    length_sq = float(d @ d)
    total_angle = rotation_distance(R0, R1)
    worst = 0.0
    for q in trajectory.q:
        T = model.fk(q)
        s = float(np.clip((T[:3, 3] - p0) @ d / length_sq, 0.0, 1.0)) if length_sq > 0 else 0.0
        worst = max(worst, float(np.linalg.norm(p0 + s * d - T[:3, 3])))
        if total_angle > 1e-3:
            s_rot = min(rotation_distance(R0, T[:3, :3]) / total_angle, 1.0)
            assert rotation_distance(T[:3, :3], slerp_matrix(R0, R1, s_rot)) < 2e-3
            if length_sq > 1e-4 and total_angle > 0.05:  # position and orientation in step
                assert abs(s - s_rot) < 0.02
        else:
            assert rotation_distance(T[:3, :3], R0) < 2e-3
    assert worst <= tolerance, f"tool left the line by {worst * 1e3:.3f} mm"
    return worst


def assert_reaches(model, trajectory, q_start, T_goal):
    np.testing.assert_allclose(trajectory.q[0], q_start, atol=1e-12)
    T_end = model.fk(trajectory.q[-1])
    assert np.linalg.norm(T_end[:3, 3] - T_goal[:3, 3]) < 1e-4
    assert rotation_distance(T_end[:3, :3], T_goal[:3, :3]) < 1e-4
    for rate in (trajectory.qd, trajectory.qdd):
        np.testing.assert_allclose(rate[[0, -1]], 0.0, atol=1e-9)  # rest to rest


def test_straight_approach_down_is_straight_and_within_limits(panda):
    model, ik, limits = panda
    q_start = np.array(model.q_home)
    T_start = model.fk(q_start)
    T_goal = moved(T_start, [0.08, -0.05, -0.2])
    trajectory = cartesian_segment(model, ik, T_start, T_goal, q_start, limits)
    assert check_limits(trajectory, limits) == []
    assert_reaches(model, trajectory, q_start, T_goal)
    assert assert_straight(model, trajectory, T_start, T_goal) < 2e-4
    assert trajectory.duration > 0.2
    np.testing.assert_allclose(np.diff(trajectory.t)[:-1], 1 / 240, atol=1e-12)


def test_straight_path_with_rotation(panda):
    model, ik, limits = panda
    q_start = np.array(model.q_home)
    T_start = model.fk(q_start)
    T_goal = moved(T_start, [0.0, 0.1, -0.1], rotvec=[0.0, 0.0, 0.6])
    trajectory = cartesian_segment(model, ik, T_start, T_goal, q_start, limits)
    assert check_limits(trajectory, limits) == []
    assert_reaches(model, trajectory, q_start, T_goal)
    assert_straight(model, trajectory, T_start, T_goal)


def test_pure_rotation_keeps_the_tool_point_still(panda):
    model, ik, limits = panda
    q_start = np.array(model.q_home)
    T_start = model.fk(q_start)
    T_goal = moved(T_start, [0.0, 0.0, 0.0], rotvec=[0.0, 0.0, -0.8])
    trajectory = cartesian_segment(model, ik, T_start, T_goal, q_start, limits)
    assert check_limits(trajectory, limits) == []
    assert_reaches(model, trajectory, q_start, T_goal)
    drift = max(np.linalg.norm(model.fk(q)[:3, 3] - T_start[:3, 3]) for q in trajectory.q)
    assert drift < 1e-3


@settings(max_examples=8, deadline=None)
@given(
    st.tuples(*[st.floats(-0.12, 0.12)] * 3),
    st.tuples(*[st.floats(-0.3, 0.3)] * 3),
    st.integers(0, 2**31 - 1),
)
def test_random_segments_are_straight_within_limits_or_fail_typed(panda, dp, rotvec, seed):
    model, ik, limits = panda
    rng = np.random.default_rng(seed)
    q_start = np.array(model.q_home) + rng.uniform(-0.3, 0.3, model.nq)
    q_start = np.clip(q_start, model.q_min + 0.05, model.q_max - 0.05)
    T_start = model.fk(q_start)
    T_goal = moved(T_start, dp, rotvec)
    try:
        trajectory = cartesian_segment(model, ik, T_start, T_goal, q_start, limits)
    except CartesianPathError as error:
        assert 0.0 < error.fraction <= 1.0 and error.reason in ("ik", "jump")
        assert model.within_limits(error.q_last, tol=1e-9)
        return
    assert check_limits(trajectory, limits) == []
    assert_reaches(model, trajectory, q_start, T_goal)
    assert_straight(model, trajectory, T_start, T_goal)


def test_same_pose_is_a_motionless_trajectory(panda):
    model, ik, limits = panda
    q_start = np.array(model.q_home)
    T_start = model.fk(q_start)
    trajectory = cartesian_segment(model, ik, T_start, T_start, q_start, limits)
    assert trajectory.duration == 0.0
    np.testing.assert_array_equal(trajectory.q[-1], q_start)


def test_unreachable_goal_reports_the_fraction(panda):
    model, ik, limits = panda
    q_start = np.array(model.q_home)
    T_start = model.fk(q_start)
    T_goal = moved(T_start, [1.5, 0.0, 0.0])  # far beyond the Panda's ~0.85 m reach
    with pytest.raises(CartesianPathError, match="path fraction") as info:
        cartesian_segment(model, ik, T_start, T_goal, q_start, limits)
    error = info.value
    assert error.reason == "ik" and 0.0 < error.fraction < 1.0
    # The last good configuration tracked the line up to just before the failure.
    T_last = model.fk(error.q_last)
    p_expected = T_start[:3, 3] + (error.fraction - 1 / 300) * np.array([1.5, 0.0, 0.0])
    assert np.linalg.norm(T_last[:3, 3] - p_expected) < 1e-4


def test_branch_jumps_are_detected(panda):
    model, ik, limits = panda
    q_start = np.array(model.q_home)
    T_start = model.fk(q_start)
    T_goal = moved(T_start, [0.0, 0.0, -0.1])
    with pytest.raises(CartesianPathError) as info:
        track_cartesian_path(model, ik, T_start, T_goal, q_start, max_joint_step=1e-4)
    assert info.value.reason == "jump"
    assert info.value.fraction == pytest.approx(1 / 20)
    np.testing.assert_array_equal(info.value.q_last, q_start)


def _bad_cases():
    """(name of the bad argument, how to spoil the good arguments)."""
    return [
        ("q_start", lambda kw: kw.update(q_start=kw["q_start"] + 0.05)),  # not at T_world_start
        ("q_start", lambda kw: kw.update(q_start=[0.0] * 6)),
        ("q_start", lambda kw: kw.update(q_start=[np.nan] * 7)),
        ("T_world_goal", lambda kw: kw.update(T_world_goal=np.full((4, 4), np.nan))),
        ("T_world_goal", lambda kw: kw.update(T_world_goal=np.eye(3))),
        ("T_world_start", lambda kw: kw.update(T_world_start=2 * np.eye(4))),
        ("max_step", lambda kw: kw.update(max_step=0.0)),
        ("max_angle_step", lambda kw: kw.update(max_angle_step=-1.0)),
        ("limits", lambda kw: kw.update(limits={"v_max": 1.0})),
        ("limits", lambda kw: kw.update(limits=JointLimits([0.0], [1.0], [1.0], [1.0], [1.0]))),
    ]


@pytest.mark.parametrize(("field", "spoil"), _bad_cases())
def test_bad_arguments_raise_trajectory_error(panda, field, spoil):
    model, ik, limits = panda
    q_start = np.array(model.q_home)
    T_start = model.fk(q_start)
    kwargs = {
        "T_world_start": T_start,
        "T_world_goal": moved(T_start, [0.0, 0.0, -0.05]),
        "q_start": q_start,
        "limits": limits,
    }
    spoil(kwargs)
    with pytest.raises(TrajectoryError) as info:
        cartesian_segment(model, ik, **kwargs)
    assert info.value.field == field
    assert not isinstance(info.value, CartesianPathError)
