"""The executor's own motions are Ruckig trajectories sampled against a collision checker: a
2-joint arm with a fake checker (a forbidden joint region), no simulator."""

from types import SimpleNamespace

import numpy as np
import pytest

from cell.cycle.checked import CheckedMotions
from kinematics.trajectory import JointLimits, check_limits


class RegionChecker:
    """Collides where joint 0 lies in [lo, hi]."""

    def __init__(self, lo, hi):
        self.lo, self.hi, self.calls = lo, hi, 0

    def in_collision(self, q):
        self.calls += 1
        return bool(self.lo <= q[0] <= self.hi)


LIMITS = JointLimits([-3.0, -3.0], [3.0, 3.0], [2.0, 2.0], [8.0, 8.0], [60.0, 60.0])


class LiftIK:
    """Tool height is joint 0: a lift of h is joint 0 + h."""

    def solve(self, T, q, options=None):
        return SimpleNamespace(q=np.array([T[2, 3], q[1]]), success=True)


def _model():
    def fk(q):
        T = np.eye(4)
        T[2, 3] = q[0]
        return T

    return SimpleNamespace(fk=fk)


def _checked(collision, ik=None):
    planner = SimpleNamespace(
        options=SimpleNamespace(collision_step=0.05, transfer_via_height=0.1, dt=1 / 240)
    )
    return CheckedMotions(_model(), LIMITS, planner, ik, collision, None)


def test_a_segment_through_an_obstacle_is_refused_and_a_clear_one_is_within_the_limits():
    checked = _checked(RegionChecker(0.4, 0.6))
    assert checked.checked_segment("x", np.zeros(2), np.array([1.0, 0.0])) is None
    motion = checked.checked_segment("x", np.zeros(2), np.array([0.3, 0.2]))
    assert motion is not None and motion.kind == "x" and motion.tool_action is None
    assert check_limits(motion.trajectory, LIMITS) == []
    np.testing.assert_allclose(motion.trajectory.q[-1], [0.3, 0.2])


def test_a_recovery_may_leave_a_collision_it_starts_in_but_not_enter_another():
    checked = _checked(RegionChecker(-0.1, 0.1))
    leave = checked.checked_segment("up", np.zeros(2), np.array([0.5, 0.0]), leaving=True)
    assert leave is not None
    assert checked.checked_segment("up", np.zeros(2), np.array([0.5, 0.0]), leaving=False) is None
    # Out and back in: refused even when leaving.
    from kinematics.trajectory import plan_chain

    back = plan_chain(np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.0]]), LIMITS)
    assert checked.first_collision(back, leaving=True) is not None


def test_the_lift_takes_the_lowest_clear_height():
    # The arm starts touching something that reaches 7 cm up: 6 cm ends inside it, 12 cm
    # leaves it.
    checked = _checked(RegionChecker(-0.01, 0.07), ik=LiftIK())
    lift = checked.straight_up(np.zeros(2))
    assert lift is not None and lift.kind == "lift"
    assert lift.trajectory.q[-1][0] == pytest.approx(0.12)
    assert _checked(RegionChecker(-0.01, 1.0), ik=LiftIK()).straight_up(np.zeros(2)) is None
    assert _checked(RegionChecker(-0.01, 0.07)).straight_up(np.zeros(2)) is None  # no IK


def test_without_a_checker_nothing_collides():
    checked = _checked(None)
    assert checked.checked_segment("x", np.zeros(2), np.array([1.0, 0.0])) is not None


def test_an_extra_box_is_checked_only_while_its_context_lasts():
    from cell.collision import ObstacleBox, PyBulletCollisionChecker
    from cell.layout import load_cell_config
    from kinematics.arm_config import load_arm_config
    from kinematics.model import RobotModel

    config = load_cell_config()
    arm = load_arm_config("panda")
    checker = PyBulletCollisionChecker.from_layout(config, arm)
    try:
        q = np.asarray(arm.q_home, float)
        assert not checker.in_collision(q)
        from kinematics.rotations import make_T, rpy_to_matrix

        T_base = make_T(rpy_to_matrix(config.arm.base_rpy), config.arm.base_xyz)
        xyz = RobotModel.from_config(arm.with_base_pose(T_base)).fk(q)[:3, 3]
        with checker.extra_box(ObstacleBox("part", tuple(xyz), (0.2, 0.2, 0.2))) as c:
            assert c is checker and checker.in_collision(q)
        assert not checker.in_collision(q)
        far = ObstacleBox("part", (2.0, 2.0, 0.5), (0.05, 0.05, 0.05))
        with checker.extra_box(far):
            assert not checker.in_collision(q)
        from cell.exceptions import CellError

        flat = ObstacleBox("flat", (0.0, 0.0, 0.0), (0.1, 0.1, 0.0))
        with pytest.raises(CellError, match="positive sides"), checker.extra_box(flat):
            pass
    finally:
        checker.close()
