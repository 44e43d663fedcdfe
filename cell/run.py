"""The cycle loop of the cell: parts arrive, are perceived, reoriented, judged, learned from.

Where it sits: the composition root's main job, behind ``cell run``. It builds the world
(:mod:`cell.world`), the tool, the controller, the planner (:mod:`kinematics.reorient` with the
PyBullet collision checker), the perception and learning services (:mod:`cell.services`) and
camera 2's validator, and drives the state machine (:mod:`cell.state_machine`): each state has a
handler here that does the state's work and returns the trigger to pull.

Outputs in the run folder: ``events.jsonl`` (every transition: sim time, state, part, data),
``summary.json``, ``strip.png`` (camera 1's genuine frame and camera 2's frames for the first
parts) and the learner's SQLite memory (unless ``--memory`` puts it elsewhere).

The summary's figures: ``median_cycle_s`` and ``cycle_s_median`` (by reorientation kind, "0",
"90", "180" degrees of face change from ground truth) are over *cycles*, one per attempt:
perceive, plan, pick, transfer, place and camera 2's verdict, in simulated seconds;
``planning_ms_median`` is per planner call (wall clock; ``planning_cpu_ms_median`` on CPU time);
``window_accuracy`` is the true success rate over the last 100 parts after each part.

Fault injection (tests only, ``RunOptions.faults``): ``drop_in_transfer`` (the vacuum fails half
way through the transfer of the given parts) and ``obstacle_in_transfer`` (a fixed block appears
across the transfer; the arm hits it, the tracking watch aborts, the recovery removes it).

Realness: parts are spawned once (random stable face, random yaw) and then move only by physics;
the arm moves only by planned trajectories through the motors; the suction attaches only on real
contact; the verdict comes from camera 2's image. Ground truth is read only to spawn parts, to
wait for them to come to rest, and to score (``truth`` fields in the events, ``true_*`` in the
summary).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cell.exceptions import CellConfigError, CellError, TrackingError
from cell.layout import CellConfig, load_cell_config
from cell.state_machine import make_cell_machine

__all__ = ["CellRun", "RunOptions", "run_cell"]

WINDOW = 100  # parts in the sliding accuracy window (seed 000, §V)
EMPTY_FRAMES = 4  # empty-scene frames per camera for the backgrounds
STRIP_PARTS = 4


class PartDroppedError(CellError):
    """The vacuum sensor lost the part during a motion."""


@dataclass
class RunOptions:
    """Options of one run (the ``cell run`` arguments).

    Attributes:
        parts: Parts to process.
        seed: Random seed (part choice, face, yaw, lighting noise).
        out: Run folder.
        arm: Arm name or config path (default: the layout's).
        lighting: "controlled" or "uncontrolled" (default: the layout's).
        memory: The learner's SQLite file (default ``out/memory.sqlite``).
        perception: Perception service name (default: the layout's).
        learning: Learning service name (default: the layout's).
        gui: Open a PyBullet window.
        part_ids: Part types to draw from (default: every generated part).
        faults: Fault injection for tests: ``{"drop_in_transfer": {part indices}}``.
        progress: Show a tqdm progress bar on stderr.
    """

    parts: int = 10
    seed: int = 0
    out: Path = Path("runs/latest")
    arm: str | None = None
    lighting: str | None = None
    memory: Path | None = None
    perception: str | None = None
    learning: str | None = None
    gui: bool = False
    part_ids: list[str] | None = None
    faults: dict[str, set[int]] = field(default_factory=dict)
    progress: bool = False


@dataclass
class _Part:
    """The cell's working knowledge of the part in process (no ground truth)."""

    index: int
    observation: Any = None
    estimate: Any = None  # where the part is now (PartEstimate-like)
    support_z: float | None = None
    where: str = "camera1"  # which camera's station it lies at
    decision: Any = None
    plan: Any = None
    verdict: Any = None  # camera 2's verdict on the last placement
    excluded: list[int] = field(default_factory=list)
    attempts: int = 0
    grip_retries: int = 0
    recoveries: int = 0
    regrasps: int = 0
    planning_ms: list[float] = field(default_factory=list)  # wall clock, every plan call
    planning_cpu_ms: list[float] = field(default_factory=list)  # CPU time, reorientation plans
    planned_s: float = 0.0
    t_arrived: float = 0.0
    frames: list = field(default_factory=list)  # for the strip
    # Ground truth, for scoring only.
    truth: dict = field(default_factory=dict)
    body: int = -1


class CellRun:
    """One run of the cell.

    Args:
        config: The cell layout.
        options: The run options.

    Raises:
        CellConfigError: Bad arm path, service names or lighting mode.
    """

    def __init__(self, config: CellConfig, options: RunOptions) -> None:
        from cell.collision import PyBulletCollisionChecker
        from cell.controller import JointController
        from cell.parts import load_part_meta, part_ids
        from cell.services import make_learning, make_perception
        from cell.tool import SuctionSpec, make_tool, tool_point_offset
        from cell.world import CellWorld
        from kinematics.arm_config import load_arm_config
        from kinematics.exceptions import ConfigError
        from kinematics.ik import make_ik
        from kinematics.model import RobotModel
        from kinematics.reorient import PlacementSite, PlannerOptions, ReorientationPlanner
        from kinematics.rotations import make_T, rpy_to_matrix
        from kinematics.trajectory import JointLimits

        if options.lighting is not None:
            config = config.with_lighting(options.lighting)
        self.config = config
        self.options = options
        # Two streams: what arrives (part, face, yaw) must not depend on how many frames the
        # cell happened to render (sensor noise), so runs of one seed see the same parts.
        self.rng = np.random.default_rng([options.seed, 0])
        self.sensor_rng = np.random.default_rng([options.seed, 1])
        self.out = Path(options.out)
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise CellConfigError(
                f"cannot create the run folder ({error.strerror})",
                field="--out",
                value=str(self.out),
            ) from None
        arm_name = options.arm if options.arm is not None else config.resolve_arm_config()
        arm = load_arm_config(arm_name)  # a bad name or path raises ConfigError here
        T_world_base = make_T(rpy_to_matrix(config.arm.base_rpy), config.arm.base_xyz)
        arm = arm.with_base_pose(T_world_base)
        self.arm = arm
        s = config.suction
        spec = SuctionSpec(s.length, s.radius, s.attach_distance, s.attach_angle_deg, s.max_force)
        # The kinematic tool point is the cup's lip for suction; for the parallel gripper it is
        # the arm's own panda_hand_tcp between the fingertips (the planner picks the grasp depth
        # per part).
        T_tool_point = tool_point_offset(spec) if config.arm.tool == "suction" else np.eye(4)
        arm_tool = dataclasses.replace(
            arm, T_flange_tool=np.asarray(arm.T_flange_tool) @ T_tool_point
        )
        self.model = RobotModel.from_config(arm_tool)
        self.limits = JointLimits.from_model(self.model)
        self.ik = make_ik(self.model, "qp")
        self.collision = PyBulletCollisionChecker.from_layout(config, arm_tool)
        try:
            self.planner = ReorientationPlanner(
                self.model,
                self.ik,
                self.limits,
                PlacementSite(
                    tuple(config.place.xy),
                    config.place.top_z,
                    tuple(config.place.pedestal_size_xyz[:2]),
                ),
                self.collision,
                PlannerOptions(tool=config.arm.tool),
            )
        except ConfigError as error:
            # e.g. tool = "gripper" on an arm without Panda's fingers: name the cell file.
            raise CellConfigError(
                error.message,
                file=config.file,
                field=error.field or "arm.tool",
                value=config.arm.tool,
                choices=error.choices,
            ) from None
        self.world = CellWorld(
            config,
            arm,
            gui=options.gui,
            rng=self.sensor_rng,
            suction=spec if config.arm.tool == "suction" else None,
        )
        self.tool = make_tool(self.world, config.arm.tool)
        self.controller = JointController(
            self.world,
            self.model.q_min,
            self.model.q_max,
            max_tracking_error=config.cycle.max_tracking_error,
        )
        from cell.parts import parts_dir

        available = [i for i in part_ids() if (parts_dir() / i / "meta.json").is_file()]
        self.part_types = list(options.part_ids or available)
        if not self.part_types:
            raise CellConfigError("no generated parts; run `cell parts generate`")
        self.metas = {pid: load_part_meta(pid) for pid in self.part_types}
        self.perception = make_perception(options.perception or config.cycle.perception)
        self._fit_backgrounds()
        memory = Path(options.memory) if options.memory else self.out / "memory.sqlite"
        self.learner = make_learning(
            options.learning or config.cycle.learning,
            self.perception,
            self.targets_info,
            memory,
        )
        self.memory_path = memory
        self.events = (self.out / "events.jsonl").open("w")
        self.records: list[dict] = []
        self.cycle_s: list[float] = []
        self.cycle_by_kind: dict[str, list[float]] = {"0": [], "90": [], "180": []}
        self.exec_over_planned: list[float] = []
        self.attempt_cycles: list[dict] = []
        self.planning_ms: list[float] = []
        self.planning_cpu_ms: list[float] = []
        self.part: _Part | None = None
        self.parts_done = 0
        self.window: list[bool] = []
        self.window_accuracy: list[float] = []
        self.strip: list[list[np.ndarray]] = []
        self.machine = make_cell_machine(self, [self._log_transition])
        self.fault: str | None = None
        self._found_at = -1
        self._found = None

    # ------------------------------------------------------------------ set-up

    def _fit_backgrounds(self) -> None:
        from cell.camera import Lighting, render
        from cell.validation import Validator
        from perception.segmentation import Background

        w = self.world
        w.wait(0.2)
        empty = {}
        for name, spec in (("camera1", self.config.camera1), ("camera2", self.config.camera2)):
            empty[name] = [w.render(spec) for _ in range(EMPTY_FRAMES)]
            self.perception.fit_background(name, empty[name])
        empty2 = render(w.client, self.config.camera2, Lighting("controlled"))
        # The validator keeps its own model of the empty station (any perception service may
        # be plugged in; camera 2's verdict does not depend on it).
        self.validator = Validator(
            empty2,
            Background.fit(empty["camera2"]),
            threshold=self.config.cycle.validation_threshold,
        )
        from cell.services import TargetInfo, chroma_histogram

        infos = []
        height = float(self.config.camera2.eye_xyz[2] - self.config.place.top_z)
        for pid, meta in self.metas.items():
            t = self.validator.add_target(pid, meta.target_image_path)
            appearance = chroma_histogram(t.raw_rgb, t.mask)
            infos.append(TargetInfo(pid, t.size_norm, t.yaw_rad, t.square, appearance, height))
        self.targets_info = infos

    # ------------------------------------------------------------------ logging

    def _event(self, kind: str, **data) -> None:
        part = self.part
        record = {
            "t": round(self.world.sim_time, 4),
            "wall": round(time.perf_counter() - self.t0, 4),
            "event": kind,
            "state": self.machine.state,
            "part": part.index if part is not None else None,
            "data": data,
        }
        self.events.write(json.dumps(record, default=_json_default) + "\n")

    def _log_transition(self, event) -> None:
        part = self.part
        record = {
            "t": round(self.world.sim_time, 4),
            "wall": round(time.perf_counter() - self.t0, 4),
            "event": "transition",
            "trigger": event.trigger,
            "from": event.source,
            "state": event.dest,
            "part": part.index if part is not None else None,
            "data": event.data,
        }
        self.events.write(json.dumps(record, default=_json_default) + "\n")

    # ------------------------------------------------------------------ guards

    def hypotheses_left(self) -> bool:
        part = self.part
        return (
            self._placement_allowed()
            and self.learner.decide(part.observation, part.excluded) is not None
        )

    def grip_retry_left(self) -> bool:
        return self.part.grip_retries < 1

    def dropped_part_visible(self) -> bool:
        return self._find_part() is not None and self.part.recoveries < 2

    def part_visible(self) -> bool:
        return self.part is not None and self.part.recoveries < 2 and self._find_part() is not None

    def attempts_left(self) -> bool:
        return self._placement_allowed()

    def _placement_allowed(self) -> bool:
        """Another placement of this part is allowed: ``max_attempts`` counts hypotheses, and
        camera 2's correction of the last one (its target face is up, turned by a yaw it names)
        is not a new hypothesis. So a part whose target face came up only on the last attempt
        gets one more placement, turned back, instead of being rejected with the answer known.
        """
        part = self.part
        limit = self.config.cycle.max_attempts
        if part.attempts < limit:
            return True
        verdict = part.verdict
        return (
            part.attempts == limit
            and verdict is not None
            and not verdict.success
            and verdict.best_any_yaw >= verdict.threshold
            and verdict.yaw_offset_deg != 0.0
        )

    def stop_safely(self) -> None:
        """Fault: release the tool, hold the arm where it is, stop the belt."""
        self.tool.release()
        self.world.stop_belt()
        self.controller.hold(self.world.joint_state().q)

    # ------------------------------------------------------------------ helpers

    def _q(self) -> np.ndarray:
        return np.clip(self.world.joint_state().q, self.model.q_min, self.model.q_max)

    def _find_part(self):
        """Look for the part with camera 2, then camera 1 (vision only); cached per step."""
        if self._found_at == self.world.steps:
            return self._found
        self._found_at = self.world.steps
        self._found = self._search()
        return self._found

    def _search(self):
        from perception.exceptions import PerceptionError

        for name, spec in (("camera2", self.config.camera2), ("camera1", self.config.camera1)):
            frame = self.world.render(spec)
            try:
                estimate = self.perception.locate(name, frame)
            except PerceptionError:
                continue
            return name, frame, estimate
        return None

    def _execute(self, motion, watch: Callable | None = None) -> None:
        self.controller.execute(motion.trajectory, watch)

    def _home(self) -> None:
        from kinematics.exceptions import NoFeasiblePlanError

        q = self._q()
        if np.max(np.abs(q - self.model.q_home)) < 1e-3:
            return
        try:
            motion = self.planner.plan_to_home(q)
        except NoFeasiblePlanError:
            # Up first: a straight lift out of whatever it touches, then home.
            from kinematics.trajectory import plan_segment

            self.controller.execute(plan_segment(q, self.model.q_home, self.limits))
            return
        self._execute(motion)

    # ------------------------------------------------------------------ state handlers

    def on_await_part(self) -> str:
        if self.parts_done >= self.options.parts:
            return "finish"
        from cell.parts import orientation_with_face_down

        index = self.parts_done
        self.part = part = _Part(index)
        pid = self.part_types[int(self.rng.integers(len(self.part_types)))]
        meta = self.metas[pid]
        face = int(self.rng.choice(meta.stable_faces))
        yaw = float(self.rng.uniform(-math.pi, math.pi))
        quat = orientation_with_face_down(meta, face, yaw)
        conv = self.config.conveyor
        lateral = float(self.rng.uniform(-0.008, 0.008))
        axis = self.world.belt_axis
        xy = np.asarray(conv.start_xy) + lateral * np.array([-axis[1], axis[0]])
        z = conv.top_z + conv.spawn_height + meta.faces[face].distance_m
        self.world.wrap_belt_home()
        part.body = self.world.spawn_part(pid, (xy[0], xy[1], z), quat)
        part.truth = {"part_type": pid, "face_down": face, "yaw": yaw}
        self._event("spawn", truth=part.truth, memory=self.learner.memory_digest)
        self.world.wait(self.config.cycle.settle_s)
        part.truth["quat_rest"] = self.world.part_pose(part.body)[1].tolist()
        # The belt carries the part into camera 1's view; the arrival series is taken at fixed
        # belt travel (the belt's encoder), the last frame with the part at rest.
        frames = []
        n = self.config.camera1_frames
        spacing = self.config.cycle.arrival_spacing
        marks = [self.world.belt_length - spacing * (n - 1 - k) for k in range(n - 1)]
        self.world.run_belt()
        for mark in marks:
            while self.world.belt_position < mark:
                self.world.step()
            frames.append(self.world.render(self.config.camera1))
        while self.world.belt_position < self.world.belt_length - 1e-4:
            self.world.step()
        self.world.stop_belt()
        self.world.wait(0.15)
        frames.append(self.world.render(self.config.camera1))
        part.frames = frames
        part.t_arrived = self.world.sim_time
        return "part_arrived"

    def on_perceive(self) -> str:
        from perception.exceptions import PerceptionError
        from perception.pose import PartEstimate

        part = self.part
        # One attempt (perceive ... verdict) is one pick-rotate-place cycle.
        part.t_attempt = self.world.sim_time
        part.attempt_planned_s = 0.0
        if part.observation is None:
            try:
                part.observation = self.perception.observe(part.frames)
            except PerceptionError as error:
                self._event("not_seen", reason=str(error))
                return "not_seen"
            part.estimate = part.observation.estimate
            part.where = "camera1"
            part.strip = [part.frames[part.observation.genuine].rgb]
            self._event(
                "observed",
                genuine=part.observation.genuine,
                xyz=part.estimate.T_world_part[:3, 3],
                extents=part.estimate.extents_xyz,
                yaw=part.estimate.yaw,
            )
            return "perceived"
        if part.where == "placed" and part.on_station:
            # After a failed verdict: camera 2's frame (the part has not moved since) gives the
            # position; dead reckoning keeps camera 1's part frame, so Θ stays meaningful: the
            # orientation is the commanded goal's.
            try:
                measured = self.perception.locate("camera2", part.last_frame2)
            except PerceptionError:
                part.where = "lost"
            else:
                R_goal = part.plan.T_world_part_goal[:3, :3]
                extents = np.asarray(part.observation.estimate.extents_xyz)
                height = float(np.abs(R_goal @ extents)[2])
                T = np.eye(4)
                T[:3, :3] = R_goal
                T[:3, 3] = measured.T_world_part[:3, 3]
                T[2, 3] = self.config.place.top_z + height / 2
                part.estimate = PartEstimate(
                    T, extents, self.config.place.top_z + height, measured.pixel_centroid
                )
                part.where = "camera2"
                self._event("located", camera="camera2", xyz=T[:3, 3], dead_reckoning=True)
                return "perceived"
        # The part fell, was knocked or a regrasp failed: camera 1's part frame is lost, so it
        # is seen afresh where it lies, as a new observation (the learner gets no verdict
        # about the old frame's hypotheses from this part any more).
        found = self._find_part()
        if found is None:
            self._event("not_seen", reason="no camera sees the part")
            return "not_seen"
        where, frame, measured = found
        try:
            part.observation = self.perception.observe([frame], camera=where)
        except PerceptionError as error:
            self._event("not_seen", reason=str(error))
            return "not_seen"
        part.estimate = part.observation.estimate
        part.excluded = []
        part.where = where
        self._event("located", camera=where, xyz=part.estimate.T_world_part[:3, 3])
        return "perceived"

    def on_decide(self) -> str:
        part = self.part
        if not self._placement_allowed():
            return "give_up"
        decision = self.learner.decide(part.observation, part.excluded)
        if decision is None:
            return "give_up"
        part.decision = decision
        self._event(
            "decision",
            part_type=decision.part_type,
            hypothesis=decision.hypothesis,
            source=decision.source,
            score=decision.score,
            face=decision.face_key,
        )
        return "decided"

    def on_plan(self) -> str:
        from kinematics.exceptions import KinematicsError, NoFeasiblePlanError

        part = self.part
        R_pick = part.estimate.T_world_part[:3, :3]
        R_delta = part.decision.R_world_goal @ R_pick.T
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            plan = self.planner.plan(part.estimate, [R_delta], self._q())
        except KinematicsError as error:
            part.planning_cpu_ms.append(1000 * (time.thread_time() - c0))
            # NoFeasiblePlanError, or a part pose the planner cannot use (e.g. not resting on
            # anything it knows): either way, this hypothesis cannot be tried from here.
            part.planning_ms.append(1000 * (time.perf_counter() - t0))
            part.excluded.append(part.decision.hypothesis)
            reasons = error.reasons if isinstance(error, NoFeasiblePlanError) else str(error)
            self._event("infeasible", hypothesis=part.decision.hypothesis, reasons=reasons)
            return "infeasible"
        part.planning_ms.append(1000 * plan.planning_time)
        part.planning_cpu_ms.append(1000 * (time.thread_time() - c0))
        part.plan = plan
        part.planned_s += plan.duration
        part.attempt_planned_s += plan.duration
        self._event(
            "planned",
            duration=plan.duration,
            planning_ms=1000 * plan.planning_time,
            grasp=plan.grasp.face,
            needs_regrasp=plan.needs_regrasp,
        )
        return "planned"

    def _motions(self, first: str | None, last_action: str | None, plan=None):
        """The plan's motions from kind ``first`` up to the one whose tool action is given."""
        plan = plan if plan is not None else self.part.plan
        out, on = [], first is None
        for motion in plan.motions:
            if motion.kind == first:
                on = True
            if on:
                out.append(motion)
                if last_action is not None and motion.tool_action == last_action:
                    break
        return out

    def on_pick(self) -> str:
        part = self.part
        if part.grip_retries > 0:
            # Retry: back up along the grasp motion and come down again.
            grasp = self._motions(None, "attach")[-1]
            from kinematics.trajectory import plan_segment

            q_up = grasp.trajectory.q[0]
            self.controller.execute(plan_segment(self._q(), q_up, self.limits))
            self._execute(grasp)
        else:
            try:
                for motion in self._motions(None, "attach"):
                    self._execute(motion)
            except TrackingError as error:
                self._event("tracking_error", error=error.error, contacts=error.contacts)
                part.where = "lost"
                return "tracking_lost"
        result = self.tool.grip(list(self.world.parts))
        self._event("grip", success=result.success, distance=result.distance, reason=result.reason)
        if result.success:
            return "gripped"
        part.grip_retries += 1
        if part.grip_retries > 1:
            part.where = "lost"  # the recovery looks for it afresh
        return "missed"

    def _watch_hold(self, inject_at: int | None):
        def watch(k: int) -> None:
            if inject_at is not None and k == inject_at:
                self.tool.release()  # fault injection: the vacuum fails
            if not self.tool.holding:
                raise PartDroppedError(f"the part was lost {k} steps into the motion")

        return watch

    def on_transfer(self) -> str:
        part = self.part
        motions = [m for m in self._motions("lift", None) if m.kind in ("lift", "transfer")]
        inject = part.index in self.options.faults.get("drop_in_transfer", set())
        if part.index in self.options.faults.get("obstacle_in_transfer", set()):
            self._place_obstacle([m for m in motions if m.kind == "transfer"])
        try:
            for motion in motions:
                at = len(motion.trajectory.t) // 2 if inject and motion.kind == "transfer" else None
                self._execute(motion, self._watch_hold(at))
        except PartDroppedError as error:
            self.tool.release()
            self.world.wait(0.8)
            self._home()
            part.recoveries += 1
            part.where = "lost"
            self._event("dropped", reason=str(error), memory=self.learner.memory_digest)
            return "dropped"
        except TrackingError as error:
            self._event("tracking_error", error=error.error, contacts=error.contacts)
            part.where = "lost"
            return "tracking_lost"
        return "moved"

    def on_place(self) -> str:
        from kinematics.exceptions import KinematicsError
        from perception.exceptions import PerceptionError

        part = self.part
        try:
            for motion in self._motions("place", None):
                watch = self._watch_hold(None) if motion.tool_action == "detach" else None
                self._execute(motion, watch)
                if motion.tool_action == "detach":
                    self.tool.release()
            plan = part.plan
            if plan.needs_regrasp:
                # Leg 2 of a regrasp: re-measure with camera 2, plan the rest, execute it whole.
                self._home()
                self.world.wait(0.2)
                t0 = time.perf_counter()
                try:
                    frame = self.world.render(self.config.camera2)
                    measured = self.perception.locate("camera2", frame)
                    leg2 = self.planner.plan_second_leg(measured, plan, self._q())
                except (KinematicsError, PerceptionError) as error:
                    # The regrasp cannot finish: the cycle is aborted (no verdict, nothing
                    # learned) and the part is seen afresh where it lies.
                    part.planning_ms.append(1000 * (time.perf_counter() - t0))
                    self._event("regrasp_infeasible", reasons=getattr(error, "reasons", str(error)))
                    part.regrasps += 1
                    part.where = "lost"
                    return "tracking_lost"
                part.planning_ms.append(1000 * leg2.planning_time)
                part.planned_s += leg2.duration
                part.attempt_planned_s += leg2.duration
                part.regrasps += 1
                for motion in leg2.motions:
                    action = motion.tool_action
                    watch = self._watch_hold(None) if motion.kind in ("lift", "transfer") else None
                    self._execute(motion, watch)
                    if action == "attach":
                        result = self.tool.grip(list(self.world.parts))
                        if not result.success:
                            self._event("grip", success=False, reason=result.reason, leg=2)
                            part.where = "lost"
                            return "tracking_lost"
                    elif action == "detach":
                        self.tool.release()
                part.plan = plan._replace(T_world_part_goal=leg2.T_world_part_goal)
            self._home()
        except PartDroppedError as error:
            self.tool.release()
            self.world.wait(0.8)
            self._home()
            self._event("dropped", reason=str(error), memory=self.learner.memory_digest)
            part.where = "lost"
            return "tracking_lost"
        except TrackingError as error:
            self._event("tracking_error", error=error.error, contacts=error.contacts)
            part.where = "lost"
            return "tracking_lost"
        part.where = "placed"
        return "placed"

    def on_validate(self) -> str:
        from cell.scoring import rotation_kind, score_placement

        part = self.part
        self.world.wait(0.2)
        frame = self.world.render(self.config.camera2)
        part.last_frame2 = frame
        # Whose target face is up, not only whether it is the aimed-for one: camera 2 tells
        # the learner a part's type when its guess was wrong (cell/validation.py).
        verdict = self.validator.recognise(part.decision.part_type, frame)
        # The strip shows camera 2's verdict as a frame: green success, red failure.
        shown = frame.rgb.copy()
        shown[:3], shown[-3:], shown[:, :3], shown[:, -3:] = (
            (40, 200, 60) if verdict.success else (220, 40, 40),
        ) * 4
        part.strip.append(shown)
        part.on_station = self._on_station(frame)
        part.attempts += 1
        meta = self.metas[part.truth["part_type"]]
        truth = score_placement(
            self.world, part.body, meta, self.config.place.xy, self.config.place.top_z
        )
        part.truth_outcome = truth
        part.truth["kind"] = rotation_kind(
            part.truth["quat_rest"], self.world.part_pose(part.body)[1]
        )
        part.truth["kinds"] = [*part.truth.get("kinds", []), part.truth["kind"]]
        part.t_validated = self.world.sim_time
        cycle = part.t_validated - part.t_attempt
        kind = part.truth["kind"]
        self.attempt_cycles.append(
            {
                "part": part.index,
                "kind": kind,
                "cycle_s": cycle,
                "planned_s": part.attempt_planned_s,
            }
        )
        self.cycle_s.append(cycle)
        self.cycle_by_kind.setdefault(kind, []).append(cycle)
        if part.attempt_planned_s > 0:
            self.exec_over_planned.append(cycle / part.attempt_planned_s)
        # The rotation kind of the next attempt is measured from where the part lies now.
        part.truth["quat_rest"] = self.world.part_pose(part.body)[1].tolist()
        self._event(
            "verdict",
            success=verdict.success,
            score=verdict.score,
            best_any_yaw=verdict.best_any_yaw,
            yaw_offset_deg=verdict.yaw_offset_deg,
            seen_as=verdict.part_type or part.decision.part_type,
            no_target_up=verdict.no_target_up,
            truth={"success": truth.success, "face_up": truth.face_up, "tilt": truth.tilt_deg,
                   "yaw_error": truth.yaw_error_deg},
        )  # fmt: skip
        part.verdict = verdict
        return "judged"

    def _on_station(self, frame) -> bool:
        """Camera 2: does the part rest on the pedestal (not beside it, not fallen off)?"""
        from perception.exceptions import PerceptionError

        try:
            measured = self.perception.locate("camera2", frame)
        except PerceptionError:
            return False
        xy = measured.T_world_part[:2, 3] - np.asarray(self.config.place.xy)
        half = 0.5 * np.asarray(self.config.place.pedestal_size_xyz[:2])
        return bool(
            abs(measured.support_z - self.config.place.top_z) < 0.01 and np.all(np.abs(xy) < half)
        )

    def on_learn(self) -> str:
        part = self.part
        if not part.on_station and not part.verdict.success:
            # The part did not stay on the pedestal: the hypothesis was never shown to camera
            # 2, so there is nothing to learn, and camera 1's part frame is lost.
            self._event("learned", success=False, skipped="the part is not on the place station")
            part.where = "lost"
            part.grip_retries = 0
            return "failed"
        self.learner.feedback(part.observation, part.decision, part.verdict.success, part.verdict)
        self._event("learned", success=part.verdict.success)
        if part.verdict.success:
            return "succeeded"
        part.excluded = []
        part.grip_retries = 0
        return "failed"

    def _drop_to_bin(self, estimate) -> bool:
        """Pick the part seen at ``estimate`` and drop it into the bin; False when not possible."""
        from kinematics.exceptions import KinematicsError, NoFeasiblePlanError

        b = self.config.reject_bin
        try:
            plan = self.planner.plan_reject(estimate, self._q(), b.xy, b.drop_height)
        except KinematicsError as error:
            reasons = error.reasons if isinstance(error, NoFeasiblePlanError) else str(error)
            self._event("reject_infeasible", reasons=reasons)
            return False
        self.part.planning_ms.append(1000 * plan.planning_time)
        for motion in plan.motions:
            self._execute(motion)
            if motion.tool_action == "attach":
                if not self.tool.grip(list(self.world.parts)).success:
                    self._home()
                    return False
            elif motion.tool_action == "detach":
                self.tool.release()
        self._home()
        return True

    def on_clear(self) -> str:
        from perception.exceptions import PerceptionError

        try:
            # Camera 2's verdict frame shows the part where it still lies.
            estimate = self.perception.locate("camera2", self.part.last_frame2)
            done = self._drop_to_bin(estimate)
        except PerceptionError:
            done = False
        except TrackingError as error:
            self._event("tracking_error", error=error.error)
            return "tracking_lost"
        self._event("cleared", into_bin=done)
        if not done:
            self._absorb_debris()
        self._finish_part("success")
        return "cleared"

    def on_reject(self) -> str:
        done, where = False, None
        found = self._find_part()
        if found is not None:
            where, frame, estimate = found
            try:
                done = self._drop_to_bin(estimate)
            except TrackingError as error:
                self._event("tracking_error", error=error.error)
                self.tool.release()
                self._home()
        if not done and where == "camera1":
            # Out of reach on the belt: the belt carries it off its end.
            self.world.run_belt()
            self.world.wait(2.5 * self.world.belt_length / self.config.conveyor.speed)
            self.world.stop_belt()
        self._event("rejected", into_bin=done, seen_by=where, memory=self.learner.memory_digest)
        if not done:
            self._absorb_debris()
        self._finish_part("reject")
        return "rejected"

    def _absorb_debris(self) -> None:
        """A part the arm could not remove lies in a camera's view for good: that view's
        empty scene has changed, so its background is learned again (arm at home, nothing
        else moving), or every later frame would find the old part instead of the new one."""
        for name, spec in (("camera1", self.config.camera1), ("camera2", self.config.camera2)):
            if self._seen_by(name, spec):
                from perception.segmentation import Background

                frames = [self.world.render(spec) for _ in range(3)]
                self.perception.fit_background(name, frames)
                if name == "camera2":
                    self.validator.background = Background.fit(frames)
                self._event("background_refit", camera=name)
        self._found_at = -1

    def _seen_by(self, name: str, spec) -> bool:
        from perception.exceptions import PerceptionError

        try:
            self.perception.locate(name, self.world.render(spec))
        except PerceptionError:
            return False
        return True

    def _place_obstacle(self, motions) -> None:
        """Fault injection: a fixed block appears across the coming transfer (someone's hand
        in the cell); it is taken away again in the recovery."""
        from cell._pybullet import p

        if not motions:
            return
        trajectory = motions[0].trajectory
        q_mid = trajectory.q[len(trajectory.t) // 2]
        xyz = self.model.fk(q_mid)[:3, 3]
        c = self.world.client
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.05] * 3, physicsClientId=c)
        look = p.createVisualShape(
            p.GEOM_BOX, halfExtents=[0.05] * 3, rgbaColor=[0.9, 0.1, 0.1, 1], physicsClientId=c
        )
        self.obstacle = p.createMultiBody(0.0, shape, look, xyz.tolist(), physicsClientId=c)
        self._event("fault_injected", fault="obstacle", xyz=xyz)

    def on_recover(self) -> str:
        part = self.part
        self.tool.release()
        if getattr(self, "obstacle", None) is not None:
            from cell._pybullet import p

            p.removeBody(self.obstacle, physicsClientId=self.world.client)
            self.obstacle = None
        self.world.wait(0.5)
        with contextlib.suppress(TrackingError):
            self._home()
        part.recoveries += 1
        return "recovered"

    def _finish_part(self, outcome: str) -> None:
        part = self.part
        truth = getattr(part, "truth_outcome", None)
        true_success = bool(outcome == "success" and truth is not None and truth.success)
        self_success = outcome == "success"
        cycle = self.world.sim_time - part.t_arrived
        record = {
            "part": part.index,
            "outcome": outcome,
            "self_judged_success": self_success,
            "true_success": true_success,
            "attempts": part.attempts,
            "regrasps": part.regrasps,
            "planning_ms": part.planning_ms,
            "part_time_s": cycle,
            "planned_s": part.planned_s,
            "truth": part.truth,
        }
        self.planning_ms.extend(part.planning_ms)
        self.planning_cpu_ms.extend(part.planning_cpu_ms)
        self.records.append(record)
        self.window.append(true_success)
        recent = self.window[-WINDOW:]
        self.window_accuracy.append(sum(recent) / len(recent))
        if len(self.strip) < STRIP_PARTS:
            self.strip.append(list(getattr(part, "strip", [])))
        self._event("part_done", **record)
        self.events.flush()  # a crash loses at most the part in process
        # A part in the bin has left the cell.
        if part.body in self.world.parts:
            xyz, _ = self.world.part_pose(part.body)
            b = self.config.reject_bin
            in_bin = (
                abs(xyz[0] - b.xy[0]) < b.size_xyz[0] / 2
                and abs(xyz[1] - b.xy[1]) < b.size_xyz[1] / 2
                and xyz[2] < b.size_xyz[2]
            )
            if in_bin or xyz[2] < -0.1:
                self.world.remove_part(part.body)
        self.parts_done += 1
        if self.bar is not None:
            self.bar.set_postfix(accuracy=f"{self.window_accuracy[-1]:.2f}", refresh=False)
            self.bar.update(1)

    # ------------------------------------------------------------------ the loop

    def run(self) -> dict:
        """Process every part; returns the summary (also written to ``summary.json``)."""
        self.t0 = time.perf_counter()
        self.cpu0 = time.process_time()
        self.bar = None
        if self.options.progress:
            from tqdm import tqdm

            self.bar = tqdm(total=self.options.parts, unit="part", desc="cell run")
        handlers = {
            "await_part": self.on_await_part,
            "perceive": self.on_perceive,
            "decide": self.on_decide,
            "plan": self.on_plan,
            "pick": self.on_pick,
            "transfer": self.on_transfer,
            "place": self.on_place,
            "validate": self.on_validate,
            "learn": self.on_learn,
            "clear": self.on_clear,
            "reject": self.on_reject,
            "recover": self.on_recover,
        }
        try:
            while not self.machine.is_terminal:
                try:
                    trigger = handlers[self.machine.state]()
                except Exception as error:  # noqa: BLE001 - every failure ends in fault
                    self.fault = f"{type(error).__name__}: {error}"
                    self.machine.fail(error)
                    break
                self.machine.trigger(trigger)
        finally:
            if self.bar is not None:
                self.bar.close()
        summary = self.summary()
        (self.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        self._write_strip()
        self.events.close()
        return summary

    def summary(self) -> dict:
        wall = time.perf_counter() - self.t0
        cpu = time.process_time() - self.cpu0
        sim = self.world.sim_time

        def median(values):
            return float(statistics.median(values)) if values else None

        return {
            "parts": len(self.records),
            "arm": self.arm.name,
            "lighting": self.config.lighting.mode,
            "perception": self.perception.name,
            "learning": self.learner.name,
            "true_successes": sum(r["true_success"] for r in self.records),
            "self_judged_successes": sum(r["self_judged_success"] for r in self.records),
            "window_accuracy": self.window_accuracy,
            "attempts": [r["attempts"] for r in self.records],
            "regrasps": sum(r["regrasps"] for r in self.records),
            "rejects": sum(r["outcome"] == "reject" for r in self.records),
            # A cycle is one attempt: perceive, plan, pick, transfer, place, camera 2's verdict.
            "median_cycle_s": median(self.cycle_s),
            "cycle_s_median": {k: median(v) for k, v in self.cycle_by_kind.items()},
            "planning_ms_median": median(self.planning_ms),
            "executed_over_planned": median(self.exec_over_planned),
            "cycles": self.attempt_cycles,
            "limit_violations": self.controller.limit_violations,
            "commanded_samples": self.controller.commanded_samples,
            "commanded_q_min": self.controller.q_cmd_min.tolist(),
            "commanded_q_max": self.controller.q_cmd_max.tolist(),
            "sim_time_s": sim,
            "wall_time_s": wall,
            "real_time_factor": sim / wall if wall > 0 else None,
            # The same on CPU time: what the figures would be on an otherwise idle machine.
            "cpu_time_s": cpu,
            "real_time_factor_cpu": sim / cpu if cpu > 0 else None,
            "planning_cpu_ms_median": median(self.planning_cpu_ms),
            "memory": str(self.memory_path),
            "fault": self.fault,
        }

    def _write_strip(self) -> None:
        import cv2

        # Camera 1's and camera 2's images may differ in size (each camera is configured on
        # its own): every tile is scaled to one height, and rows are padded to one width.
        height = max((f.shape[0] for fs in self.strip for f in fs if f is not None), default=0)

        def tile(f: np.ndarray) -> np.ndarray:
            if f.shape[0] == height:
                return f
            width = max(round(f.shape[1] * height / f.shape[0]), 1)
            return cv2.resize(f, (width, height), interpolation=cv2.INTER_AREA)

        rows = []
        for frames in self.strip:
            frames = [tile(f) for f in frames if f is not None][:6]
            if not frames:
                continue
            frames += [np.zeros_like(frames[0])] * (6 - len(frames))
            rows.append(np.concatenate(frames, axis=1))
        if rows:
            width = max(r.shape[1] for r in rows)
            rows = [np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0))) for r in rows]
            cv2.imwrite(
                str(self.out / "strip.png"), cv2.cvtColor(np.vstack(rows), cv2.COLOR_RGB2BGR)
            )

    def close(self) -> None:
        self.learner.close()
        self.world.close()
        self.collision.close()


def _json_default(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, set | tuple):
        return list(value)
    return str(value)


def run_cell(config_path=None, **kwargs) -> dict:
    """Load the layout, run the cell with ``RunOptions(**kwargs)``, return the summary."""
    config = load_cell_config(config_path)
    run = CellRun(config, RunOptions(**kwargs))
    try:
        return run.run()
    finally:
        run.close()
