"""The joint motions of a leg (approach, transfer, return): checked, or routed around what they hit.

Where it sits: :meth:`kinematics.reorient.leg.LegSearch.build` builds a leg's straight moves and
checks them at once; its joint motions are checked here, after the blends
(:mod:`kinematics.reorient.blend`, whose check is :func:`blend_check`): a joint motion that was
blended was checked then, the others by :func:`checked_joint_motion`. :func:`motion_to` is the
collision-checked motion to a joint goal (the plan's return home, and
:meth:`~kinematics.reorient.planner.ReorientationPlanner.plan_to_home`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from kinematics.exceptions import InfeasibleMotionError, TrajectoryError
from kinematics.reorient.geometry import translate
from kinematics.reorient.types import APPROACH, RETURN, TRANSFER, Motion
from kinematics.trajectory import Trajectory, plan_chain, plan_segment

if TYPE_CHECKING:
    from kinematics.reorient.leg import LegSearch

__all__ = ["blend_check", "checked_joint_motion", "motion_to"]


def motion_to(leg: LegSearch, q_start: np.ndarray, q_goal: np.ndarray) -> Trajectory | list[str]:
    """A collision-checked joint motion ``q_start -> q_goal``, or why there is none.

    When the direct motion collides (a retreat beside the pedestal, say), the tool first rises
    ``transfer_via_height`` straight up, and the motion goes on from there.
    """
    o = leg.options
    trajectory = plan_segment(q_start, q_goal, leg.limits, o.dt)
    where = leg.checks.trajectory_collision(trajectory, leaving=True)
    if where is None:
        return trajectory
    reasons = [f"the direct motion collides at t={where:.3f} s"]
    T_up = translate(leg.model.fk(q_start), np.array([0.0, 0.0, o.transfer_via_height]))
    q_up = leg.seeds.solve(T_up, q_start)
    if q_up is None or not leg.checks.free(q_up):
        reasons.append("no clear configuration straight above the start")
        return reasons
    try:
        trajectory = plan_chain(np.array([q_start, q_up, q_goal]), leg.limits, o.dt)
    except TrajectoryError as error:
        reasons.append(f"the raised motion has no trajectory: {error}")
        return reasons
    where = leg.checks.trajectory_collision(trajectory, leaving=True)
    if where is None:
        return trajectory
    reasons.append(f"the raised motion collides at t={where:.3f} s")
    return reasons


def blend_check(leg: LegSearch, held) -> Callable[[Motion, Trajectory], bool]:
    """The checks a blended joint motion must pass (:func:`~kinematics.reorient.blend.
    blend_motions`): the arm's collisions (an approach or a return may leave a contact, as
    unblended), and along a transfer the held part's (``held`` = (``T_tool_part``, hull
    points), or ``None``)."""

    def check(motion: Motion, trajectory: Trajectory) -> bool:
        leaving = motion.kind in (APPROACH, RETURN)
        if leg.checks.trajectory_collision(trajectory, leaving=leaving) is not None:
            return False
        if motion.kind == TRANSFER and held is not None:
            return leg.checks.held_clash(trajectory, *held) is None
        return True

    return check


def checked_joint_motion(leg: LegSearch, motion: Motion, q_now, T_now, held) -> Motion:
    """``motion`` (a joint motion from rest to rest, from ``q_now`` at tool pose ``T_now``)
    checked, or routed around what it hits: a transfer through a raised via point, a gripper's
    approach over the top, the return raised first (:func:`motion_to`).

    Raises:
        InfeasibleMotionError: It collides, and so does its routed version.
    """
    kind, trajectory = motion.kind, motion.trajectory
    q_goal, T_goal = np.asarray(trajectory.q[-1]), motion.T_world_tool_goal
    if kind == RETURN:
        back = motion_to(leg, q_now, q_goal)
        if isinstance(back, list):
            raise InfeasibleMotionError(f"the return home: {'; '.join(back)}")
        return motion._replace(trajectory=back)
    where = leg.checks.trajectory_collision(trajectory, leaving=kind == APPROACH)
    if where is None and kind == TRANSFER and held is not None:
        where = leg.checks.held_clash(trajectory, *held)
    if where is not None and kind == TRANSFER:
        trajectory = leg.transfer_via(q_now, T_now, q_goal, T_goal, held)
        where = None if trajectory is not None else where
    elif where is not None and kind == APPROACH and leg.grasps.approach_over_top:
        # The open fingers reach wider than a cup: from beside the pedestal (a regrasp's second
        # leg) the direct approach can sweep them through it; go over the top.
        trajectory = leg.transfer_via(q_now, leg.model.fk(q_now), q_goal, T_goal)
        where = None if trajectory is not None else where
    if where is not None:
        raise InfeasibleMotionError(f"the {kind} motion collides at t={where:.3f} s")
    return motion._replace(trajectory=trajectory)
