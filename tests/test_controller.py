"""The joint controller: Ruckig trajectories tracked by PyBullet's motors, a blocked motion
aborts with TrackingError, and every commanded sample is checked against the limits."""

import numpy as np
import pytest
from _cell_fixtures import T_down, panda_cell

from cell.controller import JointController
from cell.exceptions import CellError, LimitViolationError, TrackingError
from kinematics.ik.base import IKOptions
from kinematics.trajectory import JointLimits, Trajectory, plan_segment


@pytest.fixture(scope="module")
def cell():
    config, arm, world, cup, model, ik = panda_cell(with_cup=False)
    controller = JointController(world, model.q_min, model.q_max)
    yield world, model, ik, controller, JointLimits.from_model(model)
    world.close()


def test_constructor_validation(cell):
    world, model, ik, controller, limits = cell
    with pytest.raises(CellError):
        JointController(world, model.q_min, model.q_max, max_tracking_error=0)
    with pytest.raises(CellError):
        JointController(world, model.q_min[:3], model.q_max[:3])
    with pytest.raises(CellError):
        JointController(world, model.q_min, model.q_max, settle_tolerance=0)


def test_tracks_a_ruckig_motion(cell):
    world, model, ik, controller, limits = cell
    q0 = world.joint_state().q
    q1 = np.clip(q0 + np.array([0.6, 0.3, -0.3, 0.4, 0.5, -0.4, 0.6]), model.q_min, model.q_max)
    trajectory = plan_segment(np.clip(q0, model.q_min, model.q_max), q1, limits)
    before = controller.commanded_samples
    result = controller.execute(trajectory)
    assert result.max_tracking_error < 0.03
    assert result.final_error < controller.settle_tolerance
    np.testing.assert_allclose(world.joint_state().q, q1, atol=0.01)
    assert controller.commanded_samples - before == len(trajectory)
    assert controller.limit_violations == 0
    assert result.duration >= trajectory.duration - 1e-9
    back = plan_segment(
        np.clip(world.joint_state().q, model.q_min, model.q_max), model.q_home, limits
    )
    controller.execute(back)


def test_blocked_motion_raises_tracking_error(cell):
    world, model, ik, controller, limits = cell
    # Drive the tool 10 cm into the table top.
    q0 = np.clip(world.joint_state().q, model.q_min, model.q_max)
    target = ik.solve(T_down(0.45, 0.1, -0.10), q0, IKOptions(time_budget=0.5))
    trajectory = plan_segment(q0, target.q, limits)
    with pytest.raises(TrackingError) as info:
        controller.execute(trajectory)
    assert info.value.error > controller.max_tracking_error
    assert any(body == world.table_id for body, _ in info.value.contacts)
    # The arm is held where it stopped, not driven on.
    q_stop = world.joint_state().q
    world.wait(0.3)
    assert np.max(np.abs(world.joint_state().q - q_stop)) < 0.05
    up = plan_segment(
        np.clip(world.joint_state().q, model.q_min, model.q_max), model.q_home, limits
    )
    controller.execute(up)


def test_out_of_limit_samples_are_counted(cell):
    world, model, ik, controller, limits = cell
    q = np.clip(world.joint_state().q, model.q_min, model.q_max)
    n = 5
    qs = np.repeat(q[None], n, axis=0)
    qs[2, 0] = model.q_max[0] + 0.01  # one sample past joint 1's limit
    t = np.arange(n) * world.dt
    bad = Trajectory(t, qs, np.zeros_like(qs), np.zeros_like(qs), np.zeros_like(qs))
    before, sent = controller.limit_violations, controller.commanded_samples
    # The limit check counts before anything moves, and the motion is not started.
    with pytest.raises(LimitViolationError):
        controller.execute(bad)
    assert controller.limit_violations == before + 1
    assert controller.commanded_samples == sent
    world.wait(0.5)
    home = plan_segment(
        np.clip(world.joint_state().q, model.q_min, model.q_max), model.q_home, limits
    )
    controller.execute(home)


@pytest.mark.parametrize("kind", ["velocity", "acceleration"])
def test_velocity_and_acceleration_beyond_the_limits_stop_the_motion(cell, kind):
    world, model, ik, _, limits = cell
    checked = JointController(world, model.q_min, model.q_max, limits=limits)
    q = np.clip(world.joint_state().q, model.q_min, model.q_max)
    n = 6
    qs = np.repeat(q[None], n, axis=0)
    qd, qdd = np.zeros_like(qs), np.zeros_like(qs)
    if kind == "velocity":
        qd[3, 1] = 1.5 * limits.v_max[1]
    else:
        qdd[3, 1] = -1.5 * limits.a_max[1]
    t = np.arange(n) * world.dt
    steps = world.steps
    with pytest.raises(LimitViolationError) as info:
        checked.execute(Trajectory(t, qs, qd, qdd, np.zeros_like(qs)))
    assert world.steps == steps  # nothing was sent
    assert checked.limit_violations == 1 and checked.violations_by_kind[kind] == 1
    assert [(v.kind, v.joint, v.index) for v in info.value.violations] == [(kind, 1, 3)]
    assert isinstance(info.value, CellError) and kind in str(info.value)
    # A planned motion passes the same checks.
    q1 = np.clip(q + 0.2, model.q_min, model.q_max)
    checked.execute(plan_segment(q, q1, limits))
    checked.execute(plan_segment(np.clip(world.joint_state().q, model.q_min, model.q_max), q,
                                 limits))  # fmt: skip
    assert checked.limit_violations == 1


def test_limits_of_another_arm_are_refused(cell):
    world, model, ik, _, limits = cell
    short = JointLimits(limits.q_min[:3], limits.q_max[:3], limits.v_max[:3], limits.a_max[:3],
                        limits.j_max[:3])  # fmt: skip
    with pytest.raises(CellError, match="joints"):
        JointController(world, model.q_min, model.q_max, limits=short)


def test_wrong_shapes_are_refused(cell):
    world, model, ik, controller, limits = cell
    t = np.arange(3) * world.dt
    q = np.zeros((3, 3))
    with pytest.raises(CellError, match="joints"):
        controller.execute(Trajectory(t, q, q, q, q))
    q = np.repeat(model.q_home[None], 3, axis=0)
    with pytest.raises(CellError, match="sampled"):
        controller.execute(Trajectory(t * 2, q, q * 0, q * 0, q * 0))


def test_a_blended_junction_goes_on_without_a_stop(cell):
    # Two trajectories that meet moving (kinematics.reorient.blend): the first is not settled
    # at its end, the second starts from that moving state, and the arm tracks both as one.
    world, model, ik, controller, limits = cell
    q0 = np.clip(world.joint_state().q, model.q_min, model.q_max)
    q_mid = np.clip(q0 + np.array([0.3, 0.2, 0.0, 0.2, 0.0, 0.0, 0.0]), model.q_min, model.q_max)
    q1 = np.clip(q_mid + np.array([0.3, 0.2, 0.0, 0.2, 0.0, 0.0, 0.0]), model.q_min, model.q_max)
    v = 0.5 * (q1 - q0)  # [rad/s] at the junction, well within the limits
    first = plan_segment(q0, q_mid, limits, v_goal=v)
    second = plan_segment(q_mid, q1, limits, v_start=v)
    steps0 = world.steps
    a = controller.execute(first)
    # No settling: exactly one step per sample after the first.
    assert world.steps - steps0 == len(first) - 1
    b = controller.execute(second)
    assert max(a.max_tracking_error, b.max_tracking_error) < 0.03
    np.testing.assert_allclose(world.joint_state().q, q1, atol=0.01)
    # A trajectory that ends at rest is settled as before.
    assert b.final_error < controller.settle_tolerance
    controller.execute(
        plan_segment(np.clip(world.joint_state().q, model.q_min, model.q_max), q0, limits)
    )
