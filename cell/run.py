"""The cycle loop of the cell: parts arrive, are perceived, reoriented, judged, learned from.

Where it sits: the composition root's main job, behind ``cell run``. It builds the world
(:mod:`cell.world`), the tool, the controller, the planner (:mod:`kinematics.reorient` with the
PyBullet collision checker), the perception and learning services (:mod:`cell.services`) and
camera 2's validator, wires them into the cycle's ports (:mod:`cell.cycle`: the motion executor,
the recorder, the fault injector) and drives the state machine (:mod:`cell.state_machine`),
whose table binds each state to its phase handler (:mod:`cell.cycle.phases`); a handler does
the state's work and returns the trigger to pull.

Outputs in the run folder: ``events.jsonl`` (every transition: sim time, state, part, data),
``summary.json``, ``strip.png`` (camera 1's genuine frame and camera 2's frames for the first
parts) and the learner's SQLite memory (unless ``--memory`` puts it elsewhere).

The summary's figures: ``median_cycle_s`` and ``cycle_s_median`` (by reorientation kind, "0",
"90", "180" degrees of face change from ground truth) are over *cycles*, one per attempt:
perceive, plan, pick, transfer, place and camera 2's verdict, in simulated seconds;
``planning_ms_median`` is per planner call (wall clock; ``planning_cpu_ms_median`` on CPU time);
``window_accuracy`` is the true success rate over the last 100 parts after each part;
``executed_over_planned`` is, per attempt, the cycle time over its plan's planned duration (the
plan is the whole cycle's motion: from the arm's configuration at planning to the pick, the
place and back to the start pose, a regrasp's second leg added; retries, recoveries and waits
are what it does not contain); ``cycle_breakdown_s`` says where the cycles' seconds go (mean per
cycle: each motion kind, ``regrasp_*`` a regrasp's second leg, ``retry_*`` and ``recovery_*``
motions the plan did not contain, ``grip`` the tool closing, ``wait`` the rest);
``phase_sim_s`` is the sim time spent in each state.
Scored on ground truth only: ``execution_success`` (of the attempts whose commanded rotation was
right, the share where the part ended right; an aborted attempt ends wrong), ``parts_lost``
(parts neither in the reject bin nor taken away when their cycle ended), ``by_part`` (per part
id: parts, placements, successes, failure reasons); ``verdict_ms_median`` is the wall time of
one camera 2 verdict call.

Experiments hook in through :attr:`CellRun.between_parts` (called before each part arrives and
once after the last), and swap the motion executor (``CellRun(..., motion=...)``).

Fault injection (tests only, ``RunOptions.faults``, :mod:`cell.cycle.faults`):
``drop_in_transfer`` (the vacuum fails half way through the transfer of the given parts) and
``obstacle_in_transfer`` (a fixed block appears across the transfer; the arm hits it, the
tracking watch aborts, the recovery removes it).

Realness: parts are spawned once (random stable face, random yaw) and then move only by physics;
the arm moves only by planned trajectories through the motors; the suction attaches only on real
contact; the verdict comes from camera 2's image. Ground truth is read only to spawn parts, to
wait for them to come to rest, and to score (``truth`` fields in the events, ``true_*`` in the
summary).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cell.cycle.context import PartContext
from cell.cycle.env import FEEDBACK, CycleEnv
from cell.cycle.locate import PartLocator
from cell.cycle.motion import PlannedMotionExecutor
from cell.cycle.phases import placement_allowed
from cell.cycle.ports import FaultInjector, MotionExecutor, NullFaultInjector
from cell.cycle.recorder import RunRecorder
from cell.exceptions import CellConfigError
from cell.layout import CellConfig, load_cell_config
from cell.services import check_service_names
from cell.state_machine import make_cell_machine

__all__ = ["CellRun", "RunOptions", "run_cell"]

EMPTY_FRAMES = 4  # empty-scene frames per camera for the backgrounds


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
        record: Also write the run as a Rerun recording to this ``.rrd`` file
            (:mod:`cell.viz`; needs the optional extra ``[viz]``); ``None``: no recording.
        resume: Go on with the run in ``out`` where it stopped (:mod:`cell.resume`): its
            checkpoint must exist and name the same seed, layout, arm, services and memory;
            ``parts`` is the whole run's.
        feedback: Camera 2's feedback to the learner: "recognise" (whose target face is up,
            :meth:`perception.validation.Validator.recognise`) or "verdict" (yes or no on the
            decided part type, :meth:`perception.validation.Validator.judge`); ``None``:
            "recognise".

    Raises:
        CellConfigError: An unknown ``feedback``.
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
    feedback: str | None = None
    record: Path | None = None
    # Start-up check that the arm reaches every station of the layout (the reach map of
    # `cell arm check`); off only where a test needs a run whose station is out of reach.
    check_reach: bool = True
    resume: bool = False

    def __post_init__(self) -> None:
        if self.feedback is not None and self.feedback not in FEEDBACK:
            raise CellConfigError(
                "unknown camera 2 feedback",
                field="RunOptions.feedback",
                value=self.feedback,
                choices=FEEDBACK,
            )


class CellRun:
    """One run of the cell.

    Wiring only: it builds the world, the arm's model, planner and controller, the services
    and the ports, and drives the state machine, whose table binds each state to its phase
    handler (:mod:`cell.cycle.phases`).

    Args:
        config: The cell layout.
        options: The run options.
        motion: Builds the motion executor from the run (``motion(run)``); default: the real
            one (:class:`cell.cycle.motion.PlannedMotionExecutor`). Experiments pass the
            placed mode's (:class:`cell.experiments.placed.PlacedMotionExecutor`).
        faults: Builds the fault injector from the run (``faults(run)``, after the recorder);
            default: ``options.faults``' scripted one, or none.

    Raises:
        CellConfigError: Bad arm path, service names or lighting mode; a resume without a
            run to resume, or with other settings than the run's.
    """

    def __init__(
        self,
        config: CellConfig,
        options: RunOptions,
        motion: Callable[[CellRun], MotionExecutor] | None = None,
        faults: Callable[[CellRun], FaultInjector] | None = None,
    ) -> None:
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

        if options.record is not None:
            from cell.viz import require_rerun

            require_rerun()  # before the world is built: a missing extra fails at once
        if options.lighting is not None:
            config = config.with_lighting(options.lighting)
        self.config = config
        self.options = options
        # Two streams: what arrives (part, face, yaw) must not depend on how many frames the
        # cell happened to render (sensor noise), so runs of one seed see the same parts.
        self.rng = np.random.default_rng([options.seed, 0])
        self.sensor_rng = np.random.default_rng([options.seed, 1])
        self.out = Path(options.out)
        memory = Path(options.memory) if options.memory else self.out / "memory.sqlite"
        arm_name = options.arm if options.arm is not None else config.resolve_arm_config()
        from cell import resume

        check_service_names(config, options)
        self.identity = resume.run_identity(options, config, str(arm_name), memory)
        self.checkpoint = (
            resume.load_checkpoint(self.out, self.identity) if options.resume else None
        )
        if self.checkpoint is not None and self.checkpoint.parts_done > options.parts:
            raise CellConfigError(
                f"the run has done {self.checkpoint.parts_done} parts already; --parts is the "
                "whole run's",
                field="--parts",
                value=options.parts,
            )
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise CellConfigError(
                f"cannot create the run folder ({error.strerror})",
                field="--out",
                value=str(self.out),
            ) from None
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
        if options.check_reach:
            self._check_reach(arm_name)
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
            limits=self.limits,
        )
        from cell.parts import parts_dir

        available = [i for i in part_ids() if (parts_dir() / i / "meta.json").is_file()]
        self.part_types = list(options.part_ids or available)
        if not self.part_types:
            raise CellConfigError("no generated parts; run `cell parts generate`")
        self.metas = {pid: load_part_meta(pid) for pid in self.part_types}
        # The catalogue's declared shape class (regular prisms and their sides) for the planner.
        self.prism_sides = {
            pid: int(m.shape["sides"]) for pid, m in self.metas.items() if m.shape_kind == "prism"
        }
        self.perception = make_perception(options.perception or config.cycle.perception)
        self._fit_backgrounds()
        self.learner = make_learning(
            options.learning or config.cycle.learning,
            self.perception,
            self.targets_info,
            memory,
        )
        self.memory_path = memory
        earlier: list[dict] = []
        cut = 0
        if self.checkpoint is not None:
            earlier, cut = resume.read_part_records(
                self.out / "events.jsonl", self.checkpoint.events_bytes
            )
        self.recorder = recorder = RunRecorder(
            self.out,
            lambda: self.world.sim_time,
            lambda: self.machine.state,
            lambda: self.part.index if self.part is not None else None,
            resume_at=self.checkpoint.events_bytes if self.checkpoint is not None else None,
        )
        self.locator = PartLocator(self.world, config, self.perception, self.validator, recorder)
        self.locator.fit_overview(EMPTY_FRAMES)  # the arm at home, as the station cameras'
        if faults is not None:
            self.faults: FaultInjector = faults(self)
        elif options.faults:
            from cell.cycle.faults import ScriptedFaultInjector

            self.faults = ScriptedFaultInjector(options.faults, self.world, self.model, recorder)
        else:
            self.faults = NullFaultInjector()
        self.learner = self.faults.wrap_learner(self.learner)
        if motion is None:
            self.motion: MotionExecutor = PlannedMotionExecutor(
                self.world, config, self.model, self.limits, self.planner, self.controller,
                self.tool, self.locator, recorder, self.faults, ik=self.ik,
                collision=self.collision, prism_sides=self.prism_sides,
            )  # fmt: skip
        else:
            self.motion = motion(self)
        self.env = CycleEnv(
            config=config,
            world=self.world,
            perception=self.perception,
            learner=self.learner,
            validator=self.validator,
            locator=self.locator,
            motion=self.motion,
            recorder=recorder,
            rng=self.rng,
            part_types=self.part_types,
            metas=self.metas,
            parts=options.parts,
            feedback=options.feedback or "recognise",
            faults=self.faults,
        )
        # Experiments' hooks, ``hook(run, parts_done)``: before each part arrives and once
        # after the last one (converge pauses learning and evaluates there).
        self.between_parts: list[Callable[[CellRun, int], None]] = []
        # Called at every state boundary, before the state's handler runs (``hook(run)``): the
        # operator page (:mod:`cell.serve`) holds the cell there while paused and steps it one
        # state at a time. A hook that sets ``stop_requested`` ends the loop before that state
        # (the summary is still written, of the parts done).
        self.between_states: list[Callable[[CellRun], None]] = []
        self.stop_requested = False
        self.phase_sim_s: dict[str, float] = {}  # sim time spent in each state's handler [s]
        self.machine = make_cell_machine(self, [recorder.transition])
        self.fault: str | None = None
        self.recording = None
        if options.record is not None:
            from cell.viz.rerun_recording import RerunRecording

            # A second recording of the same events (the recorder hands it every event line)
            # and of every executed trajectory (the controller's trace).
            self.recording = RerunRecording(self, Path(options.record))
            recorder.observers.append(self.recording)
        self.resumes = list(self.checkpoint.resumes) if self.checkpoint is not None else []
        if self.checkpoint is not None:
            self._resume(earlier, cut)

    def _resume(self, earlier: list[dict], cut: int) -> None:
        from cell import resume

        resume.resume_run(self, earlier, cut)

    def _checkpoint(self) -> None:
        from cell import resume

        resume.checkpoint_run(self)

    # ------------------------------------------------------------------ set-up
    def _check_reach(self, arm_name: object) -> None:
        from cell.run_setup import check_reach

        check_reach(self, arm_name)

    def _fit_backgrounds(self) -> None:
        from cell.run_setup import fit_backgrounds

        fit_backgrounds(self)

    # ------------------------------------------------------------------ guards

    def hypotheses_left(self) -> bool:
        part = self.part
        if not placement_allowed(part, self.config.cycle.max_attempts):
            return False
        try:
            return self.learner.decide(part.observation, part.excluded) is not None
        except Exception:  # noqa: BLE001 - decide says so again, as a service_error
            return True

    def grip_retry_left(self) -> bool:
        # on_pick has counted the miss, so a miss goes to the recovery (which looks at the part
        # afresh): retrying the same grasp missed again for the same geometric reason whenever
        # it was tried (seed 3, part 0: "face normal 30 deg off the cup axis" twice).
        return self.part.grip_retries < 1

    # A part only the overview camera sees lies off the stations: the reject bins it.
    def dropped_part_visible(self) -> bool:
        return self.locator.find_at_station() is not None and self.part.recoveries < 2

    def part_visible(self) -> bool:
        return (
            self.part is not None
            and self.part.recoveries < 2
            and self.locator.find_at_station() is not None
        )

    def attempts_left(self) -> bool:
        return placement_allowed(self.part, self.config.cycle.max_attempts)

    def stop_safely(self) -> None:
        """Fault: release the tool, hold the arm where it is, stop the belt."""
        self.tool.release()
        self.world.stop_belt()
        self.controller.hold(self.world.joint_state().q)

    # ------------------------------------------------------------------ the loop

    @property
    def part(self) -> PartContext | None:
        return self.env.part

    @property
    def parts_done(self) -> int:
        return self.env.parts_done

    @property
    def records(self) -> list[dict]:
        return self.recorder.records

    def run(self) -> dict:
        """Process every part; returns the summary (also written to ``summary.json``)."""
        self.t0 = time.perf_counter()
        self.cpu0 = time.process_time()
        self.recorder.t0 = self.t0
        bar = None
        if self.options.progress:
            from tqdm import tqdm

            bar = tqdm(total=self.options.parts, unit="part", desc="cell run")
        env, machine = self.env, self.machine
        try:
            while not machine.is_terminal:
                for gate in self.between_states:
                    gate(self)
                if self.stop_requested:
                    break
                done = env.parts_done
                state, t_state = machine.state, self.world.sim_time
                try:
                    if machine.state == "await_part":
                        self._checkpoint()
                        for hook in self.between_parts:
                            hook(self, env.parts_done)
                    trigger = machine.handler()(env, env.part)
                except Exception as error:  # noqa: BLE001 - every failure ends in fault
                    self.fault = f"{type(error).__name__}: {error}"
                    machine.fail(error)
                    break
                spent = self.world.sim_time - t_state
                self.phase_sim_s[state] = self.phase_sim_s.get(state, 0.0) + spent
                if bar is not None and env.parts_done > done:
                    accuracy = self.recorder.window_accuracy[-1]
                    bar.set_postfix(accuracy=f"{accuracy:.2f}", refresh=False)
                    bar.update(env.parts_done - done)
                machine.trigger(trigger)
        finally:
            if bar is not None:
                bar.close()
        summary = self.summary()
        self.recorder.write_summary(summary)
        self.recorder.write_strip()
        self.recorder.close()
        return summary

    def summary(self) -> dict:
        from cell.run_summary import run_summary

        return run_summary(self)

    def close(self) -> None:
        if self.recording is not None:
            self.recording.close()
        self.learner.close()
        self.world.close()
        self.collision.close()


def run_cell(config_path=None, **kwargs) -> dict:
    """Load the layout, run the cell with ``RunOptions(**kwargs)``, return the summary."""
    config = load_cell_config(config_path)
    run = CellRun(config, RunOptions(**kwargs))
    try:
        return run.run()
    finally:
        run.close()
