"""A real pick-place with Panda's parallel gripper: the part is seen by camera 1, planned with
``PlannerOptions(tool="gripper")``, carried by finger friction only (cell.tool.ParallelGripper),
and scored by ground truth at the place station.

Ground truth is used only to spawn the part and to score where it ends; the plan comes from the
pose camera 1's depth image gives (perception.pose.estimate_part_pose).
"""

from __future__ import annotations

import numpy as np
import pytest

from cell.collision import PyBulletCollisionChecker
from cell.controller import JointController
from cell.layout import load_cell_config
from cell.parts import face_up_from_orientation, load_part_meta, orientation_with_face_down
from cell.scoring import score_placement
from cell.tool import ParallelGripper
from cell.world import CellWorld
from kinematics.arm_config import load_arm_config
from kinematics.ik.qp import QPIK
from kinematics.model import RobotModel
from kinematics.reorient import PlacementSite, PlannerOptions, ReorientationPlanner
from kinematics.rotations import matrix_to_quat_xyzw, quat_xyzw_to_matrix, rpy_to_matrix
from kinematics.trajectory import JointLimits
from perception.pose import estimate_part_pose

PART = "WP1.2"  # a 30 x 35 x 40 mm box: every width fits the 80 mm opening
FACE_DOWN = 4
YAW = 0.4  # [rad]


@pytest.fixture(scope="module")
def cell():
    config = load_cell_config().with_lighting("controlled")
    arm = load_arm_config("panda")  # tool point: panda_hand_tcp, between the fingertips
    world = CellWorld(config, arm, rng=np.random.default_rng(0))
    model = RobotModel.from_config(arm)
    limits = JointLimits.from_model(model)
    collision = PyBulletCollisionChecker.from_layout(config, arm)
    planner = ReorientationPlanner(
        model,
        QPIK(model),
        limits,
        PlacementSite(tuple(config.place.xy), config.place.top_z),
        collision,
        PlannerOptions(tool="gripper"),
    )
    gripper = ParallelGripper(world)
    controller = JointController(world, model.q_min, model.q_max)
    yield config, world, model, planner, gripper, controller
    collision.close()
    world.close()


def test_gripper_tilts_a_part_onto_the_place_station(cell):
    config, world, model, planner, gripper, controller = cell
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
    R_part = estimate.T_world_part[:3, :3]
    # A 90° tilt about the part's measured long axis: a face that was on a side ends on top.
    axis = R_part[:, 0]
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R_tilt = np.eye(3) + K + K @ K  # Rodrigues at 90°
    # Equivalent goals, as the cell gives them: the same face up at four yaws on the station.
    candidates = [rpy_to_matrix([0.0, 0.0, k * np.pi / 2]) @ R_tilt for k in range(4)]
    plan = planner.plan(
        estimate, candidates, world.joint_state().q, pick_support_z=config.conveyor.top_z
    )
    assert not plan.needs_regrasp
    R_delta = plan.R_delta
    assert plan.grasp.width + 2 * planner.options.gripper_clearance <= planner.gripper.opening
    # The face that should end up: ground truth of the spawn, rotated by the planned R_delta
    # (scoring only).
    quat_true = world.part_pose(body)[1]
    expected_up = face_up_from_orientation(
        meta, matrix_to_quat_xyzw(R_delta @ quat_xyzw_to_matrix(quat_true))
    )
    assert expected_up != face_up_from_orientation(meta, quat_true)  # a real reorientation

    for motion in plan.motions:
        controller.execute(motion.trajectory)
        if motion.tool_action == "attach":  # close the fingers on the part
            assert gripper.grip(list(world.parts)).success
        elif motion.tool_action == "detach":  # open them at the place pose
            assert gripper.holding  # carried by friction all the way
            gripper.release()
            world.wait(0.5)
    world.wait(0.5)
    assert controller.limit_violations == 0
    outcome = score_placement(world, body, meta, config.place.xy, config.place.top_z)
    assert outcome.on_station
    assert outcome.face_up == expected_up
    xyz, _ = world.part_pose(body)
    # Resting on the pedestal top (not held, not fallen): the centre sits above it.
    assert config.place.top_z < xyz[2] < config.place.top_z + 0.05
