"""The cycle's phase handlers in milliseconds: fake ports (motion executor, recorder), a fake
learner, no simulator. The real ports run in tests/test_run_e2e.py."""

from types import SimpleNamespace

import numpy as np
import pytest

from cell.cycle.context import PartContext, Where
from cell.cycle.env import CycleEnv
from cell.cycle.motion import PartDroppedError, PlannedMotionExecutor
from cell.cycle.phases import (
    on_clear,
    on_decide,
    on_learn,
    on_pick,
    on_place,
    on_plan,
    on_recover,
    on_reject,
    on_transfer,
)
from cell.cycle.phases.validate import camera2_verdict
from cell.cycle.ports import MotionResult, MotionStatus, PlanOutcome, RemoveOutcome
from cell.exceptions import CellConfigError, TrackingError


class FakeRecorder:
    def __init__(self):
        self.events = []
        self.done = []

    def event(self, kind, **data):
        self.events.append((kind, data))

    def cycle(self, part, kind, cycle_s, trajectory_s=0.0, breakdown=None):
        self.events.append(("cycle", {"kind": kind}))

    def part_done(self, part, outcome, lost=False):
        self.done.append((part.index, outcome))
        return {"part": part.index, "outcome": outcome, "lost": lost}

    def placement(self, part, ended_right, reason):
        if part.decided_right is not None:
            self.events.append(("placement", {"ended_right": ended_right, "reason": reason}))
            part.decided_right = None

    def verdict_time(self, ms):
        pass

    def kinds(self):
        return [k for k, _ in self.events]


class FakeMotion:
    """Returns scripted results; counts the calls."""

    labels = {}
    trajectory_s = 0.0
    motion_s = {}

    def __init__(self, **results):
        self.results = results
        self.calls = []

    def _next(self, name, part):
        self.calls.append(name)
        value = self.results[name]
        return value.pop(0) if isinstance(value, list) else value

    def plan(self, part):
        return self._next("plan", part)

    def pick(self, part):
        return self._next("pick", part)

    def transfer(self, part):
        return self._next("transfer", part)

    def place(self, part):
        return self._next("place", part)

    def remove(self, part, reason):
        return self._next("remove", part)

    def recover(self):
        self.calls.append("recover")

    def part_done(self, part):
        self.calls.append("part_done")


class FakeLearner:
    memory_digest = "digest"

    def __init__(self, decision=None):
        self.decision = decision
        self.feedbacks = []

    def decide(self, observation, excluded):
        return self.decision

    def feedback(self, observation, decision, success, verdict):
        self.feedbacks.append(success)


def _locator(**fields):
    """A locator that knows nothing (the phases tell it where the part was last known)."""
    noop = lambda *a, **k: None  # noqa: E731
    base = dict(absorb_debris=noop, note=noop, note_estimate=noop, forget=noop, last_known=None)
    return SimpleNamespace(**{**base, **fields})


def _env(motion=None, learner=None, max_attempts=3):
    config = SimpleNamespace(
        cycle=SimpleNamespace(max_attempts=max_attempts),
        reject_bin=SimpleNamespace(xy=(0.0, 0.5), size_xyz=(0.2, 0.2, 0.1)),
    )
    world = SimpleNamespace(parts=[], sim_time=0.0)
    return CycleEnv(
        config=config, world=world, perception=None, learner=learner or FakeLearner(),
        validator=None, locator=_locator(),
        motion=motion or FakeMotion(), recorder=FakeRecorder(), rng=None, part_types=[],
        metas={}, parts=1,
    )  # fmt: skip


def _decision(hypothesis=7):
    from learning.rotation import Decision

    return Decision("WP1.1", hypothesis, np.eye(3), "memory", face_key=1, score=0.5)


def test_the_part_context_declares_every_field():
    part = PartContext(0)
    assert part.where is Where.CAMERA1 and part.excluded == [] and part.truth_outcome is None
    with pytest.raises(AttributeError):
        part.t_attempt_typo = 1.0  # slots: nothing is added at run time
    assert PartContext(1).excluded is not part.excluded
    assert Where.of_camera("camera2") is Where.CAMERA2


def test_run_options_name_a_bad_feedback():
    from cell.run import RunOptions

    assert RunOptions(feedback="verdict").feedback == "verdict"
    assert RunOptions().feedback is None
    with pytest.raises(CellConfigError) as info:
        RunOptions(feedback="maybe")
    assert info.value.field == "RunOptions.feedback"
    assert "recognise" in str(info.value) and "maybe" in str(info.value)


def test_camera2_feedback_follows_the_option():
    from perception.validation import Verdict

    # Camera 2 saw another type's target face up, turned: a hint in "recognise" mode.
    seen = Verdict(False, 0.72, 0.3, 0.95, 90.0, "turned", part_type="WP1.2")
    validator = SimpleNamespace(recognise=lambda t, f: seen)
    env = _env()
    env.validator = validator
    assert camera2_verdict(env, "WP1.1", None) == seen
    env.feedback = "verdict"
    bare = camera2_verdict(env, "WP1.1", None)
    # The seed's yes/no: the same answer, none of the hints.
    assert bare.success is False and bare.score == 0.3
    assert bare.part_type == "" and bare.yaw_offset_deg == 0.0 and not bare.no_target_up
    assert bare.best_any_yaw == bare.score  # no "target up at another yaw" left to read


def test_an_infeasible_plan_excludes_the_hypothesis():
    env = _env(FakeMotion(plan=PlanOutcome(None, 12.0, 10.0, {"leg": ["no IK"]})))
    part = PartContext(0, decision=_decision(7))
    assert on_plan(env, part) == "infeasible"
    assert part.excluded == [7] and part.planning_ms == [12.0] and part.planning_cpu_ms == [10.0]
    assert env.recorder.events[-1] == (
        "infeasible",
        {"hypothesis": 7, "reasons": {"leg": ["no IK"]}},
    )
    assert part.plan is None


def test_a_plan_adds_its_duration_and_labels_the_event():
    plan = SimpleNamespace(duration=2.5, planning_time=0.02, needs_regrasp=False,
                           grasp=SimpleNamespace(face="+z"))  # fmt: skip
    motion = FakeMotion(plan=PlanOutcome(plan, None, None))
    motion.labels = {"motion": "placed"}
    env = _env(motion)
    part = PartContext(0, decision=_decision(), attempt_planned_s=1.0, planned_s=4.0)
    assert on_plan(env, part) == "planned"
    assert part.plan is plan and part.planned_s == 6.5 and part.attempt_planned_s == 3.5
    assert part.planning_ms == []  # the executor said nothing was planned (placed mode)
    kind, data = env.recorder.events[-1]
    assert kind == "planned" and data["motion"] == "placed" and data["grasp"] == "+z"


def test_a_missed_grip_is_retried_once_then_the_part_is_lost():
    env = _env(FakeMotion(pick=MotionResult(MotionStatus.MISSED)))
    part = PartContext(0)
    assert on_pick(env, part) == "missed" and part.where is Where.CAMERA1
    assert on_pick(env, part) == "missed" and part.where is Where.LOST
    assert part.grip_retries == 2


@pytest.mark.parametrize(
    ("status", "trigger"),
    [(MotionStatus.DONE, "gripped"), (MotionStatus.ABORTED, "tracking_lost")],
)
def test_pick_triggers(status, trigger):
    part = PartContext(0)
    assert on_pick(_env(FakeMotion(pick=MotionResult(status))), part) == trigger
    assert (part.where is Where.LOST) == (status is MotionStatus.ABORTED)


def test_a_drop_in_transfer_counts_a_recovery_and_records_the_memory():
    env = _env(FakeMotion(transfer=MotionResult(MotionStatus.DROPPED, "lost 12 steps in")))
    part = PartContext(0)
    assert on_transfer(env, part) == "dropped"
    assert part.recoveries == 1 and part.where is Where.LOST
    assert env.recorder.events == [("dropped", {"reason": "lost 12 steps in", "memory": "digest"})]
    env = _env(FakeMotion(transfer=MotionResult(MotionStatus.ABORTED)))
    assert on_transfer(env, PartContext(0)) == "tracking_lost" and env.recorder.events == []


def test_place_marks_the_part_placed_or_lost():
    part = PartContext(0)
    assert on_place(_env(FakeMotion(place=MotionResult(MotionStatus.DONE))), part) == "placed"
    assert part.where is Where.PLACED
    env = _env(FakeMotion(place=MotionResult(MotionStatus.DROPPED, "gone")))
    assert on_place(env, part) == "tracking_lost" and part.where is Where.LOST
    assert env.recorder.kinds() == ["dropped"]


def test_decide_stops_at_the_budget_and_when_no_hypothesis_is_left():
    env = _env(learner=FakeLearner(_decision(3)), max_attempts=2)
    part = PartContext(0, attempts=1)
    assert on_decide(env, part) == "decided" and part.decision.hypothesis == 3
    part.attempts = 2
    assert on_decide(env, part) == "give_up" and "2 attempts" in part.reject_reason
    assert on_decide(_env(learner=FakeLearner(None)), PartContext(0)) == "give_up"


def test_learning_skips_a_part_that_left_the_station():
    learner = FakeLearner()
    env = _env(learner=learner)
    verdict = SimpleNamespace(success=False)
    part = PartContext(0, on_station=False, verdict=verdict, excluded=[1])
    assert on_learn(env, part) == "failed"
    assert learner.feedbacks == [] and part.where is Where.LOST
    part = PartContext(0, on_station=True, verdict=verdict, excluded=[1], grip_retries=1)
    assert on_learn(env, part) == "failed"
    assert learner.feedbacks == [False] and part.excluded == [] and part.grip_retries == 0
    part = PartContext(0, on_station=True, verdict=SimpleNamespace(success=True))
    assert on_learn(env, part) == "succeeded" and learner.feedbacks == [False, True]


def test_clear_and_reject_finish_the_part_unless_tracking_was_lost():
    motion = FakeMotion(remove=[RemoveOutcome(False, aborted=True), RemoveOutcome(True)])
    env = _env(motion)
    part = PartContext(0)
    assert on_clear(env, part) == "tracking_lost" and env.parts_done == 0
    assert on_clear(env, part) == "cleared" and env.parts_done == 1
    assert env.recorder.done == [(0, "success")] and motion.calls[-1] == "part_done"
    env = _env(FakeMotion(remove=RemoveOutcome(False, seen_by="camera1")))
    part = PartContext(1, reject_reason="camera 2 said no 6 times")
    assert on_reject(env, part) == "rejected" and env.recorder.done == [(1, "reject")]
    kind, data = env.recorder.events[0]
    assert kind == "rejected" and data["reason"] == "camera 2 said no 6 times"
    assert data["seen_by"] == "camera1" and not data["into_bin"]


def test_recover_goes_through_the_executor():
    motion = FakeMotion()
    part = PartContext(0)
    assert on_recover(_env(motion), part) == "recovered"
    assert motion.calls == ["recover"] and part.recoveries == 1


# ---------------------------------------------------------------------- execute_motions


class FakeController:
    def __init__(self, fail_at=None, error=None):
        self.fail_at, self.error, self.run = fail_at, error, []

    def execute(self, trajectory, watch=None):
        self.run.append(trajectory)
        if len(self.run) == self.fail_at:
            raise self.error
        if watch is not None:
            watch(1)


class FakeTool:
    def __init__(self, grips=True):
        self.grips, self.holding, self.actions = grips, False, []

    def grip(self, candidates):
        self.actions.append("grip")
        self.holding = self.grips
        return SimpleNamespace(success=self.grips, distance=0.0, reason="" if self.grips else "no")

    def release(self):
        self.actions.append("release")
        self.holding = False


def _executor(controller, tool, recorder):
    q_home = np.zeros(2)
    world = SimpleNamespace(
        parts=[5], joint_state=lambda: SimpleNamespace(q=q_home), wait=lambda s: None, sim_time=0.0
    )
    model = SimpleNamespace(q_min=-np.ones(2), q_max=np.ones(2), q_home=q_home)
    return PlannedMotionExecutor(world, None, model, None, None, controller, tool, None, recorder)


def _m(kind, action=None):
    return SimpleNamespace(kind=kind, trajectory=kind, tool_action=action)


def test_execute_motions_switches_the_tool_at_each_motions_end():
    tool, rec = FakeTool(), FakeRecorder()
    ex = _executor(FakeController(), tool, rec)
    out = ex.execute_motions([_m("approach"), _m("grasp", "attach"), _m("place", "detach")])
    assert out.status is MotionStatus.DONE and out.grip.success
    assert tool.actions == ["grip", "release"]


def test_execute_motions_stops_at_a_missed_grip():
    controller, tool = FakeController(), FakeTool(grips=False)
    ex = _executor(controller, tool, FakeRecorder())
    out = ex.execute_motions([_m("grasp", "attach"), _m("lift")])
    assert out.status is MotionStatus.MISSED and controller.run == ["grasp"]


def test_execute_motions_turns_a_lost_track_into_an_abort_event():
    error = TrackingError("hit", error=0.2, time=0.1, contacts=[(3, 4)])
    rec = FakeRecorder()
    ex = _executor(FakeController(fail_at=2, error=error), FakeTool(), rec)
    out = ex.execute_motions([_m("approach"), _m("transfer"), _m("place")])
    assert out.status is MotionStatus.ABORTED
    assert rec.events == [("tracking_error", {"error": 0.2, "contacts": [(3, 4)]})]
    rec.events.clear()
    ex.controller = FakeController(fail_at=1, error=error)
    assert ex.execute_motions([_m("x")], contacts=False).status is MotionStatus.ABORTED
    assert rec.events == [("tracking_error", {"error": 0.2})]


def test_execute_motions_notices_a_drop_only_where_watched():
    tool = FakeTool()
    ex = _executor(FakeController(), tool, FakeRecorder())
    # Not holding anything, unwatched: nothing to notice.
    assert ex.execute_motions([_m("approach")]).status is MotionStatus.DONE
    out = ex.execute_motions([_m("lift")], watched=lambda m: True)
    assert out.status is MotionStatus.DROPPED and "lost" in out.reason
    assert tool.actions[-1] == "release"
    assert issubclass(PartDroppedError, Exception)


def _placed_part(goal_height):
    """A part placed with its commanded goal (its z extent ``goal_height`` up)."""
    extents = np.array([0.06, 0.04, goal_height])
    observation = SimpleNamespace(estimate=SimpleNamespace(extents_xyz=extents))
    plan = SimpleNamespace(T_world_part_goal=np.eye(4))
    return PartContext(0, observation=observation, plan=plan, where=Where.PLACED, on_station=True)


@pytest.mark.parametrize(("top_z", "dead_reckoned"), [(0.13, True), (0.15, False)])
def test_dead_reckoning_only_where_camera_2_sees_the_commanded_height(top_z, dead_reckoned):
    from cell.cycle.phases import on_perceive

    T = np.eye(4)
    T[:3, 3] = [0.35, 0.2, 0.12]
    measured = SimpleNamespace(T_world_part=T, top_z=top_z, pixel_centroid=(1.0, 2.0))
    fresh = SimpleNamespace(estimate=SimpleNamespace(T_world_part=T, extents_xyz=np.ones(3)))
    env = _env()
    env.config.place = SimpleNamespace(top_z=0.11)
    env.world.sim_time = 3.0
    hints = []

    def locate(cam, frame, R_world_part_expected=None):
        hints.append(R_world_part_expected)
        return measured

    seen = lambda: ("camera2", "frame", measured)  # noqa: E731
    env.locator = _locator(locate=locate, find=seen, find_at_station=seen)
    env.perception = SimpleNamespace(observe=lambda frames, camera: fresh)
    part = _placed_part(0.02)
    assert on_perceive(env, part) == "perceived"
    assert part.t_attempt == 3.0
    # Camera 2's box is fitted in the frame the part was commanded to (a triangle's outline
    # fits three boxes, with centres up to 10 mm apart).
    assert hints and hints[0] is not None and np.allclose(hints[0], np.eye(3))
    if dead_reckoned:
        assert part.where is Where.CAMERA2 and part.observation is not fresh
        assert part.estimate.top_z == pytest.approx(0.13)
        assert env.recorder.kinds() == ["located"]
    else:
        # 4 cm up instead of 2: it tipped; seen afresh, as a new observation.
        assert part.observation is fresh and part.where is Where.CAMERA2
        assert env.recorder.kinds() == ["dead_reckoning_refused", "located"]


def test_home_lifts_first_when_the_planner_finds_home_blocked_and_holds_when_all_is():
    from kinematics.exceptions import NoFeasiblePlanError

    class Planner:
        def __init__(self, blocked):
            self.blocked, self.calls = blocked, 0

        def plan_to_home(self, q):
            self.calls += 1
            if self.calls <= self.blocked:
                raise NoFeasiblePlanError("the motion home collides", {"home": ["collides"]})
            return _m("home")

    class LiftTrajectory(str):
        q = [np.full(2, 0.5)]  # where the lift ends

    controller, rec = FakeController(), FakeRecorder()
    ex = _executor(controller, FakeTool(), rec)
    ex.q = lambda: np.ones(2)  # away from home
    ex.planner = Planner(blocked=1)
    lift = SimpleNamespace(kind="lift", trajectory=LiftTrajectory("lift"), tool_action=None)
    ex.checked = SimpleNamespace(straight_up=lambda q: lift)
    assert ex.home().status is MotionStatus.DONE
    # Planned whole before anything moves: home from where the lift ends.
    assert controller.run == ["lift", "home"] and ex.planner.calls == 2
    controller.run.clear()
    ex.planner = Planner(blocked=5)
    ex.checked = SimpleNamespace(straight_up=lambda q: None)
    out = ex.home()
    assert out.status is MotionStatus.ABORTED and controller.run == []  # no bare joint move
    assert rec.kinds() == ["home_blocked"]


def test_cycle_breakdown_is_the_attempts_share_and_the_rest_is_waiting():
    from cell.cycle.phases.validate import cycle_breakdown

    before = {"approach": 1.0, "return": 2.0}
    now = {"approach": 1.5, "return": 2.75, "transfer": 1.0, "grip": 0.0}
    out = cycle_breakdown(now, before, 2.5)
    # Only what moved in this attempt, by kind; the cycle's remaining seconds are waits.
    assert out == {"approach": 0.5, "return": 0.75, "transfer": 1.0, "wait": 0.25}
    assert cycle_breakdown(now, now, 0.5) == {"wait": 0.5}


class _BinWorld:
    """Bodies at fixed positions (the bin of ``_env`` is at (0, 0.5), 0.2 x 0.2 x 0.1 m)."""

    def __init__(self, poses):
        self.poses = dict(poses)
        self.parts = list(self.poses)
        self.sim_time = 0.0

    def part_pose(self, body):
        return np.asarray(self.poses[body], float), np.array([0.0, 0.0, 0.0, 1.0])

    def remove_part(self, body):
        self.parts.remove(body)


def test_a_part_end_empties_the_bin_of_debris_binned_before():
    env = _env(FakeMotion(remove=RemoveOutcome(True)))
    # 1: this part, on the table (lost); 2: debris binned earlier, in the bin; 3: debris on
    # the table; 4: above the bin, higher than its rim (not in it).
    env.world = _BinWorld({1: (0.4, 0.0, 0.02), 2: (0.02, 0.48, 0.02), 3: (0.3, 0.2, 0.02),
                           4: (0.0, 0.5, 0.15)})  # fmt: skip
    assert on_reject(env, PartContext(0, body=1)) == "rejected"
    assert env.recorder.done == [(0, "reject")]
    assert env.world.parts == [1, 3, 4]  # only what lies in the bin (below its rim) left
    lost = [d for k, d in env.recorder.events if k == "part_lost"]
    assert len(lost) == 1 and np.allclose(lost[0]["truth_xyz"], env.world.poses[1])
