"""The phase handlers of the cycle, one module per phase.

Every handler is ``handler(env, part) -> trigger``: it does its state's work on the part's
:class:`~cell.cycle.context.PartContext` through the ports in
:class:`~cell.cycle.env.CycleEnv`, and returns the trigger the state machine pulls next. The
state table (:data:`cell.state_machine.CELL_STATES`) binds each state to its handler.
"""

from cell.cycle.phases.arrive import on_await_part
from cell.cycle.phases.decide import on_decide, placement_allowed
from cell.cycle.phases.learn import on_learn
from cell.cycle.phases.motion import on_pick, on_place, on_plan, on_transfer
from cell.cycle.phases.perceive import on_perceive
from cell.cycle.phases.recover import on_recover
from cell.cycle.phases.remove import finish_part, on_clear, on_reject
from cell.cycle.phases.validate import on_validate

__all__ = [
    "finish_part",
    "on_await_part",
    "on_clear",
    "on_decide",
    "on_learn",
    "on_perceive",
    "on_pick",
    "on_place",
    "on_plan",
    "on_recover",
    "on_reject",
    "on_transfer",
    "on_validate",
    "placement_allowed",
]
