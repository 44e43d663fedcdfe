"""Tests of the planner with Panda's parallel gripper (``PlannerOptions(tool="gripper")``).

The model's tool point is ``panda_hand_tcp`` between the fingertips (the arm config as shipped);
the collision checker holds the real Panda URDF with its fingers open (0.04 m each) against the
layout's table, belt, pedestal and bin.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cell.collision import PyBulletCollisionChecker
from cell.layout import load_cell_config
from kinematics.arm_config import load_arm_config
from kinematics.exceptions import ConfigError, KinematicsError, NoFeasiblePlanError
from kinematics.grasps import ParallelGripperSpec, closing_axis, gripper_from_model
from kinematics.ik.qp import QPIK
from kinematics.model import RobotModel
from kinematics.reorient import (
    APPROACH,
    GRASP,
    LIFT,
    PLACE,
    RETREAT,
    RETURN,
    TRANSFER,
    PartBox,
    PlacementSite,
    PlannerOptions,
    ReorientationPlanner,
)
from kinematics.rotations import make_T, rotation_distance, rpy_to_matrix
from kinematics.trajectory import JointLimits, check_limits

BELT_TOP = 0.02  # [m] urdf/cell.toml conveyor.top_z
EXTENTS = np.array([0.04, 0.03, 0.035])
YAW = 0.3
# Panda's rubber fingertip ends 45.25 + 9.25 mm down each finger's frame (URDF collision box).
TIP_IN_FINGER = 0.0545  # [m]


class Setup:
    def __init__(self) -> None:
        self.cell = load_cell_config()
        self.arm = load_arm_config("panda")
        self.model = RobotModel(self.arm)
        self.limits = JointLimits.from_model(self.model)
        self.collision = PyBulletCollisionChecker.from_layout(self.cell, self.arm)
        self.site = PlacementSite(
            self.cell.place.xy, self.cell.place.top_z, self.cell.place.pedestal_size_xyz[:2]
        )
        self.planner = ReorientationPlanner(
            self.model,
            QPIK(self.model),
            self.limits,
            self.site,
            self.collision,
            PlannerOptions(tool="gripper"),
        )
        x, y = self.cell.input_xy
        self.R_pick = rpy_to_matrix([0, 0, YAW])
        self.box = PartBox(make_T(self.R_pick, [x, y, BELT_TOP + EXTENTS[2] / 2]), EXTENTS)

    def part_rotation(self, rpy) -> np.ndarray:
        return self.R_pick @ rpy_to_matrix(rpy) @ self.R_pick.T

    def yaw_variants(self, R: np.ndarray) -> list[np.ndarray]:
        """The same face up at four yaws on the station: the equivalent goals the cell gives."""
        return [rpy_to_matrix([0.0, 0.0, k * math.pi / 2]) @ R for k in range(4)]

    def fingertips_z(self, q: np.ndarray) -> float:
        """World height of the lower fingertip end (both fingers)."""
        lows = []
        for link in ("panda_leftfinger", "panda_rightfinger"):
            T = self.model.fk(q, link)
            lows.append(float((T[:3, 3] + TIP_IN_FINGER * T[:3, 2])[2]))
        return min(lows)


@pytest.fixture(scope="module")
def s():
    setup = Setup()
    yield setup
    setup.collision.close()


def check_gripper_plan(s: Setup, plan, q_start, box: PartBox) -> None:
    kinds = [m.kind for m in plan.motions]
    # The plan is the whole cycle: it ends back at home, where the next cycle starts.
    assert kinds == [APPROACH, GRASP, LIFT, TRANSFER, PLACE, RETREAT, RETURN]
    # Gripper: "attach" closes the fingers (Tool.grip), "detach" opens them (Tool.release).
    assert [m.tool_action for m in plan.motions] == [None, "attach", None, None, "detach"] + [
        None
    ] * 2
    np.testing.assert_allclose(plan.motions[-1].trajectory.q[-1], s.model.q_home, atol=1e-9)
    q = q_start
    for motion in plan.motions:
        trajectory = motion.trajectory
        np.testing.assert_allclose(trajectory.q[0], q, atol=1e-9)
        assert check_limits(trajectory, s.limits) == []  # every sample within the limits
        assert np.all(trajectory.q >= s.model.q_min - 1e-9)
        assert np.all(trajectory.q <= s.model.q_max + 1e-9)
        if motion.kind != RETURN:  # the return has a joint goal: home
            T = s.model.fk(trajectory.q[-1])
            assert np.linalg.norm(T[:3, 3] - motion.T_world_tool_goal[:3, 3]) < 1e-3
            assert rotation_distance(T[:3, :3], motion.T_world_tool_goal[:3, :3]) < 2e-3
        for qs in trajectory.q[::3]:
            # The open fingers (and the rest of the arm) keep clear of table, belt and pedestal.
            hits = s.collision.contacts(qs)
            assert hits == [], hits
            assert s.fingertips_z(qs) > 0.0  # never below the table top
        q = trajectory.q[-1]
    # Antipodal: the fingers close along a box axis, and that width fits the open hand.
    grasp = plan.grasp
    y_part = grasp.T_part_tool[:3, 1]
    axis = int(np.argmax(np.abs(y_part)))
    assert abs(abs(y_part[axis]) - 1.0) < 1e-9
    assert grasp.width == pytest.approx(box.extents_xyz[axis])
    opening = s.planner.gripper.opening
    assert opening == pytest.approx(0.08)  # URDF: panda_finger_joint1/2 upper 0.04 each
    assert grasp.width + 2 * s.planner.options.gripper_clearance <= opening
    # The TCP sits on the gripped faces' centre line, inside the part.
    p = grasp.T_part_tool[:3, 3]
    assert abs(p[axis]) < 1e-9
    assert np.all(np.abs(p) < box.extents_xyz / 2)
    # At the grasp the fingertips are above the belt, at the place above the pedestal top.
    grasp_q = plan.motions[1].trajectory.q[-1]
    place_q = plan.motions[4].trajectory.q[-1]
    assert s.fingertips_z(grasp_q) > BELT_TOP + 0.002
    T_tool_place = s.model.fk(place_q)
    if T_tool_place[2, 2] < -0.7:  # from above: the tips point at the pedestal
        assert s.fingertips_z(place_q) > s.site.top_z + 0.002
    # The closing axis is horizontal at both ends (no finger under the part).
    for q_end in (grasp_q, place_q):
        assert abs(s.model.fk(q_end)[2, 1]) < 0.5
    # The held part's box keeps clear of the table and the pedestal top along the transfer.
    clearance = s.planner.options.held_clearance
    T_tool_part = np.linalg.inv(grasp.T_part_tool)
    signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
    corners = 0.5 * signs * np.asarray(box.extents_xyz)
    half = 0.5 * np.asarray(s.site.size_xy) + clearance
    for qs in plan.motions[3].trajectory.q[::2]:
        T = s.model.fk(qs) @ T_tool_part
        world = corners @ T[:3, :3].T + T[:3, 3]
        assert world[:, 2].min() > 0.5 * clearance
        lo, hi = world[:, :2].min(axis=0), world[:, :2].max(axis=0)
        if np.all(lo < np.asarray(s.site.xy) + half) and np.all(hi > np.asarray(s.site.xy) - half):
            assert world[:, 2].min() > s.site.top_z + 0.5 * clearance


def test_yaw_only_plan(s):
    R_delta = rpy_to_matrix([0, 0, 0.5])
    plan = s.planner.plan(s.box, [R_delta], s.model.q_home, pick_support_z=BELT_TOP)
    assert not plan.needs_regrasp and plan.regrasps == 0
    check_gripper_plan(s, plan, s.model.q_home, s.box)
    # From above at both ends: the tool points down.
    for motion in (plan.motions[1], plan.motions[4]):
        assert motion.T_world_tool_goal[2, 2] < -0.99
    R_goal = plan.T_world_part_goal[:3, :3]
    assert rotation_distance(R_goal, R_delta @ s.R_pick) < 1e-9


def test_tilt_90_plan_rotates_about_the_closing_axis(s):
    R_tilt = s.part_rotation([math.pi / 2, 0, 0])
    plan = s.planner.plan(s.box, s.yaw_variants(R_tilt), s.model.q_home, pick_support_z=BELT_TOP)
    assert not plan.needs_regrasp
    check_gripper_plan(s, plan, s.model.q_home, s.box)
    # A top pick tilted 90°: the fingers must close along the tilt's axis (part x), so the
    # approach face ends on a side and the hand places from the side at the pedestal.
    axis = closing_axis(2, plan.grasp.roll_deg) if plan.grasp.face[1] == "z" else None
    assert axis == 0
    assert abs(plan.motions[4].T_world_tool_goal[2, 2]) < 0.3
    # The part ends resting on a face, centred on the station.
    R_goal = plan.T_world_part_goal[:3, :3]
    assert np.max(np.abs(R_goal[2])) > 0.999
    np.testing.assert_allclose(plan.T_world_part_goal[:2, 3], s.site.xy, atol=1e-9)


def test_flip_needs_a_regrasp_and_its_second_leg_plans(s):
    R_flip = s.part_rotation([math.pi, 0, 0])
    first = s.planner.plan(s.box, s.yaw_variants(R_flip), s.model.q_home, pick_support_z=BELT_TOP)
    assert first.needs_regrasp and first.regrasps == 1
    check_gripper_plan(s, first, s.model.q_home, s.box)
    info = first.regrasp
    intermediate = PartBox(info.T_world_part_intermediate, info.extents_xyz)
    second = s.planner.plan_second_leg(intermediate, first, first.q_end)
    assert second.regrasps == 1
    check_gripper_plan(s, second, first.q_end, intermediate)
    R_final = second.T_world_part_goal[:3, :3]
    assert rotation_distance(R_final, info.R_world_part_final) < 1e-6
    # The original part frame ends flipped: its z axis, up at the pick, points down.
    assert R_final[2, 2] < -0.99


def test_a_part_wider_than_the_opening_has_no_grasp(s):
    wide = np.array([0.075, 0.072, 0.03])
    x, y = s.cell.input_xy
    box = PartBox(make_T(s.R_pick, [x, y, BELT_TOP + wide[2] / 2]), wide)
    with pytest.raises(NoFeasiblePlanError) as info:
        s.planner.plan(box, [np.eye(3)], s.model.q_home, allow_regrasp=False)
    reasons = " ".join(info.value.reasons["R_delta[0]"])
    assert "opening 0.080 m" in reasons


def test_suction_stays_the_default(s):
    options = PlannerOptions()
    assert options.tool == "suction" and options.check_held_part is None
    suction = ReorientationPlanner(s.model, QPIK(s.model), s.limits, s.site, None)
    assert suction.gripper is None and not suction._check_held
    assert s.planner._check_held  # on by default for the gripper


def test_a_transfer_that_drags_the_part_over_the_pedestal_is_refused(s):
    # A clearance no transfer can keep (half a metre above the table) refuses every transfer,
    # the raised via included: the held part's box really is checked.
    high = dataclasses.replace(s.planner.options, held_clearance=0.5)
    with pytest.raises(KinematicsError, match="held_clearance"):
        dataclasses.replace(high, held_clearance=-0.1)
    planner = ReorientationPlanner(s.model, s.planner.ik, s.limits, s.site, s.collision, high)
    with pytest.raises(NoFeasiblePlanError) as info:
        planner.plan(
            s.box,
            [rpy_to_matrix([0, 0, 0.5])],
            s.model.q_home,
            pick_support_z=BELT_TOP,
            allow_regrasp=False,
        )
    assert "transfer motion collides" in " ".join(info.value.reasons["R_delta[0]"])


@pytest.mark.parametrize("size", [(0.05,), (0.05, 0.0), (0.05, math.inf)])
def test_site_size_validation(size):
    with pytest.raises(KinematicsError, match="size_xy"):
        PlacementSite((0.35, 0.2), 0.11, size)


def test_check_held_part_validation():
    with pytest.raises(KinematicsError, match="check_held_part"):
        PlannerOptions(check_held_part="yes")


@pytest.mark.parametrize(
    "field, value",
    [("grasp_depth", -0.01), ("gripper_clearance", -1.0), ("finger_support_clearance", math.nan)],
)
def test_gripper_option_validation(field, value):
    with pytest.raises(KinematicsError, match=field):
        PlannerOptions(**{field: value})


def test_unknown_tool_lists_the_choices():
    with pytest.raises(ConfigError) as info:
        PlannerOptions(tool="magnet")
    assert info.value.choices == ["suction", "gripper"]
    assert "PlannerOptions.tool" in str(info.value) and "magnet" in str(info.value)


def test_an_arm_without_fingers_refuses_the_gripper(s):
    model = RobotModel(load_arm_config("ur5"))
    with pytest.raises(ConfigError) as info:
        ReorientationPlanner(
            model,
            QPIK(model),
            JointLimits.from_model(model),
            s.site,
            None,
            PlannerOptions(tool="gripper"),
        )
    assert info.value.field == "arm.tool" and info.value.choices == ["suction"]
    assert "ur5" in str(info.value)


def test_a_tool_point_off_the_fingertips_is_refused(s):
    # The suction cup's 3 cm lip as the tool point: not between the fingers.
    arm = dataclasses.replace(
        s.arm, T_flange_tool=s.arm.T_flange_tool @ make_T(np.eye(3), [0, 0, 0.03])
    )
    with pytest.raises(ConfigError, match="between the fingertip pads"):
        gripper_from_model(RobotModel(arm))


def test_gripper_spec_from_the_urdf(s):
    spec = s.planner.gripper
    assert spec.finger_joints == ("panda_finger_joint1", "panda_finger_joint2")
    assert spec.opening == pytest.approx(0.08)
    # The TCP is between the pads: they reach about a centimetre either side of it.
    assert 0.005 < spec.tip_below_tcp < 0.015 and 0.005 < spec.tip_above_tcp < 0.015
    with pytest.raises(KinematicsError):
        ParallelGripperSpec(0.0, 0.01, 0.01, 0.01, ("a", "b"))
    with pytest.raises(KinematicsError):
        closing_axis(2, 45.0)
    assert closing_axis(2, 0.0) == 1 and closing_axis(2, 90.0) == 0 and closing_axis(0, 180) == 2
