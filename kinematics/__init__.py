"""Pure maths of the arm: URDF model (Pinocchio), IK (QP and mink), Ruckig trajectories, rotations.

It never imports pybullet, cell, perception or learning, so it can be tested without a simulator.
"""

from kinematics.exceptions import ConfigError, KinematicsError

__all__ = ["ConfigError", "KinematicsError"]
