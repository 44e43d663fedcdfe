"""The cell's cycle, as phases: a declared part context, ports, and one handler per state.

Where it sits: :class:`cell.run.CellRun` wires the world, the services and these ports; the
state table (:mod:`cell.state_machine`) binds each state to its handler in
:mod:`cell.cycle.phases`.
"""

from cell.cycle.context import PartContext, Where
from cell.cycle.ports import (
    FaultInjector,
    MotionExecutor,
    MotionResult,
    MotionStatus,
    NullFaultInjector,
    PlanOutcome,
    Recorder,
    RemoveOutcome,
)

__all__ = [
    "FaultInjector",
    "MotionExecutor",
    "MotionResult",
    "MotionStatus",
    "NullFaultInjector",
    "PartContext",
    "PlanOutcome",
    "Recorder",
    "RemoveOutcome",
    "Where",
]
