"""Shared set-up for the cell tests: one real Panda world (PyBullet DIRECT) per module."""

from __future__ import annotations

import dataclasses

import numpy as np

from cell.layout import load_cell_config
from kinematics.arm_config import load_arm_config
from kinematics.model import RobotModel


def panda_cell(with_cup: bool = True):
    """(config, arm, world, cup or None, model with the cup's lip as tool point, ik)."""
    from cell.tool import SuctionCup, SuctionSpec, tool_point_offset
    from cell.world import CellWorld
    from kinematics.ik.qp import QPIK

    config = load_cell_config()
    arm = load_arm_config("panda")
    spec = SuctionSpec()
    world = CellWorld(config, arm, rng=np.random.default_rng(0), suction=spec if with_cup else None)
    cup = SuctionCup(world) if with_cup else None
    arm_tool = dataclasses.replace(
        arm, T_flange_tool=np.asarray(arm.T_flange_tool) @ tool_point_offset(spec)
    )
    model = RobotModel.from_config(arm_tool)
    return config, arm, world, cup, model, QPIK(model)


def T_down(x: float, y: float, z: float) -> np.ndarray:
    """Tool pointing straight down at (x, y, z)."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [x, y, z]
    return T
