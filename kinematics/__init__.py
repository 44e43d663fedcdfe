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
