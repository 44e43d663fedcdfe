"""Planning-time benchmark of the reorientation planner (``cell bench plan``).

The planner is built as ``cell run`` builds it: the layout's arm with the suction cup's lip as the
tool point, the PyBullet collision checker of the layout, the place pedestal as the place site.
Random parts (box sizes 2.5-5 cm, random yaw, a few millimetres off the station centre) rest at
the input station on the belt, or on the pedestal (``repick``), and each is planned for one goal
rotation of a kind: ``"0"`` (a turn about z), ``"90"`` (a tilt about a horizontal part axis, plus
a turn), ``"180"`` (a flip, plus a turn). The figures are per kind: plans found, regrasps, median
and largest planning time (wall clock and this process's CPU time: on a loaded machine the wall
time is the CPU time plus waiting), and the median planned trajectory time.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

KINDS = ("0", "90", "180")


def _goal_rotation(kind: str, R_pick: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    from kinematics.rotations import rpy_to_matrix

    quarter = math.pi / 2
    turns = {
        "0": [np.eye(3)],
        "90": [
            rpy_to_matrix(r)
            for r in ([quarter, 0, 0], [-quarter, 0, 0], [0, quarter, 0], [0, -quarter, 0])
        ],
        "180": [rpy_to_matrix([math.pi, 0, 0]), rpy_to_matrix([0, math.pi, 0])],
    }[kind]
    R_part = turns[int(rng.integers(len(turns)))]
    yaw = rpy_to_matrix([0.0, 0.0, int(rng.integers(4)) * math.pi / 2])
    return yaw @ R_pick @ R_part @ R_pick.T


def run_plan_benchmark(
    arm: str = "panda", n: int = 20, seed: int = 0, repick: bool = False
) -> dict:
    """Plan ``n`` random parts per rotation kind and return the figures (see the module doc)."""
    from cell.collision import PyBulletCollisionChecker
    from cell.layout import load_cell_config
    from cell.tool import SuctionSpec, tool_point_offset
    from kinematics.arm_config import load_arm_config
    from kinematics.exceptions import NoFeasiblePlanError
    from kinematics.ik import make_ik
    from kinematics.model import RobotModel
    from kinematics.reorient import PartBox, PlacementSite, ReorientationPlanner
    from kinematics.rotations import make_T, rpy_to_matrix
    from kinematics.trajectory import JointLimits

    cell = load_cell_config()
    config = load_arm_config(arm)
    config = config.with_base_pose(make_T(rpy_to_matrix(cell.arm.base_rpy), cell.arm.base_xyz))
    s = cell.suction
    spec = SuctionSpec(s.length, s.radius, s.attach_distance, s.attach_angle_deg, s.max_force)
    config = dataclasses.replace(
        config, T_flange_tool=np.asarray(config.T_flange_tool) @ tool_point_offset(spec)
    )
    model = RobotModel(config)
    collision = PyBulletCollisionChecker.from_layout(cell, config)
    site = PlacementSite(tuple(cell.place.xy), cell.place.top_z)
    t0 = time.perf_counter()
    planner = ReorientationPlanner(
        model, make_ik(model, "qp"), JointLimits.from_model(model), site, collision
    )
    setup_s = time.perf_counter() - t0
    rng = np.random.default_rng(seed)
    if repick:
        centre, support = np.asarray(site.xy), site.top_z
    else:
        centre, support = np.asarray(cell.input_xy), cell.conveyor.top_z
    figures: dict = {
        "arm": arm,
        "n": n,
        "where": "pedestal" if repick else "input",
        "planner_setup_s": round(setup_s, 3),
    }
    try:
        for kind in KINDS:
            wall, cpu, durations, found, regrasps = [], [], [], 0, 0
            for _ in range(n):
                extents = rng.uniform(0.025, 0.05, 3)
                R_pick = rpy_to_matrix([0.0, 0.0, rng.uniform(-math.pi / 2, math.pi / 2)])
                xy = centre + rng.uniform(-0.01, 0.01, 2)
                box = PartBox(make_T(R_pick, [*xy, support + extents[2] / 2]), extents)
                R_delta = _goal_rotation(kind, R_pick, rng)
                w0, c0 = time.perf_counter(), time.process_time()
                try:
                    plan = planner.plan(box, [R_delta], model.q_home, pick_support_z=support)
                except NoFeasiblePlanError:
                    plan = None
                wall.append(time.perf_counter() - w0)
                cpu.append(time.process_time() - c0)
                if plan is not None:
                    found += 1
                    regrasps += plan.regrasps
                    durations.append(plan.duration)
            figures[kind] = {
                "found": found,
                "regrasps": regrasps,
                "planning_ms_median": round(1e3 * float(np.median(wall)), 1),
                "planning_ms_max": round(1e3 * max(wall), 1),
                "cpu_ms_median": round(1e3 * float(np.median(cpu)), 1),
                "planned_s_median": round(float(np.median(durations)), 3) if durations else None,
            }
    finally:
        collision.close()
    return figures
