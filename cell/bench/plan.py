"""Planning-time benchmark of the reorientation planner (``cell bench plan``).

The planner is built as ``cell run`` builds it: the layout's arm with the suction cup's lip as the
tool point, the PyBullet collision checker of the layout, the place pedestal as the place site.
Random parts (box sizes 2.5-5 cm, random yaw, a few millimetres off the station centre) rest at
the input station on the belt, or on the pedestal (``repick``), and each is planned for one goal
rotation of a kind: ``"0"`` (a turn about z), ``"90"`` (a tilt about a horizontal part axis, plus
a turn), ``"180"`` (a flip, plus a turn). The figures are per kind: plans found, regrasps, median
and largest planning time (wall clock and this process's CPU time: on a loaded machine the wall
time is the CPU time plus waiting), and the median planned trajectory time.

With ``--all-parts`` (:func:`run_parts_benchmark`) the parts are the 20 real ones
(urdf/parts/WP*/meta.json: sizes, stable faces, prism side counts), each resting on the belt on
each of its stable faces (a prism: standing on a cap, or lying on a side), planned through each
of its goal kinds: ``"0"``, ``"90"``, ``"180"`` and, for a lying prism, ``"prism-side"`` (a turn
by a multiple of its side angle about its axis, ``goal_kinds="prism-side"``). Prisms are planned
with their ``prism_sides``, as a decision for a known part type carries it. The place site is
the cell's pedestal with its real size. ``by_part`` gives per part and kind the plans tried,
found, regrasps and one reason of an infeasible one.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

KINDS = ("0", "90", "180")
PART_KINDS = ("0", "90", "180", "prism-side")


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


def _planner(arm: str, tool: str, site_size: bool):
    """The planner as ``cell run`` builds it: (planner, model, collision, site, cell)."""
    from cell.collision import PyBulletCollisionChecker
    from cell.layout import load_cell_config
    from cell.tool import SuctionSpec, tool_point_offset
    from kinematics.arm_config import load_arm_config
    from kinematics.ik import make_ik
    from kinematics.model import RobotModel
    from kinematics.reorient import PlacementSite, PlannerOptions, ReorientationPlanner
    from kinematics.rotations import make_T, rpy_to_matrix
    from kinematics.trajectory import JointLimits

    cell = load_cell_config()
    config = load_arm_config(arm)
    config = config.with_base_pose(make_T(rpy_to_matrix(cell.arm.base_rpy), cell.arm.base_xyz))
    s = cell.suction
    spec = SuctionSpec(s.length, s.radius, s.attach_distance, s.attach_angle_deg, s.max_force)
    T_tool_point = tool_point_offset(spec) if tool == "suction" else np.eye(4)
    config = dataclasses.replace(
        config, T_flange_tool=np.asarray(config.T_flange_tool) @ T_tool_point
    )
    model = RobotModel(config)
    collision = PyBulletCollisionChecker.from_layout(cell, config)
    size = tuple(cell.place.pedestal_size_xyz[:2]) if site_size else None
    site = PlacementSite(tuple(cell.place.xy), cell.place.top_z, size)
    planner = ReorientationPlanner(
        model, make_ik(model, "qp"), JointLimits.from_model(model), site, collision,
        PlannerOptions(tool=tool),
    )  # fmt: skip
    return planner, model, collision, site, cell


def _resting_on(normal: np.ndarray) -> np.ndarray:
    """A rotation that turns the part-frame ``normal`` straight down (world -z)."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    down = np.array([0.0, 0.0, -1.0])
    v, c = np.cross(n, down), float(n @ down)
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)


def _part_poses(meta: dict) -> list[tuple[str, np.ndarray, np.ndarray, bool]]:
    """(pose name, box extents [m], R_part at rest, lying prism) for each way a part rests."""
    shape = meta["shape"]
    size = np.asarray(meta["size_m"], float)
    if shape["kind"] != "prism":
        return [
            (f"on {f['name']}", size, _resting_on(f["normal"]), False)
            for f in meta["faces"]
            if f["index"] in meta["stable_faces"]
        ]
    # Standing on a cap: the box of meta's frame (axis z). Lying on a side: the box a camera
    # measures, x along the axis, z up (size_m is (across flats or r + a, across, length)).
    lying = np.array([shape["length_m"], size[1], size[0]])
    return [
        ("on cap", size, np.eye(3), False),
        ("on a side", lying, np.eye(3), True),
    ]


def _kind_turns(kind: str, R_pick: np.ndarray, sides: int | None, lying: bool) -> list:
    """World rotations of a kind for a part at ``R_pick`` (before a turn about world z)."""
    from kinematics.reorient.geometry import axis_angle

    level = [R_pick[:, i] for i in range(3) if abs(R_pick[2, i]) < 0.1]
    if kind == "0":
        return [np.eye(3)]
    if kind == "90":
        return [axis_angle(a, s * math.pi / 2) for a in level for s in (1, -1)]
    if kind == "180":
        return [axis_angle(a, math.pi) for a in level]
    if sides is None or not lying:
        return []  # a box, or a standing prism, has no side turns
    step = 2 * math.pi / sides  # the half turn is the "180" kind's
    turns = [k * step for k in range(1, sides) if abs(k * step - math.pi) > 1e-9]
    return [axis_angle(R_pick[:, 0], angle) for angle in turns]


_ROUTINE = ("side grasp below", "looks down")  # reasons every part has: not worth a line


def _telling(reasons: dict[str, list[str]], limit: int = 400) -> str:
    """The reasons of an infeasible plan without the routine ones, shortened."""
    parts = []
    for key, items in reasons.items():
        telling = [r for r in items if not any(m in r for m in _ROUTINE)]
        if telling:
            parts.append(f"{key}: " + "; ".join(telling[:3]))
    return " | ".join(parts)[:limit]


def run_parts_benchmark(
    arm: str = "panda", n: int = 6, seed: int = 0, tool: str = "suction"
) -> dict:
    """Every real part through each of its goal kinds (see the module doc): ``by_part``."""
    import json
    from pathlib import Path

    from kinematics.exceptions import NoFeasiblePlanError
    from kinematics.reorient import PartBox
    from kinematics.rotations import make_T, rpy_to_matrix

    parts = Path(__file__).resolve().parents[2] / "urdf" / "parts"
    planner, model, collision, site, cell = _planner(arm, tool, site_size=True)
    rng = np.random.default_rng(seed)
    support = cell.conveyor.top_z
    by_part: dict = {}
    totals = {kind: {"plans": 0, "found": 0, "regrasps": 0} for kind in PART_KINDS}
    wall: list[float] = []
    try:
        for path in sorted(parts.glob("WP*/meta.json")):
            meta = json.loads(path.read_text())
            sides = meta["shape"]["sides"] if meta["shape"]["kind"] == "prism" else None
            poses = _part_poses(meta)
            row: dict = {}
            for kind in PART_KINDS:
                jobs = [
                    (extents, R_part, turn, name)
                    for name, extents, R_part, lying in poses
                    for turn in _kind_turns(kind, R_part, sides, lying)
                ]
                if not jobs:
                    row[kind] = None  # no such goal for this part
                    continue
                picked = [jobs[i % len(jobs)] for i in rng.permutation(max(n, len(jobs)))[:n]]
                figures = {"plans": 0, "found": 0, "regrasps": 0, "infeasible": None}
                for extents, R_part, turn, name in picked:
                    R_yaw = rpy_to_matrix([0.0, 0.0, rng.uniform(-math.pi / 2, math.pi / 2)])
                    R_pick = R_yaw @ R_part
                    height = float(np.abs(R_pick @ extents)[2])
                    xy = np.asarray(cell.input_xy) + rng.uniform(-0.01, 0.01, 2)
                    box = PartBox(make_T(R_pick, [*xy, support + height / 2]), extents)
                    R_turn = R_yaw @ turn @ R_yaw.T
                    yaw = rpy_to_matrix([0.0, 0.0, int(rng.integers(4)) * math.pi / 2])
                    if kind == "0":
                        yaw = rpy_to_matrix([0.0, 0.0, math.pi / 2])
                    R_delta = yaw @ R_turn
                    goal = "prism-side" if kind == "prism-side" else "box"
                    figures["plans"] += 1
                    t0 = time.perf_counter()
                    try:
                        plan = planner.plan(
                            box, [R_delta], model.q_home, pick_support_z=support,
                            goal_kinds=goal, prism_sides=sides,
                        )  # fmt: skip
                        figures["found"] += 1
                        figures["regrasps"] += plan.regrasps
                    except NoFeasiblePlanError as error:
                        if figures["infeasible"] is None:
                            figures["infeasible"] = f"{name}: {_telling(error.reasons)}"
                    wall.append(time.perf_counter() - t0)
                row[kind] = figures
                for key in ("plans", "found", "regrasps"):
                    totals[kind][key] += figures[key]
            by_part[meta["id"]] = row
    finally:
        collision.close()
    return {
        "arm": arm,
        "tool": tool,
        "n": n,
        "site_size_xy": list(site.size_xy),
        "totals": totals,
        "planning_ms_median": round(1e3 * float(np.median(wall)), 1) if wall else None,
        "by_part": by_part,
    }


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
