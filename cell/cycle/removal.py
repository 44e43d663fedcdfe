"""The motions that take a part out of the cell or recover from a lost track.

Where it sits: :class:`cell.cycle.motion.PlannedMotionExecutor` inherits these (its
:meth:`~cell.cycle.ports.MotionExecutor.remove` and
:meth:`~cell.cycle.ports.MotionExecutor.recover`); they use its planner, controller, tool,
locator and fault injector, and its :meth:`execute_motions` and :meth:`home`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from cell.cycle.context import PartContext, Where
from cell.cycle.locate import DROP_TOL_M, SEEN_TOL_M, STATIONS
from cell.cycle.overview import NAME as OVERVIEW
from cell.cycle.ports import MotionStatus, RemoveOutcome

if TYPE_CHECKING:
    from cell.cycle.motion import ExecOutcome

__all__ = ["BIN_TOOL_CLEARANCE_M", "STATION_RADIUS_M", "RemovalMotions"]

# A reject's wider grasp search, tried in turn after the planner's own settings fail.
WIDER_GRASPS = (
    {"roll_step_deg": 30.0},
    {"roll_step_deg": 30.0, "approach_offset": 0.03, "lift_height": 0.05},
)
STATION_RADIUS_M = 0.06  # [m] how near a station's centre the tool counts as over it
BIN_TOOL_CLEARANCE_M = 0.12  # [m] the tool above the bin's drop height (the part hangs below)
# An off-centre reject grasp's cup may reach this share of its radius past the face's edge: the
# rest of its lip seals on the face (the cup's seal is the lip's contact, cell/tool.py).
CUP_OVERHANG = 0.25


class RemovalMotions:
    """Into the bin (a reject, a cleared success) and the recovery (a mixin of the planned
    motion executor)."""

    def _plan_to_bin(self, part: PartContext, estimate):
        """The reject plan of the part seen at ``estimate`` on its measured hull: the
        planner's grasps first, then :data:`WIDER_GRASPS` (finer rolls, shorter approaches
        and lifts: a part fallen beside the pedestal, where every roll of the usual grasps
        put the hand on it); ``None`` (a ``reject_infeasible`` event) when none is feasible."""
        from dataclasses import replace

        from kinematics.exceptions import KinematicsError, NoFeasiblePlanError

        b = self.config.reject_bin
        hull = {f: getattr(estimate, f, None)
                for f in ("prism_sides", "prism_flat_normal", "prism_standing")}  # fmt: skip
        # The box first (as the reject always planned), then the measured hull where there is
        # one (a prism's slanted faces take no cup).
        hulls = [{}] + ([hull] if any(v is not None for v in hull.values()) else [])
        tried = {}
        for wider in ({}, *WIDER_GRASPS):
            options = replace(self.planner.options, **wider) if wider else None
            for shape in hulls:
                try:
                    plan = self.planner.plan_reject(
                        estimate, self.q(), b.xy, b.drop_height, options=options, **shape
                    )
                except KinematicsError as error:
                    why = error.reasons if isinstance(error, NoFeasiblePlanError) else str(error)
                    tried[f"{wider or 'planner'} {'hull' if shape else 'box'}"] = why
                    continue
                part.planning_ms.append(1000 * plan.planning_time)
                if wider or shape:
                    self.recorder.event("reject_wider_grasp", options=wider, hull=bool(shape))
                return plan
        if self.config.arm.tool == "suction":
            plan = self._plan_off_centre(part, estimate, tried)
            if plan is not None:
                return plan
        self.recorder.event("reject_infeasible", reasons=tried)
        return None

    def _plan_off_centre(self, part: PartContext, estimate, tried: dict):
        """The reject plan with the cup off the centre of the part's top face, or ``None``.

        A part lying against the pedestal: every roll of a centred grasp puts the hand on the
        pedestal. The cup goes to a point of the top face away from it instead: the planner
        is given the part's box cut on the pedestal's side (same top, same orientation), whose
        top centre is that point; the cup's lip still lies on the real face (at most
        :data:`CUP_OVERHANG` of its radius past the face's edge). The directions along the
        box's level axes are tried farthest from the pedestal first, then the nearer offset
        before the farther. A lying prism's top is a band along its axis (x): only that axis.
        """
        from dataclasses import replace

        from kinematics.exceptions import KinematicsError, NoFeasiblePlanError
        from kinematics.reorient import PartBox

        b = self.config.reject_bin
        R = np.asarray(estimate.T_world_part[:3, :3], float)
        e = np.asarray(estimate.extents_xyz, float)
        centre = np.asarray(estimate.T_world_part[:3, 3], float)
        cup_r = self.config.suction.radius
        lying_prism = getattr(estimate, "prism_sides", None) is not None and not getattr(
            estimate, "prism_standing", None
        )
        axes = [a for a in range(3) if abs(R[2, a]) < 0.5 and (a == 0 or not lying_prism)]
        away = centre[:2] - np.asarray(self.config.place.xy, float)
        away = away / max(float(np.linalg.norm(away)), 1e-9)
        moves = sorted(((a, s) for a in axes for s in (1.0, -1.0)),
                       key=lambda m: -m[1] * float(R[:2, m[0]] @ away))  # fmt: skip
        for a, sign in moves:
            most = 0.5 * e[a] - (1.0 - CUP_OVERHANG) * cup_r  # [m] the cup's centre off centre
            for offset in (0.5 * most, most):
                if offset < 0.002:
                    continue
                T = np.array(estimate.T_world_part, float)
                T[:3, 3] = centre + sign * offset * R[:, a]
                cut = e.copy()
                cut[a] = e[a] - 2.0 * offset  # the cut box's top centre is the cup's point
                label = f"off-centre {'+-'[sign < 0]}{'xyz'[a]} {1000 * offset:.0f} mm"
                for wider in ({}, WIDER_GRASPS[0]):
                    options = replace(self.planner.options, **wider) if wider else None
                    try:
                        plan = self.planner.plan_reject(
                            PartBox(T, cut), self.q(), b.xy, b.drop_height, options=options
                        )
                    except KinematicsError as error:
                        why = error.reasons if isinstance(error, NoFeasiblePlanError) else error
                        tried[f"{label} {wider or 'planner'}"] = str(why)[:300]
                        continue
                    part.planning_ms.append(1000 * plan.planning_time)
                    self.recorder.event("reject_off_centre", axis="xyz"[a], sign=sign,
                                        offset_m=offset, options=wider)  # fmt: skip
                    return plan
        return None

    def _drop_to_bin(self, part: PartContext, estimate) -> ExecOutcome | None:
        """Pick the part seen at ``estimate`` and drop it into the bin; ``None`` when no plan."""
        plan = self._plan_to_bin(part, estimate)
        if plan is None:
            return None
        outcome = self.execute_motions(plan.motions, contacts=False, label="reject")
        if outcome.status is MotionStatus.ABORTED:
            return outcome
        home = self.home(label="reject")
        if home.status is MotionStatus.ABORTED:
            return home
        return outcome

    def remove(self, part: PartContext, reason: str) -> RemoveOutcome:
        if reason == "clear":
            # Camera 2's verdict frame shows the part where it still lies.
            estimate = self.locator.locate("camera2", part.last_frame2)
            known = self.locator.last_known
            if estimate is not None and known is not None and known.mismatch(estimate):
                # Not the part put down (a part lost before lies there too): the search
                # passes over parts that are not this one.
                found = self.locator.find()
                estimate = None if found is None else found[2]
            if estimate is None:
                return RemoveOutcome(False, left_in_view=True)
            outcome = self._drop_to_bin(part, estimate)
            if outcome is not None and outcome.status is MotionStatus.ABORTED:
                return RemoveOutcome(False, aborted=True)
            done = outcome is not None and outcome.status is MotionStatus.DONE
            return RemoveOutcome(done, left_in_view=not done)
        done, where = False, None
        if self.locator.last_known is None:
            # Never seen: it came on the belt to the input station (or short of it).
            self.locator.note(self.config.input_xy, SEEN_TOL_M)
        found = self.locator.find()
        if (
            found is None
            and part.observation is None
            and self.world.belt_position < (self.world.belt_length - 1e-3)
        ):
            # Never seen, and the belt stopped short of the station: it finishes the
            # transport, and the part is looked for at the station.
            self.world.run_belt()
            while self.world.belt_position < self.world.belt_length - 1e-4:
                self.world.step()
            self.world.stop_belt()
            self.world.wait(0.15)
            found = self.locator.find()
        found = self._whole_view(found)
        known = self.locator.last_known
        if found is None and known is not None:
            # Lost honestly: where it was lost, and that no camera sees it there.
            why = "no camera sees the part where it was lost"
            if self.locator.in_bin(known.xy):
                # Let go over the bin (a recovery carried it there): not lost in the cell.
                why = "let go over the reject bin; no camera sees it (in the bin, or beside it)"
            self.recorder.event("part_not_found", xy=known.xy, tol_m=known.tol_m, reason=why)
        if (
            found is not None
            and found[0] == OVERVIEW
            and self.locator.in_bin(found[2].T_world_part[:2, 3])
        ):
            # The overview camera sees it in the bin already (let go over it): nothing to move.
            where = found[0]
            self.recorder.event("part_in_bin", camera=where, xyz=found[2].T_world_part[:3, 3])
            done, found = True, None
        if found is not None:
            where, frame, estimate = found
            outcome = self._drop_to_bin(part, estimate)
            if outcome is not None and outcome.status is MotionStatus.MISSED:
                # The cup found nothing where the part was seen (a pose estimate off a tipped
                # or slanted part; the 1000-part soak lost parts so): the arm is home again,
                # so the cameras look once more and the fresh sighting is tried, once.
                again = self._whole_view(self.locator.find())
                self.recorder.event("reject_grip_missed", retried=again is not None)
                if again is not None:
                    where, frame, estimate = again
                    outcome = self._drop_to_bin(part, estimate)
            if outcome is not None and outcome.status is MotionStatus.ABORTED:
                self.tool.release()
                self.home(label="recovery")
            done = outcome is not None and outcome.status is MotionStatus.DONE
        self._bin_debris(part)
        if not done and where == Where.CAMERA1.value:
            # Out of reach on the belt: the belt carries it off its end.
            self.world.run_belt()
            self.world.wait(2.5 * self.world.belt_length / self.config.conveyor.speed)
            self.world.stop_belt()
        return RemoveOutcome(done, seen_by=where, left_in_view=not done)

    def _whole_view(self, found):
        """``found`` (a search's sighting, or ``None``), or the overview's sighting of the part
        where only part of it lies in the station camera's view (it touches the border: a
        sliver a grasp misses, soak seed 1, part 84) and the overview has one."""
        if found is not None and found[0] in STATIONS and getattr(found[2], "clipped", False):
            return self.locator.overview_sighting() or found
        return found

    def _bin_debris(self, part: PartContext) -> None:
        """A part lost before that the search passed over in camera 2's view (beside the
        pedestal) or the overview's (on the table) goes into the bin too: left there, the
        camera would keep finding it. One the overview sees in the bin already stays there."""
        for name, estimate in list(self.locator.passed_over):
            if name not in ("camera2", OVERVIEW) or self.locator.in_bin(
                estimate.T_world_part[:2, 3]
            ):
                continue
            outcome = self._drop_to_bin(part, estimate)
            status = None if outcome is None else outcome.status
            self.recorder.event("debris_binned", status=status, xyz=estimate.T_world_part[:3, 3])
            if status is MotionStatus.DONE and self.locator.overview is not None:
                # It lies in the bin until the part's end empties the bin (phases/remove.py):
                # the overview, which sees into the bin, learns the bin with it meanwhile, or
                # it would find that part before the one meant.
                self.locator.overview.refit()
            if status is MotionStatus.ABORTED:
                self.tool.release()
                self.home(label="recovery")
                return

    def recover(self) -> None:
        self.faults.clear()
        if self.tool.holding and not self._over_a_station():
            # Stopped between the stations with the part still held: letting go here drops it
            # where no camera sees it (lost in the cell). It is carried to the reject bin.
            self._carry_to_bin()
        self.note_let_go()
        self.tool.release()
        self.world.wait(0.5)
        # A motion home that found no clear way past the part just released (``home_blocked``)
        # left it in ``blocked_by``: the recovery's own way home is checked against it too.
        clear_of, self.blocked_by = self.blocked_by, None
        self.home(record=clear_of is not None, label="recovery", clear_of=clear_of)

    def note_let_go(self, tol_m: float = DROP_TOL_M, fell: bool = False) -> None:
        """Before the tool lets go of the part: it lies within ``tol_m`` of the tool (put down,
        or fallen: a drop, a recovery). When not held (knocked by a failed motion), it lies
        near where it was last known, and the search around there widens to ``tol_m``.
        ``fell``: the vacuum has just lost it (it fell from the tool, held or not now)."""
        if self.locator is None:  # an executor built without a part search (unit tests)
            return
        known = self.locator.last_known
        if fell or self.tool.holding:
            self.locator.note(self.model.fk(self.q())[:2, 3], tol_m)
        elif known is not None:
            self.locator.note(known.xy, max(known.tol_m, tol_m))

    def _over_a_station(self) -> bool:
        """The tool is above the input or the place station (a part let go falls where a
        camera sees it)."""
        xy = self.model.fk(self.q())[:2, 3]
        stations = (self.config.input_xy, self.config.place.xy)
        return any(np.hypot(*(xy - np.asarray(s, float))) < STATION_RADIUS_M for s in stations)

    def _carry_to_bin(self) -> bool:
        """Carry the held part to above the reject bin by a collision-checked joint motion
        (the tool keeps its orientation); ``False`` where no such motion exists."""
        from kinematics.exceptions import KinematicsError
        from kinematics.ik.base import IKOptions

        if self.ik is None:
            return False
        b = self.config.reject_bin
        T_goal = self.model.fk(self.q()).copy()
        T_goal[:3, 3] = [b.xy[0], b.xy[1], b.drop_height + BIN_TOOL_CLEARANCE_M]
        result = self.ik.solve(T_goal, self.q(), IKOptions(time_budget=0.05))
        if not result.success:
            return False
        try:
            motion = self.planner.plan_to_home(self.q(), result.q)
        except KinematicsError:
            return False
        outcome = self.execute_motions([motion], record=False, label="recovery")
        self.recorder.event("carried_to_bin", status=outcome.status)
        return outcome.status is MotionStatus.DONE
