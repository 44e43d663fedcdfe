"""Reorientation planning: from a part's box pose and a goal rotation to pick-place trajectories.

Where it sits: the cell gives :class:`ReorientationPlanner` the part's box (perception's
estimate) and candidate world rotations ``R_delta`` (``R_world_part_goal = R_delta @
R_world_part_pick``); it returns a :class:`PickPlacePlan` of jerk-limited trajectories (approach,
grasp, lift, transfer, place, retreat) that the cell executes with the PyBullet motors.

Modules, in the order of the data flow:

* :mod:`~kinematics.reorient.types`, :mod:`~kinematics.reorient.options`: value types and
  settings;
* :mod:`~kinematics.reorient.geometry`: box faces, resting faces, tilts, symmetries;
* :mod:`~kinematics.reorient.grasp_models`: how the tool holds a part (suction, gripper);
* :mod:`~kinematics.reorient.seeds`: IK with fixed seeds;
* :mod:`~kinematics.reorient.straight`: straight moves and Ruckig duration estimates;
* :mod:`~kinematics.reorient.checks`: input checks, collision checks of motions;
* :mod:`~kinematics.reorient.leg`: the search of one pick-place;
* :mod:`~kinematics.reorient.regrasp`: a rotation in two legs through the place site;
* :mod:`~kinematics.reorient.planner`: the planner that wires them.
"""

from kinematics.reorient.grasp_models import (
    GRASP_MODELS,
    GraspModel,
    GripperGrasps,
    SuctionGrasps,
)
from kinematics.reorient.options import TOOLS, PlannerOptions
from kinematics.reorient.planner import ReorientationPlanner
from kinematics.reorient.straight import joint_line
from kinematics.reorient.types import (
    APPROACH,
    DEFAULT_SITE_SIZE,
    GRASP,
    HOME,
    LIFT,
    MOTION_KINDS,
    PLACE,
    RETREAT,
    RETURN,
    TRANSFER,
    CollisionChecker,
    Grasp,
    Motion,
    PartBox,
    PickPlacePlan,
    PlacementSite,
    RegraspInfo,
)

__all__ = [
    "APPROACH",
    "DEFAULT_SITE_SIZE",
    "GRASP",
    "GRASP_MODELS",
    "HOME",
    "LIFT",
    "MOTION_KINDS",
    "PLACE",
    "RETREAT",
    "RETURN",
    "TOOLS",
    "TRANSFER",
    "CollisionChecker",
    "Grasp",
    "GraspModel",
    "GripperGrasps",
    "Motion",
    "PartBox",
    "PickPlacePlan",
    "PlacementSite",
    "PlannerOptions",
    "RegraspInfo",
    "ReorientationPlanner",
    "SuctionGrasps",
    "joint_line",
]
