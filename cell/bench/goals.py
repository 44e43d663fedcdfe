"""Every catalogue part through each of its goal kinds, really executed (``cell bench goals``).

Where it sits: ``cell bench plan --all-parts`` says whether the planner *finds* a plan per part
and goal kind, with no physics. This benchmark runs each of those tasks in the cell: for each
of the 20 parts and each goal kind it has ("0", "90", "180" degrees of face change, and
"prism-side" for a prism lying on a side), one small scene:

1. the part is spawned at the input station on a chosen resting face and yaw (spawning is the
   one allowed use of ground truth before scoring);
2. camera 1 renders the station and perception estimates the part's box
   (``perception.locate``: the same pose estimate as the cycle's);
3. the cell is *commanded* a rotation: "turn this part so that face F is up (or, for a prism's
   side rest, side S down) at yaw ψ", as a user would ask. The command is translated into a
   goal Θ of the *estimated* part frame (a box rotation, or a turn about a level axis of the
   estimated box by a multiple of the prism's side angle, then the yaw): the one that brings F
   nearest to up from where the part truly lies. The output labels it ``"decision":
   "commanded"``: nothing here is learned accuracy;
4. the cycle's own phase handlers carry it out (:mod:`cell.cycle.phases`: ``plan``, ``pick``,
   ``transfer``, ``place`` with the regrasp's second leg, ``recover``) through the real
   planner, IK, Ruckig and the PyBullet motors; a part dropped or left by an aborted motion is
   looked for afresh by the cameras (:class:`cell.cycle.locate.PartLocator`) and the command
   re-planned from where it lies, as the cycle's table does (``recover`` -> ``perceive``);
5. the outcome is scored on ground truth: ended right (on the station, F up within 15°, at ψ
   within 15° modulo the face's symmetry), lost (neither on the place station nor still at
   the input station: fallen to the table or the floor), regrasps used, and the reason of a
   failure.

Figures: ``scenes``, ``placements`` (scenes that reached a placement), ``successes``,
``parts_lost``, ``regrasp_losses`` (lost parts whose scene used a regrasp), ``infeasible``
(no plan found: the part stays at the input station, not lost); ``by_part``: per part id and
goal kind the scenes' figures and each scene (``runs``: the task, the outcome, the phase
handlers' triggers in order, the executor's telling events, where the part ended);
``kinds_covered`` and ``kinds_missing``: per part, the kinds it ended right in at least once,
and those it never did. ``n`` scenes are run per part and kind; ``cell bench goals --tool
suction gripper`` runs both tools and keys the figures by tool (``by_tool``).

Runs are reproducible per seed (the same figures twice), but a change anywhere in a scene
shifts the sensor noise of every later one: compare tools or code on several seeds.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import NamedTuple

import numpy as np

__all__ = [
    "GOAL_KINDS",
    "TOTALS",
    "Command",
    "commanded_goal",
    "goal_commands",
    "run_goals_benchmark",
]

GOAL_KINDS = ("0", "90", "180", "prism-side")
# The figures summed over every scene (see the module doc).
TOTALS = ("scenes", "placements", "successes", "parts_lost", "regrasp_losses", "infeasible",
          "regrasps")  # fmt: skip
MAX_TRIES = 3  # plans of one scene: the first and up to two after the part was found afresh
TILT_TOL_DEG = 15.0  # the scoring's tolerances (cell.scoring)
YAW_TOL_DEG = 15.0


class Command(NamedTuple):
    """One commanded task (ground truth, the benchmark's own: spawn and score only).

    Attributes:
        part_id: The part.
        kind: The goal kind ("0", "90", "180", "prism-side").
        rest_face: The face the part is spawned resting on.
        spawn_yaw: Its yaw at the spawn [rad].
        face: The face that must end up (``up``) or down (a side rest).
        up: Whether ``face`` must end up (else down).
        yaw: The world yaw of ``face``'s texture up axis at the goal [rad].
    """

    part_id: str
    kind: str
    rest_face: int
    spawn_yaw: float
    face: int
    up: bool
    yaw: float


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.acos(float(np.clip(np.dot(a, b), -1.0, 1.0))))


def _kind_of(angle_deg: float) -> str | None:
    for kind in ("0", "90", "180"):
        if abs(angle_deg - float(kind)) < 5.0:
            return kind
    return None


def goal_commands(meta) -> dict[str, list[tuple[int, int, bool]]]:
    """Per goal kind, the ``(rest face, face, up)`` tasks the part has.

    A box kind ("0", "90", "180": the angle between the way up at the rest and the goal's) is
    a face that ends up when the part has one for it (``up_faces``); else (a triangular prism
    lying on a side shows an edge on top) a face that ends down (``stable_faces``). A side rest
    ("prism-side", prisms only) is a side that ends down after a turn about the lying axis that
    is neither none nor a half turn (those are the "0" and "180" kinds).
    """
    normals = {f.index: np.asarray(f.normal_array, float) for f in meta.faces}
    prism = meta.shape_kind == "prism"
    caps = {0, 1} if prism else set()
    out: dict[str, list[tuple[int, int, bool]]] = {kind: [] for kind in GOAL_KINDS}
    downs: dict[str, list[tuple[int, int, bool]]] = {kind: [] for kind in GOAL_KINDS}
    for rest in meta.stable_faces:
        up_now = -normals[rest]
        for face in meta.up_faces:
            kind = _kind_of(_angle_deg(up_now, normals[face]))
            if kind is not None:
                out[kind].append((rest, face, True))
        for face in meta.stable_faces:
            angle = _angle_deg(normals[rest], normals[face])
            kind = _kind_of(angle)
            if kind is not None:
                downs[kind].append((rest, face, False))
            elif prism and rest not in caps and face not in caps:
                out["prism-side"].append((rest, face, False))
    for kind in ("0", "90", "180"):
        if not out[kind]:
            out[kind] = downs[kind]
    return out


def _level_axes(R_est: np.ndarray) -> list[int]:
    return [i for i in range(3) if abs(R_est[2, i]) < 0.2]


def _rz(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def commanded_goal(
    meta, command: Command, R_world_part_true: np.ndarray, R_est: np.ndarray, sides: int | None
) -> tuple[np.ndarray, str, float]:
    """The command as the cell's goal Θ of the estimated part frame.

    Args:
        meta: The part's :class:`cell.parts.PartMeta`.
        command: The task.
        R_world_part_true: Where the part truly lies now (the command's reference).
        R_est: The estimated box frame's orientation (camera's).
        sides: The prism's side count (side rests), else ``None``.

    Returns:
        ``(R_world_goal, goal kind, residual tilt [deg])``: the goal Θ, the planner's goal
        kind ("box" or "prism-side"), and how far from exact the commanded face would end
        (the estimate's error; above 15° the command cannot be expressed from this estimate).
    """
    from kinematics.reorient.geometry import axis_angle
    from kinematics.rotations import box_rotations

    face = meta.faces[command.face]
    n_part = np.asarray(face.normal_array, float)
    v_part = np.asarray(face.up_array, float)
    want = 1.0 if command.up else -1.0
    if command.kind == "prism-side":
        goal_kind = "prism-side"
        step = 2.0 * math.pi / int(sides or 1)
        deltas = [
            axis_angle(R_est[:, a], k * step)
            for a in _level_axes(R_est)
            for k in range(1, int(sides or 1))
        ]
    else:
        goal_kind = "box"
        deltas = [B @ R_est.T for B in box_rotations()]

    def tilt(R_delta: np.ndarray) -> float:
        n = R_delta @ R_world_part_true @ n_part
        return math.degrees(math.acos(float(np.clip(want * n[2], -1.0, 1.0))))

    best = min(deltas, key=tilt)
    a = best @ R_world_part_true @ v_part
    R_delta = _rz(command.yaw - math.atan2(float(a[1]), float(a[0]))) @ best
    return R_delta @ R_est, goal_kind, tilt(best)


class _Scene(NamedTuple):
    ended_right: bool
    lost: bool
    placed: bool
    regrasps: int
    tries: int
    reason: str
    tilt_deg: float | None
    yaw_error_deg: float | None
    residual_deg: float | None
    sim_s: float
    steps: list[str]
    xyz_end: list[float]
    infeasible: bool
    events: list[str]


def _score(world, body: int, meta, command: Command, config) -> tuple[bool, bool, float, float]:
    """Ground truth: (ended right, on the place station, tilt [deg], yaw error [deg])."""
    from cell.parts import face_tilt_deg, face_yaw, yaw_error_deg
    from cell.scoring import XY_TOLERANCE_M

    xyz, quat = world.part_pose(body)
    place = config.place
    on_station = bool(
        math.hypot(xyz[0] - place.xy[0], xyz[1] - place.xy[1]) < XY_TOLERANCE_M
        and xyz[2] > place.top_z
    )
    tilt = face_tilt_deg(meta, quat, command.face, up=command.up)
    yaw_err = yaw_error_deg(meta, command.face, face_yaw(meta, quat, command.face), command.yaw)
    right = on_station and tilt < TILT_TOL_DEG and yaw_err < YAW_TOL_DEG
    return right, on_station, float(tilt), float(yaw_err)


def _at_input(world, body: int, config) -> bool:
    xyz, _ = world.part_pose(body)
    xy = np.asarray(config.input_xy)
    return bool(np.hypot(*(xyz[:2] - xy)) < 0.05 and xyz[2] > config.conveyor.top_z - 0.005)


# The executor's events that say how a scene went (the rest are routine).
_TELLING = ("home_lifted", "home_blocked", "regrasp_tipped", "regrasp_infeasible", "dropped",
            "approach_routed", "tracking_error", "limit_violation")  # fmt: skip


class GoalsBench:
    """One cell (world, planner, executor, cameras) that runs commanded scenes one by one.

    Args:
        tool: "suction" or "gripper" (the layout's ``arm.tool`` is overridden).
        out: The run folder (events).
        seed: The scenes' seed (spawn yaw, the task chosen per kind, the goal yaw).
    """

    def __init__(self, tool: str, out, seed: int = 0) -> None:
        from cell.layout import load_cell_config
        from cell.run import CellRun, RunOptions

        config = load_cell_config()
        config = dataclasses.replace(config, arm=dataclasses.replace(config.arm, tool=tool))
        # The eliminate learner is built but never asked: every decision is commanded.
        self.run = CellRun(config, RunOptions(parts=1, seed=seed, out=out, learning="eliminate"))
        self.config = config
        self.rng = np.random.default_rng([seed, 7])
        # The scene's events as well as the file's: a failure's reason is read from them.
        self.events: list[tuple[str, dict]] = []
        recorder, write = self.run.recorder, self.run.recorder.event

        def event(kind: str, **data) -> None:
            self.events.append((kind, data))
            write(kind, **data)

        recorder.event = event

    def close(self) -> None:
        self.run.close()

    def scene(self, command: Command, index: int) -> _Scene:
        from cell.cycle.context import PartContext, Where
        from cell.cycle.phases import on_pick, on_place, on_plan, on_recover, on_transfer
        from cell.parts import orientation_with_face_down
        from kinematics.rotations import quat_xyzw_to_matrix
        from learning.rotation.eliminate import Decision

        run, config = self.run, self.config
        env, world, motion = run.env, run.world, run.motion
        meta = run.metas[command.part_id]
        sides = run.prism_sides.get(command.part_id)
        t0 = world.sim_time
        self.events.clear()
        part = env.part = PartContext(index)
        quat = orientation_with_face_down(meta, command.rest_face, command.spawn_yaw)
        z = config.conveyor.top_z + meta.faces[command.rest_face].distance_m + 0.002
        part.body = world.spawn_part(command.part_id, (*config.input_xy, z), quat)
        part.truth = {"part_type": command.part_id, "face_down": command.rest_face}
        world.wait(config.cycle.settle_s)
        part.truth["quat_rest"] = world.part_pose(part.body)[1].tolist()
        estimate = run.locator.locate("camera1", world.render(config.camera1))
        where = Where.CAMERA1
        reasons: list[str] = []
        steps: list[str] = []  # each phase handler's trigger, in order
        residual, tries, placed = None, 0, False
        try:
            while estimate is not None and tries < MAX_TRIES:
                tries += 1
                part.estimate, part.where = estimate, where
                R_true = quat_xyzw_to_matrix(world.part_pose(part.body)[1])
                R_goal, goal_kind, residual = commanded_goal(
                    meta, command, R_true, estimate.T_world_part[:3, :3], sides
                )
                part.decision = Decision(
                    command.part_id, -1, R_goal, "commanded", -1, 0.0, goal_kind
                )
                part.grip_retries = 0
                trigger = on_plan(env, part)
                steps.append(f"plan: {trigger}")
                if trigger == "infeasible":
                    reasons.append("infeasible: " + _short(part.reject_reason, self.events))
                    break
                trigger = on_pick(env, part)
                if trigger == "missed" and part.grip_retries < 2:
                    trigger = on_pick(env, part)  # the cycle retries a missed grip once
                steps.append(f"pick: {trigger}")
                if trigger == "gripped":
                    trigger = on_transfer(env, part)
                    steps.append(f"transfer: {trigger}")
                if trigger == "moved":
                    trigger = on_place(env, part)
                    steps.append(f"place: {trigger}")
                if trigger == "placed":
                    placed = True
                    break
                reasons.append(part.reject_reason or trigger)
                if trigger != "dropped":
                    on_recover(env, part)
                # The cycle's table: the part is looked for afresh and re-planned from where
                # it lies (recover -> perceive), up to the cycle's two recoveries.
                found = run.locator.find_at_station()
                if found is None:
                    reasons.append("no camera sees the part")
                    break
                where, _, estimate = Where.of_camera(found[0]), None, found[2]
            if estimate is None and tries == 0:
                reasons.append("camera 1 does not see the part")
            right, on_station, tilt, yaw_err = _score(world, part.body, meta, command, config)
            if placed and not right:
                reasons.append("ended wrong" if on_station else "placed, then fell off")
            lost = not on_station and not _at_input(world, part.body, config)
            xyz = world.part_pose(part.body)[0]
            return _Scene(
                right, lost, placed, part.regrasps, tries, " | ".join(reasons), round(tilt, 1),
                round(yaw_err, 1), None if residual is None else round(residual, 1),
                round(world.sim_time - t0, 2), steps,
                [round(float(v), 3) for v in xyz],
                not placed and bool(steps) and steps[-1] == "plan: infeasible",
                [kind for kind, _ in self.events if kind in _TELLING],
            )  # fmt: skip
        finally:
            run.tool.release()
            motion.home(record=False)
            if part.body in world.parts:
                world.remove_part(part.body)
            env.part = None


def _short(text: str, events: list[tuple[str, dict]]) -> str:
    """The last ``infeasible`` event's telling reasons, else ``text``."""
    from cell.bench.plan import _telling

    for kind, data in reversed(events):
        if kind == "infeasible":
            reasons = data.get("reasons")
            if isinstance(reasons, dict):
                return _telling(reasons, 300) or text
            return str(reasons)[:300]
    return text


def run_goals_benchmark(
    tool: str = "suction",
    parts: list[str] | None = None,
    seed: int = 0,
    out=None,
    kinds: tuple[str, ...] = GOAL_KINDS,
    n: int = 1,
) -> dict:
    """Run every part (or ``parts``) through each goal kind it has; the figures (module doc)."""
    import tempfile
    from pathlib import Path

    from cell.parts import load_part_meta, part_ids, parts_dir

    available = [i for i in part_ids() if (parts_dir() / i / "meta.json").is_file()]
    chosen = list(parts) if parts else available
    with tempfile.TemporaryDirectory(prefix="cell_goals_") as tmp:
        bench = GoalsBench(tool, Path(out) if out else Path(tmp), seed)
        t_wall, t_cpu = time.perf_counter(), time.process_time()
        by_part: dict = {}
        totals = dict.fromkeys(TOTALS, 0)
        index = 0
        try:
            for pid in chosen:
                meta = load_part_meta(pid)
                tasks = goal_commands(meta)
                row: dict = {}
                for kind in kinds:
                    options = tasks.get(kind) or []
                    if not options:
                        continue
                    cell = row[kind] = {"decision": "commanded", "scenes": 0, "successes": 0,
                                        "lost": 0, "regrasps": 0, "runs": []}  # fmt: skip
                    for _ in range(n):
                        rest, face, up = options[int(bench.rng.integers(len(options)))]
                        spawn_yaw = float(bench.rng.uniform(-math.pi, math.pi))
                        yaw = float(bench.rng.uniform(-math.pi, math.pi))
                        command = Command(pid, kind, rest, spawn_yaw, face, up, yaw)
                        scene = bench.scene(command, index)
                        index += 1
                        cell["runs"].append({
                            "rest_face": rest, "face": face,
                            "face_must_be": "up" if up else "down",
                            "spawn_yaw": round(spawn_yaw, 4), "yaw": round(yaw, 4),
                            **scene._asdict(),
                        })  # fmt: skip
                        cell["scenes"] += 1
                        cell["successes"] += scene.ended_right
                        cell["lost"] += scene.lost
                        cell["regrasps"] += scene.regrasps
                        totals["scenes"] += 1
                        totals["placements"] += scene.placed
                        totals["successes"] += scene.ended_right
                        totals["parts_lost"] += scene.lost
                        totals["regrasp_losses"] += scene.lost and scene.regrasps > 0
                        totals["infeasible"] += scene.infeasible
                        totals["regrasps"] += scene.regrasps
                by_part[pid] = row
        finally:
            bench.close()
        wall, cpu = time.perf_counter() - t_wall, time.process_time() - t_cpu
    # The coverage: each part turned through each of its kinds, ended right at least once.
    covered = {
        pid: sorted(k for k, c in row.items() if c["successes"]) for pid, row in by_part.items()
    }
    missing = {
        pid: sorted(k for k, c in row.items() if not c["successes"])
        for pid, row in by_part.items()
        if any(not c["successes"] for c in row.values())
    }
    return {
        "tool": tool,
        "decision": "commanded",
        "seed": seed,
        "n": n,
        "parts": chosen,
        **totals,
        "kinds_covered": covered,
        "kinds_missing": missing,
        "wall_s": round(wall, 1),
        "cpu_s": round(cpu, 1),
        "by_part": by_part,
    }
