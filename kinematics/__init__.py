"""Pure maths of the arm: URDF model (Pinocchio), IK (QP and mink), Ruckig trajectories, rotations.

It never imports pybullet, cell, perception or learning, so it can be tested without a simulator.
"""

from kinematics.arm_config import ARMS_DIR, ArmConfig, available_arms, load_arm_config
from kinematics.exceptions import (
    ConfigError,
    InvalidConfigurationError,
    InvalidTargetError,
    KinematicsError,
    UnknownNameError,
)
from kinematics.model import TOOL_FRAME, RobotModel

__all__ = [
    "ARMS_DIR",
    "TOOL_FRAME",
    "ArmConfig",
    "ConfigError",
    "InvalidConfigurationError",
    "InvalidTargetError",
    "KinematicsError",
    "RobotModel",
    "UnknownNameError",
    "available_arms",
    "load_arm_config",
]

# Rotations, trajectories and Cartesian segments (appended separately to keep edits apart).
from kinematics.cartesian import CartesianPath, cartesian_segment  # noqa: E402
from kinematics.exceptions import CartesianPathError, RotationError, TrajectoryError  # noqa: E402
from kinematics.rotations import (  # noqa: E402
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
from kinematics.trajectory import (  # noqa: E402
    DEFAULT_DT,
    JointLimits,
    LimitViolation,
    Trajectory,
    TrajectoryState,
    check_limits,
    plan_chain,
    plan_segment,
)

__all__ += [
    "DEFAULT_DT",
    "CartesianPath",
    "CartesianPathError",
    "JointLimits",
    "LimitViolation",
    "RotationError",
    "Trajectory",
    "TrajectoryError",
    "TrajectoryState",
    "cartesian_segment",
    "check_limits",
    "exp3",
    "invert_T",
    "log3",
    "make_T",
    "matrix_to_quat_xyzw",
    "matrix_to_rpy",
    "plan_chain",
    "plan_segment",
    "quat_xyzw_to_matrix",
    "rotation_distance",
    "rpy_to_matrix",
    "slerp_matrix",
]

# Inverse kinematics (appended separately to keep edits apart).
from kinematics.exceptions import InvalidOptionError  # noqa: E402
from kinematics.ik import (  # noqa: E402
    IKOptions,
    IKResult,
    IKSolver,
    available_ik_backends,
    make_ik,
    register_ik,
)

__all__ += [
    "InvalidOptionError",
    "IKOptions",
    "IKResult",
    "IKSolver",
    "available_ik_backends",
    "make_ik",
    "register_ik",
]

# Reorientation planning (appended separately to keep edits apart).
from kinematics.exceptions import NoFeasiblePlanError  # noqa: E402
from kinematics.reorient import (  # noqa: E402
    CollisionChecker,
    Grasp,
    Motion,
    PartBox,
    PickPlacePlan,
    PlacementSite,
    PlannerOptions,
    RegraspInfo,
    ReorientationPlanner,
)

__all__ += [
    "CollisionChecker",
    "Grasp",
    "Motion",
    "NoFeasiblePlanError",
    "PartBox",
    "PickPlacePlan",
    "PlacementSite",
    "PlannerOptions",
    "RegraspInfo",
    "ReorientationPlanner",
]
