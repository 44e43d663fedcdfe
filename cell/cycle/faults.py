"""Fault injection for tests: the vacuum failing in transfer, an obstacle across the transfer.

Where it sits: :class:`cell.cycle.motion.PlannedMotionExecutor` asks its
:class:`~cell.cycle.ports.FaultInjector` before and during the transfer; production runs get
:class:`~cell.cycle.ports.NullFaultInjector`, and ``RunOptions.faults`` builds a
:class:`ScriptedFaultInjector`:

* ``drop_in_transfer``: the vacuum fails half way through the transfer of the given parts;
* ``obstacle_in_transfer``: a fixed block appears across the transfer (someone's hand in the
  cell); the arm hits it, the tracking watch aborts, the recovery takes it away.
"""

from __future__ import annotations

from typing import Any

from cell.cycle.context import PartContext
from cell.exceptions import CellConfigError

__all__ = ["FAULTS", "ScriptedFaultInjector"]

FAULTS = ("drop_in_transfer", "obstacle_in_transfer")


class ScriptedFaultInjector:
    """Faults at the part indices that ``faults`` names.

    Args:
        faults: ``{fault name: part indices}``, names from :data:`FAULTS`.
        world: The :class:`cell.world.CellWorld` (the obstacle is a body in it).
        model: The arm's :class:`kinematics.model.RobotModel` (where the transfer passes).
        recorder: Where the ``fault_injected`` event goes.

    Raises:
        CellConfigError: An unknown fault name.
    """

    def __init__(self, faults: dict[str, set[int]], world, model, recorder) -> None:
        for name in faults:
            if name not in FAULTS:
                raise CellConfigError(
                    "unknown fault", field="RunOptions.faults", value=name, choices=FAULTS
                )
        self.faults = {k: set(v) for k, v in faults.items()}
        self.world = world
        self.model = model
        self.recorder = recorder
        self.obstacle: int | None = None

    def vacuum_fails_at(self, part: PartContext, motion: Any) -> int | None:
        if part.index in self.faults.get("drop_in_transfer", set()) and motion.kind == "transfer":
            return len(motion.trajectory.t) // 2
        return None

    def before_transfer(self, part: PartContext, motions: list) -> None:
        if part.index not in self.faults.get("obstacle_in_transfer", set()):
            return
        motions = [m for m in motions if m.kind == "transfer"]
        if not motions:
            return
        from cell._pybullet import p

        trajectory = motions[0].trajectory
        q_mid = trajectory.q[len(trajectory.t) // 2]
        xyz = self.model.fk(q_mid)[:3, 3]
        c = self.world.client
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.05] * 3, physicsClientId=c)
        look = p.createVisualShape(
            p.GEOM_BOX, halfExtents=[0.05] * 3, rgbaColor=[0.9, 0.1, 0.1, 1], physicsClientId=c
        )
        self.obstacle = p.createMultiBody(0.0, shape, look, xyz.tolist(), physicsClientId=c)
        self.recorder.event("fault_injected", fault="obstacle", xyz=xyz)

    def clear(self) -> None:
        if self.obstacle is not None:
            from cell._pybullet import p

            p.removeBody(self.obstacle, physicsClientId=self.world.client)
            self.obstacle = None
