"""The reject and the recovery look for the part meant, not any part (cell/cycle/locate.py:
``LastKnown``, ``PartLocator.find``; cell/cycle/removal.py): a part the cell lost before may lie
in a camera's view, and binning it instead would count the part meant as cleared."""

import json
from types import SimpleNamespace

import numpy as np

from cell.cycle.context import PartContext
from cell.cycle.locate import DROP_TOL_M, LastKnown, PartLocator
from cell.cycle.motion import PlannedMotionExecutor
from cell.cycle.ports import NullFaultInjector


class _Recorder:
    def __init__(self):
        self.events = []

    def event(self, kind, **data):
        self.events.append((kind, data))


def _estimate(x, y, extents=(0.06, 0.04, 0.03)):
    T = np.eye(4)
    T[:3, 3] = [x, y, 0.02]
    return SimpleNamespace(T_world_part=T, extents_xyz=np.asarray(extents, float))


def test_a_part_far_from_where_it_was_last_known_or_of_another_size_is_not_it():
    known = LastKnown((0.35, 0.20), 0.10, (0.06, 0.04, 0.03))
    assert known.mismatch(_estimate(0.40, 0.22)) is None
    # The box's sides in another order are the same part (another yaw).
    assert known.mismatch(_estimate(0.40, 0.22, (0.03, 0.06, 0.04))) is None
    assert "from where the part was last known" in known.mismatch(_estimate(0.35, -0.10))
    assert "footprint" in known.mismatch(_estimate(0.36, 0.20, (0.12, 0.04, 0.03)))
    # A short side may come out shorter (an edge hidden), never a long one.
    assert known.mismatch(_estimate(0.36, 0.20, (0.06, 0.018, 0.15))) is None
    assert "footprint" in known.mismatch(_estimate(0.36, 0.20, (0.01, 0.01, 0.03)))
    # The height is not compared (on the pedestal, a camera measures it down to the table).
    assert known.mismatch(_estimate(0.36, 0.20, (0.06, 0.04, 0.15))) is None
    assert LastKnown((0.35, 0.20), 0.10).mismatch(_estimate(0.36, 0.2, (0.2, 0.2, 0.2))) is None


def _locator(seen):
    """A locator over fake cameras: ``seen`` maps each camera to the part it would report."""
    config = SimpleNamespace(
        camera1=SimpleNamespace(name="camera1"),
        camera2=SimpleNamespace(name="camera2"),
        reject_bin=SimpleNamespace(xy=(0, 0.4), size_xyz=(0.2, 0.2, 0.08)),
    )
    world = SimpleNamespace(steps=0, render=lambda spec: spec.name)

    class Perception:
        def locate(self, camera, frame, yaw_hint_rad=None):
            from perception.pose import NoPartFoundError

            if seen.get(camera) is None:
                raise NoPartFoundError("nothing there")
            return seen[camera]

    return PartLocator(world, config, Perception(), None, _Recorder()), world


def test_the_search_passes_over_another_part_and_finds_the_one_meant():
    debris, meant = _estimate(0.35, 0.20), _estimate(0.45, -0.30)
    locator, world = _locator({"camera2": debris, "camera1": meant})
    assert locator.find()[0] == "camera2"  # nothing known yet: any part
    locator.note((0.45, -0.29), 0.10, meant.extents_xyz)
    name, _, estimate = locator.find()
    assert name == "camera1" and estimate is meant
    assert [k for k, _ in locator.recorder.events] == ["wrong_part_seen"]
    # Only the other part in view: no part found (rather than the wrong one).
    locator, world = _locator({"camera2": debris})
    locator.note((0.45, -0.29), 0.10)
    assert locator.find() is None
    locator.forget()
    world.steps += 1
    assert locator.find()[2] is debris


class _Planner:
    def __init__(self):
        from kinematics.reorient.options import PlannerOptions

        self.options = PlannerOptions()
        self.rejects = []

    def plan_reject(self, estimate, *args, **kwargs):
        from kinematics.exceptions import NoFeasiblePlanError

        self.rejects.append(estimate)
        raise NoFeasiblePlanError("no feasible reject plan", {})


def test_the_reject_never_bins_another_part_in_place_of_the_one_meant():
    debris = _estimate(0.35, 0.20)
    locator, _ = _locator({"camera2": debris})
    ex, planner, rec = _executor(locator)
    part = PartContext(7, observation=object(), estimate=_estimate(0.45, -0.30))
    locator.note_estimate(part.estimate, DROP_TOL_M)
    outcome = ex.remove(part, "reject")
    # The part meant is not found: not cleared, said where it was lost.
    assert not outcome.into_bin and outcome.left_in_view
    assert "wrong_part_seen" in [k for k, _ in locator.recorder.events]
    assert [k for k, _ in rec.events][0] == "part_not_found"
    # The other part is only ever tried as debris (for the bin), on its own record.
    # (as itself, or its box cut for a grasp off its top's centre: on its footprint)
    xy = debris.T_world_part[:2, 3]
    assert planner.rejects and all(
        e is debris or np.hypot(*(e.T_world_part[:2, 3] - xy)) < 0.03 for e in planner.rejects
    )
    assert any(e is debris for e in planner.rejects)
    assert [k for k, _ in rec.events][-1] == "debris_binned"


def _executor(locator):
    q = np.zeros(2)
    world = SimpleNamespace(joint_state=lambda: SimpleNamespace(q=q), belt_position=1.0,
                            belt_length=1.0, steps=0, render=lambda spec: spec.name)  # fmt: skip
    model = SimpleNamespace(q_min=-np.ones(2), q_max=np.ones(2), q_home=q)
    planner, rec = _Planner(), _Recorder()
    config = SimpleNamespace(
        input_xy=(0.45, -0.3),
        arm=SimpleNamespace(tool="suction"),
        suction=SimpleNamespace(radius=0.012),
        place=SimpleNamespace(xy=(0.35, 0.20)),
        reject_bin=SimpleNamespace(xy=(0, 0.4), size_xyz=(0.2, 0.2, 0.08), drop_height=0.1),
    )
    ex = PlannedMotionExecutor(world, config, model, None,
                               planner, None, None, locator, rec)  # fmt: skip
    return ex, planner, rec


def test_a_part_the_overview_sees_in_the_bin_is_not_picked_again():
    in_bin = _estimate(0.02, 0.43)
    locator, _ = _locator({"overview": in_bin})
    locator.overview = SimpleNamespace(frame=lambda: "overview")
    ex, planner, rec = _executor(locator)
    part = PartContext(7, observation=object(), estimate=_estimate(0.45, -0.30))
    locator.note((0.0, 0.4), DROP_TOL_M, in_bin.extents_xyz)  # let go over the bin
    outcome = ex.remove(part, "reject")
    assert outcome.into_bin and outcome.seen_by == "overview" and not outcome.left_in_view
    assert [k for k, _ in rec.events] == ["part_in_bin"]
    assert not planner.rejects  # nothing is picked out of the bin
    # Seen by the overview beside the bin: it is picked (the reject plan), not taken as binned.
    locator, _ = _locator({"overview": _estimate(0.02, 0.25)})
    locator.overview = SimpleNamespace(frame=lambda: "overview")
    ex, planner, rec = _executor(locator)
    locator.note((0.0, 0.4), DROP_TOL_M, in_bin.extents_xyz)
    outcome = ex.remove(part, "reject")
    assert not outcome.into_bin and planner.rejects
    assert "part_in_bin" not in [k for k, _ in rec.events]
    # Only the station cameras' parts are perceived and picked again by the cycle.
    assert locator.find() is not None and locator.find_at_station() is None


def test_a_part_let_go_over_the_bin_and_seen_nowhere_is_said_to_be_there():
    locator, _ = _locator({})
    ex, _, rec = _executor(locator)
    part = PartContext(7, observation=object(), estimate=_estimate(0.45, -0.30))
    locator.note((0.01, 0.41), DROP_TOL_M)
    ex.remove(part, "reject")
    missing = dict(rec.events)["part_not_found"]
    assert "over the reject bin" in missing["reason"], missing
    locator.note((0.45, -0.30), DROP_TOL_M)
    ex, _, rec = _executor(locator)
    ex.remove(part, "reject")
    assert dict(rec.events)["part_not_found"]["reason"] == (
        "no camera sees the part where it was lost"
    )


class _LateDrop(NullFaultInjector):
    """The vacuum fails near the end of part 0's transfer: it falls by the place station."""

    def __init__(self):
        self.struck = False

    def vacuum_fails_at(self, part, motion, leg=""):
        if part.index != 0 or motion.kind != "transfer" or leg or self.struck:
            return None
        self.struck = True
        return int(0.97 * len(motion.trajectory.t))


def test_a_part_dropped_where_camera_2_sees_it_is_found_there_and_not_lost(tmp_path):
    from cell.layout import load_cell_config
    from cell.run import CellRun, RunOptions

    run = CellRun(load_cell_config(), RunOptions(out=tmp_path, parts=1, seed=3),
                  faults=lambda run: _LateDrop())  # fmt: skip
    try:
        run.run()
    finally:
        run.close()
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    kinds = [e["event"] for e in events]
    assert "dropped" in kinds
    after = kinds[kinds.index("dropped") :]
    # Looked for with the cameras where it fell, and found (no camera 1 view of the belt).
    located = [e for e in events[kinds.index("dropped") :] if e["event"] == "located"]
    assert located and located[0]["data"]["camera"] == "camera2", after
    done = next(e["data"] for e in events if e["event"] == "part_done")
    assert not done["lost"], done


def test_a_reject_whose_cup_misses_looks_again_and_tries_once_more():
    from cell.cycle.motion import ExecOutcome
    from cell.cycle.ports import MotionStatus

    meant = _estimate(0.30, 0.05)
    locator, world = _locator({"camera2": meant})
    ex, _, rec = _executor(locator)
    tries = []

    def drop(part, estimate):
        tries.append(estimate)
        world.steps += 1  # the motions ran: the next search renders again
        status = MotionStatus.MISSED if len(tries) == 1 else MotionStatus.DONE
        return ExecOutcome(status)

    ex._drop_to_bin = drop
    part = PartContext(3, observation=object(), estimate=meant)
    locator.note_estimate(meant, DROP_TOL_M)
    outcome = ex.remove(part, "reject")
    assert len(tries) == 2 and outcome.into_bin
    assert ("reject_grip_missed", {"retried": True}) in rec.events
    # A second miss is not retried again: one more look, not a loop.
    tries.clear()
    ex._drop_to_bin = lambda part, estimate: (
        tries.append(estimate),
        ExecOutcome(MotionStatus.MISSED),
    )[1]
    assert not ex.remove(part, "reject").into_bin and len(tries) == 2
