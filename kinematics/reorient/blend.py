"""Blends of a plan's motions: a straight move and the joint motion beside it without a stop.

Where it sits: :meth:`kinematics.reorient.leg.LegSearch.build` builds a leg's motions from rest
to rest and checks them; :func:`blend_motions` then re-times each junction where a straight
move (lift, place, retreat) meets a joint motion (transfer, return) and the tool does nothing:
the straight move keeps its path, a joint line (:func:`~kinematics.reorient.straight.joint_line`),
and only its speed along it changes, ending (or starting) at a fraction of its top speed; the
joint motion is re-planned by Ruckig from (or to) that moving state. Every stop at rest costs a
jerk-limited deceleration and acceleration (a 6 cm lift takes ~0.4 s from rest to rest on the
Panda), so a cycle of four such junctions loses ~0.7 s to them.

The approach also goes on into a grasp from above: it arrives at the pre-grasp moving down
the grasp's line, towards the face (a side grasp's approach keeps its stop). What stays at
rest: the grasp and the place end at rest (the tool acts there), and a bent or tracked
straight move (not a joint line) keeps its stops. A caller that comes to a blended straight
move from rest (the pick's retry, an approach routed around a part) re-times it with
:func:`at_rest`.

The joint motion's new path is collision-checked (and, along a transfer, the held part); the
straight move's path is the same line as before, so its checks stand. A blend that fails a
check, leaves a limit or is not faster is not used, and the caller checks (or routes) the joint
motion from rest to rest instead.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from kinematics.exceptions import TrajectoryError
from kinematics.reorient.straight import joint_line, line_duration, line_speed
from kinematics.reorient.types import (
    APPROACH,
    GRASP,
    LIFT,
    PLACE,
    RETREAT,
    RETURN,
    TRANSFER,
    Motion,
)
from kinematics.trajectory import JointLimits, Trajectory, compute_segment, plan_segment

__all__ = ["BLEND_FRACTIONS", "at_rest", "blend_motions", "is_joint_line"]

# The straight move's speed at the junction, as fractions of its top speed along its line
# (the fastest feasible is kept). A short line cannot reach much of its top speed (a 6 cm lift
# on the Panda: about a fifth); a fraction it cannot reach is refused by the trajectory module.
BLEND_FRACTIONS = (0.8, 0.5, 0.3, 0.2, 0.12)

# (straight move, joint motion) pairs that may be joined: the line's end into the motion's
# start, or the motion's end into the line's start.
_LINE_THEN_JOINT = {(LIFT, TRANSFER), (RETREAT, RETURN)}
_JOINT_THEN_LINE = {(APPROACH, GRASP), (TRANSFER, PLACE)}
# An approach goes on into its grasp only for a grasp from above (tool axis within ~25 deg of
# straight down): it then comes down onto the pre-grasp from above. A side grasp's approach
# keeps its stop: arriving sideways at speed, its hand can sweep through the part beside the
# pre-grasp, and the planner's world does not hold the part (seed 3, part 1: a -y grasp on the
# pedestal knocked the part off).
FROM_ABOVE_COS = 0.9


def is_joint_line(trajectory: Trajectory, tol: float = 1e-9) -> bool:
    """Whether ``trajectory``'s samples lie on the joint-space line from its first to its last
    (a :func:`joint_line` without a bend), checked at its quarter points."""
    q = np.asarray(trajectory.q)
    b = q[-1] - q[0]
    bb = float(b @ b)
    if bb <= 1e-18 or len(q) < 3:
        return False
    for k in (len(q) // 4, len(q) // 2, (3 * len(q)) // 4):
        d = q[k] - q[0]
        if float(np.linalg.norm(d - (d @ b / bb) * b)) > tol:
            return False
    return True


def blend_motions(
    motions: list[Motion],
    limits: JointLimits,
    dt: float,
    check: Callable[[Motion, Trajectory], bool],
) -> tuple[list[Motion], set[int]]:
    """``motions`` with their junctions blended where that is feasible and faster.

    Args:
        motions: A leg's motions, each from rest to rest; the straight ones already checked
            (a joint motion is checked only when blended: the caller checks the rest).
        limits: The joint limits of every trajectory.
        dt: Control period [s].
        check: ``check(motion, trajectory)``: whether ``trajectory``, the re-planned joint
            motion of ``motion`` (the same kind and ends), passes the motion's checks.

    Returns:
        The motions, some of whose trajectories now end or start moving (the next one starts
        in exactly that state), and the indices of the joint motions that were blended (and
        checked); the others are as given. Their count, kinds, ends and tool actions are
        unchanged.
    """
    out = list(motions)
    blended: set[int] = set()
    # Per joint motion: its start and goal path speeds along the neighbouring lines, and the
    # lines' directions (q_goal - q_start of the line).
    for i, motion in enumerate(out):
        if motion.kind not in (APPROACH, TRANSFER, RETURN) or not _plain_joint_motion(motion):
            continue
        before = out[i - 1] if i > 0 else None
        after = out[i + 1] if i + 1 < len(out) else None
        line_in = (
            before
            if before is not None
            and (before.kind, motion.kind) in _LINE_THEN_JOINT
            and before.tool_action is None
            and _starts_at_rest(before)
            and is_joint_line(before.trajectory)
            else None
        )
        line_out = (
            after
            if after is not None
            and (motion.kind, after.kind) in _JOINT_THEN_LINE
            and motion.tool_action is None
            and _ends_at_rest(after)
            and is_joint_line(after.trajectory)
            and (after.kind != GRASP or _from_above(after))
            else None
        )
        if line_in is None and line_out is None:
            continue
        best = _best_blend(line_in, motion, line_out, limits, dt, check)
        if best is not None:
            new_in, new_motion, new_out = best
            if line_in is not None:
                out[i - 1] = line_in._replace(trajectory=new_in)
            out[i] = motion._replace(trajectory=new_motion)
            blended.add(i)
            if line_out is not None:
                out[i + 1] = line_out._replace(trajectory=new_out)
    return out, blended


def at_rest(motion: Motion, limits: JointLimits, dt: float) -> Motion:
    """``motion`` as it was before its blend: a straight move that starts or ends moving (a
    blended grasp, lift, place or retreat) re-timed along its line from rest to rest, for a
    caller that joins it to a motion from or to rest (the pick's retry backs up to the
    pre-grasp; an approach routed around a part stops there; a return routed around the placed
    part starts from the retreat's end at rest). A motion at rest at both ends is returned as
    is."""
    if _starts_at_rest(motion) and _ends_at_rest(motion):
        return motion
    t = motion.trajectory
    return motion._replace(trajectory=joint_line(t.q[0], t.q[-1], limits, dt))


def _from_above(grasp: Motion) -> bool:
    """Whether the grasp's tool axis points down (within :data:`FROM_ABOVE_COS`)."""
    T = grasp.T_world_tool_goal
    return T is not None and float(T[2, 2]) <= -FROM_ABOVE_COS


def _starts_at_rest(motion: Motion) -> bool:
    return bool(np.allclose(motion.trajectory.qd[0], 0.0, atol=1e-12))


def _ends_at_rest(motion: Motion) -> bool:
    return bool(np.allclose(motion.trajectory.qd[-1], 0.0, atol=1e-12))


def _plain_joint_motion(motion: Motion) -> bool:
    """A single Ruckig segment from rest to rest (not a chain through a via point)."""
    t = motion.trajectory
    return len(t.knot_times) == 2 and _starts_at_rest(motion) and _ends_at_rest(motion)


def _best_blend(line_in, motion, line_out, limits, dt, check):
    """The fastest (line in, joint motion, line out) trajectories over :data:`BLEND_FRACTIONS`
    that pass ``check`` and are faster than the rest-to-rest ones, or ``None``.

    The candidates are timed first (Ruckig's calculation, nothing sampled); only the fastest
    are sampled and checked, until one passes.
    """
    q0 = np.asarray(motion.trajectory.q[0])
    q1 = np.asarray(motion.trajectory.q[-1])
    now = motion.trajectory.duration
    lines = []  # (start, end, top speed) of the line in, the line out
    for line in (line_in, line_out):
        if line is None:
            lines.append(None)
            continue
        a, b = np.asarray(line.trajectory.q[0]), np.asarray(line.trajectory.q[-1])
        lines.append((a, b, line_speed(a, b, limits)))
        now += line.trajectory.duration
    timed = []
    for f in BLEND_FRACTIONS:
        try:
            total, v_start, v_goal = 0.0, None, None
            if lines[0] is not None:
                a, b, top = lines[0]
                total += line_duration(a, b, limits, dt, sd_end=f * top)
                v_start = (b - a) * f * top
            if lines[1] is not None:
                a, b, top = lines[1]
                total += line_duration(a, b, limits, dt, sd_start=f * top)
                v_goal = (b - a) * f * top
            total += compute_segment(q0, q1, limits, dt, v_start=v_start, v_goal=v_goal).duration
        except TrajectoryError:
            continue
        if total < now - 1e-9:
            timed.append((total, f, v_start, v_goal))
    for _, f, v_start, v_goal in sorted(timed, key=lambda item: item[0]):
        try:
            new_motion = plan_segment(q0, q1, limits, dt, v_start=v_start, v_goal=v_goal)
            new_in = new_out = None
            if lines[0] is not None:
                a, b, top = lines[0]
                new_in = joint_line(a, b, limits, dt, sd_end=f * top)
            if lines[1] is not None:
                a, b, top = lines[1]
                new_out = joint_line(a, b, limits, dt, sd_start=f * top)
        except TrajectoryError:
            continue
        if check(motion, new_motion):
            return new_in, new_motion, new_out
    return None
