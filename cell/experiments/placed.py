"""The experiment-only "placed" motion mode: the part is put in its goal pose, not carried.

Where it sits: :class:`PlacedMotionExecutor` is a :class:`~cell.cycle.ports.MotionExecutor`
that `cell experiment converge --motion placed` swaps in for the real one. Instead of the arm,
the part is put in the commanded goal pose (the decided rotation applied to where it lies) just
above the place station and settles there by physics; camera 2 then judges it as usual.
Perception, learning, the arrival series and camera 2's verdict are the same as in ``full``.
``cell run`` never does this, and every event it shapes says ``motion="placed"``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from cell.cycle.context import PartContext
from cell.cycle.ports import MotionResult, MotionStatus, PlanOutcome, RemoveOutcome

__all__ = ["PlacedMotionExecutor", "PlacedPlan"]


class _NoGrasp(NamedTuple):
    face: str = "placed"


class PlacedPlan(NamedTuple):
    """The placed mode's plan: where the part goes, and the rotation that takes it there."""

    T_world_part_goal: np.ndarray
    R_delta: np.ndarray
    needs_regrasp: bool = False
    duration: float = 0.0
    planning_time: float = 0.0
    grasp: _NoGrasp = _NoGrasp()


class PlacedMotionExecutor:
    """Puts the part in its goal pose above the place station and lets it settle.

    Args:
        world: The :class:`cell.world.CellWorld`.
        config: The cell layout (the place station).
    """

    def __init__(self, world, config) -> None:
        self.world = world
        self.config = config
        self.labels = {"motion": "placed"}
        self.trajectory_s = 0.0  # no arm motion
        self.motion_s: dict[str, float] = {}

    def plan(self, part: PartContext) -> PlanOutcome:
        R_est = np.asarray(part.estimate.T_world_part)[:3, :3]
        R_goal = np.asarray(part.decision.R_world_goal)
        extents = np.asarray(part.observation.estimate.extents_xyz)
        height = float(np.abs(R_goal @ extents)[2])
        T = np.eye(4)
        T[:3, :3] = R_goal
        T[:2, 3] = self.config.place.xy
        T[2, 3] = self.config.place.top_z + height / 2
        return PlanOutcome(PlacedPlan(T, R_goal @ R_est.T), None, None)

    def pick(self, part: PartContext) -> MotionResult:
        return MotionResult(MotionStatus.DONE)

    def transfer(self, part: PartContext) -> MotionResult:
        return MotionResult(MotionStatus.DONE)

    def place(self, part: PartContext) -> MotionResult:
        from cell._pybullet import p
        from kinematics.rotations import matrix_to_quat_xyzw, quat_xyzw_to_matrix

        client = self.world.client
        _, quat = self.world.part_pose(part.body)
        B_goal = part.plan.R_delta @ quat_xyzw_to_matrix(quat)
        q = matrix_to_quat_xyzw(B_goal)
        x, y = self.config.place.xy
        p.resetBasePositionAndOrientation(part.body, (x, y, 0.5), q, physicsClientId=client)
        lo, _ = p.getAABB(part.body, physicsClientId=client)
        z = 0.5 - lo[2] + self.config.place.top_z + 0.002
        p.resetBasePositionAndOrientation(part.body, (x, y, z), q, physicsClientId=client)
        p.resetBaseVelocity(part.body, (0, 0, 0), (0, 0, 0), physicsClientId=client)
        self.world.wait(0.6)
        part.t_released = self.world.sim_time - 0.6
        return MotionResult(MotionStatus.DONE)

    def remove(self, part: PartContext, reason: str) -> RemoveOutcome:
        # Taken out of the cell by hand (the experiment's shortcut), so it is not lost.
        if part.body in self.world.parts:
            self.world.remove_part(part.body)
        return RemoveOutcome(True)

    def recover(self) -> None:
        return None

    def part_done(self, part: PartContext) -> None:
        return None
