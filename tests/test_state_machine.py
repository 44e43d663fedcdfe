"""The cell's state machine: the table is complete, every illegal trigger raises, guards pick the
row, callbacks run, and an exception in a callback ends in the fault state."""

import pytest

from cell.exceptions import CellError, IllegalTransitionError
from cell.state_machine import (
    CELL_STATES,
    CELL_TRANSITIONS,
    FAULT,
    GuardRejectedError,
    State,
    StateMachine,
    Transition,
    make_cell_machine,
)

REQUIRED = (
    "await_part", "perceive", "decide", "plan", "pick", "transfer", "place", "validate", "learn",
    "recover", "reject", "fault",
)  # fmt: skip


class Model:
    """Guards as plain flags, callbacks that count."""

    def __init__(self):
        self.flags = {
            "hypotheses_left": True,
            "grip_retry_left": True,
            "dropped_part_visible": True,
            "part_visible": True,
            "attempts_left": True,
        }
        self.stopped = 0

    def __getattr__(self, name):
        flags = self.__dict__.get("flags", {})
        if name in flags:
            return lambda: flags[name]
        raise AttributeError(name)

    def stop_safely(self):
        self.stopped += 1


def test_table_has_every_required_state():
    names = {s.name for s in CELL_STATES}
    assert set(REQUIRED) <= names


def test_every_illegal_trigger_raises_in_every_state():
    model = Model()
    machine = make_cell_machine(model)
    triggers = machine.all_triggers()
    checked = 0
    for state in CELL_STATES:
        allowed = set(machine.allowed_triggers(state.name))
        for trigger in triggers + ["no_such_trigger"]:
            if trigger in allowed:
                continue
            machine.state = state.name
            with pytest.raises(IllegalTransitionError) as info:
                machine.trigger(trigger)
            assert info.value.state == state.name
            assert info.value.trigger == trigger
            assert machine.state == state.name  # nothing moved
            checked += 1
    assert checked > 100
    # Terminal states allow nothing.
    assert machine.allowed_triggers("fault") == []
    assert machine.allowed_triggers("stopped") == []


def test_happy_cycle_and_events():
    model = Model()
    seen = []
    machine = make_cell_machine(model, [seen.append])
    for trigger in ("part_arrived", "perceived", "decided", "planned", "gripped", "moved",
                    "placed", "judged", "succeeded", "cleared"):  # fmt: skip
        machine.trigger(trigger, note=trigger)
    assert machine.state == "await_part"
    assert [e.trigger for e in seen][:2] == ["part_arrived", "perceived"]
    assert seen[-1].source == "clear" and seen[-1].dest == "await_part"
    assert seen[0].data == {"note": "part_arrived"}
    machine.trigger("finish")
    assert machine.is_terminal


def test_guards_choose_the_row():
    model = Model()
    machine = make_cell_machine(model)
    machine.state = "pick"
    assert machine.trigger("missed") == "pick"  # retry once
    model.flags["grip_retry_left"] = False
    assert machine.trigger("missed") == "recover"
    machine.state = "plan"
    assert machine.trigger("infeasible") == "decide"
    machine.state = "plan"
    model.flags["hypotheses_left"] = False
    assert machine.trigger("infeasible") == "reject"
    machine.state = "learn"
    assert machine.trigger("failed") == "perceive"
    machine.state = "learn"
    model.flags["attempts_left"] = False
    assert machine.trigger("failed") == "reject"
    machine.state = "transfer"
    model.flags["dropped_part_visible"] = False
    assert machine.trigger("dropped") == "reject"


def test_guard_rejected_when_every_guard_refuses():
    machine = StateMachine(
        (State("a"), State("b")),
        (Transition("go", "a", "b", conditions=("never",)),),
        "a",
        type("M", (), {"never": lambda self: False})(),
    )
    with pytest.raises(GuardRejectedError):
        machine.trigger("go")
    assert machine.state == "a"


def test_exception_in_callback_goes_to_fault_and_reraises():
    class Boom:
        def explode(self):
            raise RuntimeError("motor on fire")

        def stop_safely(self):
            self.stopped = True

    model = Boom()
    machine = StateMachine(
        (State("a"), State("b", on_enter=("explode",)), State(FAULT, ("stop_safely",), (), True)),
        (Transition("go", "a", "b"), Transition("error", "*", FAULT)),
        "a",
        model,
    )
    with pytest.raises(RuntimeError, match="motor on fire"):
        machine.trigger("go")
    assert machine.state == FAULT
    assert model.stopped
    assert machine.history[-1].data["error"].startswith("RuntimeError")
    with pytest.raises(IllegalTransitionError):
        machine.trigger("go")


def test_fault_from_anywhere_stops_safely():
    model = Model()
    machine = make_cell_machine(model)
    machine.state = "transfer"
    machine.trigger("error", reason="test")
    assert machine.state == FAULT and model.stopped == 1


@pytest.mark.parametrize(
    "states, transitions, initial, message",
    [
        ((State("a"), State("a")), (), "a", "duplicate"),
        ((State("a"),), (), "z", "initial"),
        ((State("a"),), (Transition("go", "a", "nowhere"),), "a", "unknown dest"),
        ((State("a"),), (Transition("go", "x", "a"),), "a", "unknown source"),
        ((State("a"),), (Transition("go", "a", "a", conditions=("missing",)),), "a", "missing"),
        ((State("a", terminal=True),), (Transition("go", "a", "a"),), "a", "terminal"),
    ],
)
def test_bad_tables_raise(states, transitions, initial, message):
    with pytest.raises(CellError, match=message):
        StateMachine(states, transitions, initial, object())


def test_cell_table_names_only_known_states():
    names = {s.name for s in CELL_STATES}
    for row in CELL_TRANSITIONS:
        assert row.dest in names


# ---------------------------------------------------------------------- the attempt budget


def _budget(attempts: int, verdict, limit: int = 6) -> bool:
    """The cycle's placement budget on a part with ``attempts`` placements and last ``verdict``."""
    from cell.cycle.context import PartContext
    from cell.cycle.phases import placement_allowed

    return placement_allowed(PartContext(0, attempts=attempts, verdict=verdict), limit)


def test_the_budget_counts_hypotheses_and_gives_camera_2s_correction_one_more():
    from perception.validation import Verdict

    rejected = Verdict(False, 0.72, 0.05, 0.06, 40.0, "looks like the target at 0.05")
    turned = Verdict(False, 0.72, 0.03, 0.98, -180.0, "the target face looks turned by 180 deg")
    assert _budget(5, rejected) and _budget(5, turned)
    assert not _budget(6, rejected)  # the hypotheses are spent
    assert _budget(6, turned)  # the right face is up, turned: one placement turned back
    assert not _budget(7, turned)  # only one correction beyond the budget
    weak = turned._replace(best_any_yaw=0.70)  # below the threshold: no correction known
    assert not _budget(6, weak)
    assert not _budget(6, turned._replace(yaw_offset_deg=0.0))
