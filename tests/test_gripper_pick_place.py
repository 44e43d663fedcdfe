"""Real pick-places with Panda's parallel gripper: the part is seen by camera 1, planned with
``PlannerOptions(tool="gripper")``, carried by finger friction only (cell.tool.ParallelGripper),
executed through the joint controller, and scored by ground truth at the place station.

Ground truth is used only to spawn the part and to score where it ends; the plan comes from the
pose camera 1's depth image gives (perception.pose.estimate_part_pose).

Tilts turn the part about the fingers' closing axis, which only torsional friction at the pads
carries. PyBullet's rigid point contacts between a pad and a face give little of it (the part
stays behind by up to 50-100° in a 90° tilt, measured), so the tilt test makes the pads
compliant, as rubber is: ``contactStiffness`` 1e4 N/m, ``contactDamping`` 100 and
``frictionAnchor``, which spreads each pad's contact over a patch (measured: the part turns
with the hand within 3° over 32 pick-places of 8 box parts). :data:`COMPLIANT_PADS` is the
proposal for :class:`cell.tool.ParallelGripper` itself; the yaw-only test uses the gripper as
it is.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cell._pybullet import p
from cell.collision import PyBulletCollisionChecker
from cell.controller import JointController
from cell.layout import load_cell_config
from cell.parts import (
    face_up_from_orientation,
    face_yaw,
    load_part_meta,
    orientation_with_face_down,
    yaw_error_deg,
)
from cell.scoring import score_placement
from cell.tool import ParallelGripper
from cell.world import CellWorld
from kinematics.arm_config import load_arm_config
from kinematics.ik.qp import QPIK
from kinematics.model import RobotModel
from kinematics.reorient import PlacementSite, PlannerOptions, ReorientationPlanner
from kinematics.rotations import (
    matrix_to_quat_xyzw,
    quat_xyzw_to_matrix,
    rotation_distance,
    rpy_to_matrix,
)
from kinematics.trajectory import JointLimits
from perception.pose import estimate_part_pose

PART = "WP1.2"  # a 30 x 35 x 40 mm box: every width fits the 80 mm opening
FACE_DOWN = 4
YAW = 0.4  # [rad]
COMPLIANT_PADS = dict(frictionAnchor=1, contactStiffness=1e4, contactDamping=100.0)


@pytest.fixture(scope="module")
def planning():
    config = load_cell_config().with_lighting("controlled")
    arm = load_arm_config("panda")  # tool point: panda_hand_tcp, between the fingertips
    model = RobotModel.from_config(arm)
    collision = PyBulletCollisionChecker.from_layout(config, arm)
    planner = ReorientationPlanner(
        model,
        QPIK(model),
        JointLimits.from_model(model),
        PlacementSite(
            tuple(config.place.xy), config.place.top_z, config.place.pedestal_size_xyz[:2]
        ),
        collision,
        PlannerOptions(tool="gripper"),
    )
    yield config, arm, model, planner
    collision.close()


def _pick_place(planning, goals, compliant_pads: bool):
    """Spawn the part on the belt, see it, plan ``goals(estimate)``, execute, and return
    (plan, body, meta, world, R_world_part_true_before, controller)."""
    config, arm, model, planner = planning
    world = CellWorld(config, arm, rng=np.random.default_rng(0))
    gripper = ParallelGripper(world)
    if compliant_pads:
        for j in gripper.fingers:
            p.changeDynamics(world.robot_id, j, **COMPLIANT_PADS, physicsClientId=world.client)
    controller = JointController(world, model.q_min, model.q_max)
    world.wait(0.3)  # the fingers open
    empty = world.render(config.camera1)
    meta = load_part_meta(PART)
    x, y = config.input_xy
    z = config.conveyor.top_z + meta.faces[FACE_DOWN].distance_m + 0.002
    body = world.spawn_part(PART, (x, y, z), orientation_with_face_down(meta, FACE_DOWN, YAW))
    world.wait(0.6)
    # Perception only: the part's box from camera 1's depth image.
    estimate = estimate_part_pose(world.render(config.camera1), empty.depth_m)
    assert not estimate.clipped
    plan = planner.plan(
        estimate, goals(estimate), world.joint_state().q, pick_support_z=config.conveyor.top_z
    )
    assert not plan.needs_regrasp
    assert plan.grasp.width + 2 * planner.options.gripper_clearance <= planner.gripper.opening
    R_true = quat_xyzw_to_matrix(world.part_pose(body)[1])  # scoring only
    for motion in plan.motions:
        controller.execute(motion.trajectory)
        if motion.tool_action == "attach":  # close the fingers on the part
            assert gripper.grip(list(world.parts)).success
        elif motion.tool_action == "detach":  # open them at the place pose
            assert gripper.holding  # carried by friction all the way
            gripper.release()
            world.wait(0.5)
    world.wait(0.5)
    return plan, body, meta, world, R_true, controller


def _check_on_station(world, body, meta, config, controller):
    assert controller.limit_violations == 0
    outcome = score_placement(world, body, meta, config.place.xy, config.place.top_z)
    assert outcome.on_station
    xyz, _ = world.part_pose(body)
    # Resting on the pedestal top (not held, not fallen): the centre sits just above it.
    assert config.place.top_z < xyz[2] < config.place.top_z + 0.05
    return outcome


def test_gripper_turns_a_part_about_the_vertical(planning):
    config = planning[0]
    turn = 0.6  # [rad]
    plan, body, meta, world, R_true, controller = _pick_place(
        planning, lambda estimate: [rpy_to_matrix([0.0, 0.0, turn])], compliant_pads=False
    )
    try:
        outcome = _check_on_station(world, body, meta, config, controller)
        # The same face up, turned by the planned yaw (ground truth, within 10°).
        assert outcome.face_up == face_up_from_orientation(meta, matrix_to_quat_xyzw(R_true))
        up = outcome.face_up
        yaw_before = face_yaw(meta, matrix_to_quat_xyzw(R_true), up)
        yaw_after = face_yaw(meta, world.part_pose(body)[1], up)
        assert yaw_error_deg(meta, up, yaw_after, yaw_before + turn) < 10.0
    finally:
        world.close()


def test_gripper_tilts_a_part_onto_the_place_station(planning):
    config = planning[0]

    def tilt(estimate):
        # A 90° tilt about the part's measured long axis: a face that was on a side ends on
        # top; the same face up at four yaws on the station are the equivalent goals.
        a = estimate.T_world_part[:3, 0]
        K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
        R_tilt = np.eye(3) + K + K @ K  # Rodrigues at 90°
        return [rpy_to_matrix([0.0, 0.0, k * math.pi / 2]) @ R_tilt for k in range(4)]

    plan, body, meta, world, R_true, controller = _pick_place(planning, tilt, compliant_pads=True)
    try:
        outcome = _check_on_station(world, body, meta, config, controller)
        # The face that should end up: the true spawn orientation turned by the planned
        # R_delta (scoring only); it is not the face that was up.
        R_expected = plan.R_delta @ R_true
        expected_up = face_up_from_orientation(meta, matrix_to_quat_xyzw(R_expected))
        assert expected_up != face_up_from_orientation(meta, matrix_to_quat_xyzw(R_true))
        assert outcome.face_up == expected_up and outcome.tilt_deg < 90.0
        R_after = quat_xyzw_to_matrix(world.part_pose(body)[1])
        # Within 15° of the planned orientation (box symmetries aside: the tilt is the point).
        up_expected = R_expected.T @ np.array([0.0, 0.0, 1.0])
        up_after = R_after.T @ np.array([0.0, 0.0, 1.0])
        assert math.degrees(math.acos(np.clip(up_expected @ up_after, -1, 1))) < 15.0
        assert rotation_distance(R_after, R_expected) < math.radians(20.0)
    finally:
        world.close()
