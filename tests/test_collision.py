"""Tests of cell.collision: the PyBullet collision checker the planner is given."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from cell.collision import ObstacleBox, PyBulletCollisionChecker, obstacles_from_layout
from cell.exceptions import CellError
from cell.layout import load_cell_config
from kinematics.arm_config import load_arm_config
from kinematics.ik.base import IKOptions
from kinematics.ik.qp import QPIK
from kinematics.model import RobotModel
from kinematics.reorient import CollisionChecker
from kinematics.rotations import make_T

DOWN = np.diag([1.0, -1.0, -1.0])  # tool z pointing down


@pytest.fixture(scope="module")
def cell():
    return load_cell_config()


@pytest.fixture(scope="module")
def panda(cell):
    model = RobotModel.load("panda")
    checker = PyBulletCollisionChecker.from_layout(cell, model.config)
    yield model, checker
    checker.close()


def _ik(model, T, seed=None):
    # Restarts, not the clock, bound the solve: the test does not depend on the machine's load.
    options = IKOptions(time_budget=2.0, max_restarts=30)
    result = QPIK(model).solve(T, model.q_home if seed is None else seed, options)
    assert result.success
    return result.q


def test_obstacles_from_layout(cell):
    boxes = {b.name: b for b in obstacles_from_layout(cell)}
    assert set(boxes) == {"table", "conveyor", "pedestal", "reject_bin"}
    ped = boxes["pedestal"]
    assert ped.center_xyz[2] + ped.size_xyz[2] / 2 == pytest.approx(cell.place.top_z)
    assert ped.center_xyz[:2] == pytest.approx(cell.place.xy)
    belt = boxes["conveyor"]
    assert belt.center_xyz[2] + belt.size_xyz[2] / 2 == pytest.approx(cell.conveyor.top_z)
    table = boxes["table"]
    assert table.center_xyz[2] + table.size_xyz[2] / 2 == pytest.approx(0.0)


def test_checker_follows_the_protocol(panda):
    assert isinstance(panda[1], CollisionChecker)


def test_home_is_clear(panda, cell):
    model, checker = panda
    assert not checker.in_collision(model.q_home)
    assert checker.contacts(model.q_home) == []
    assert checker.min_distance(model.q_home) > 0.01


def test_arm_pushed_into_the_table_collides(panda):
    model, checker = panda
    # Tool 5 cm below the table top, away from every station (independent check by FK).
    q = _ik(model, make_T(DOWN, [0.55, 0.25, -0.05]))
    assert model.fk(q)[2, 3] < 0
    assert checker.in_collision(q)
    assert any(other == "table" for _, other, _ in checker.contacts(q))
    assert checker.min_distance(q) < 0


def test_arm_into_the_pedestal_collides(panda, cell):
    model, checker = panda
    x, y = cell.place.xy
    q = _ik(model, make_T(DOWN, [x, y, 0.05]))  # tool inside the pedestal
    assert checker.in_collision(q)
    assert any(other == "pedestal" for _, other, _ in checker.contacts(q))


def test_tool_above_the_pedestal_is_clear(panda, cell):
    model, checker = panda
    x, y = cell.place.xy
    q = _ik(model, make_T(DOWN, [x, y, cell.place.top_z + 0.05]))
    assert not checker.in_collision(q)


def test_fast_self_check_agrees_with_closest_points(cell):
    """The broad-phase self-collision pass equals the per-pair closest-point query."""
    arm = load_arm_config("panda")
    fast = PyBulletCollisionChecker.from_layout(cell, arm)
    exact = PyBulletCollisionChecker.from_layout(cell, arm, self_margin=1e-9)
    rng = np.random.default_rng(3)
    hits = 0
    for _ in range(150):
        q = rng.uniform(arm.q_min, arm.q_max)
        assert fast.in_collision(q) == exact.in_collision(q)
        hits += fast._self_collision()
    assert hits > 0  # the sample does exercise self-collisions
    fast.close()
    exact.close()


def test_tool_proxy_of_a_long_tool(cell):
    """A 10 cm suction tool on the UR5 flange is checked as a cylinder."""
    arm = load_arm_config("ur5")
    arm = replace(arm, T_flange_tool=make_T(np.eye(3), [0.0, 0.0, 0.10]))
    model = RobotModel(arm)
    checker = PyBulletCollisionChecker.from_layout(cell, arm)
    q = _ik(model, make_T(DOWN, [0.40, 0.30, -0.03]))
    hits = checker.contacts(q)
    assert ("tool", "table") in {(a, b) for a, b, _ in hits}
    q_up = _ik(model, make_T(DOWN, [0.40, 0.30, 0.10]))
    assert not checker.in_collision(q_up)
    checker.close()


def test_bad_arguments_raise(cell):
    arm = load_arm_config("panda")
    with pytest.raises(CellError, match="margin"):
        PyBulletCollisionChecker(arm, [], margin=-0.01)
    with pytest.raises(CellError, match="tool_radius"):
        PyBulletCollisionChecker(arm, [], tool_radius=0.0)
    with pytest.raises(CellError, match="positive sides"):
        PyBulletCollisionChecker(arm, [ObstacleBox("bad", (0, 0, 0), (0.1, 0.0, 0.1))])
    checker = PyBulletCollisionChecker(arm, obstacles_from_layout(cell))
    with pytest.raises(CellError, match="7 finite numbers"):
        checker.in_collision(np.zeros(6))
    with pytest.raises(CellError, match="7 finite numbers"):
        checker.in_collision(np.full(7, np.nan))
    checker.close()
    checker.close()  # idempotent
