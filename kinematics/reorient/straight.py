"""Straight tool moves of the reorientation planner, and the Ruckig durations of its estimates.

Where it sits: the grasp, lift, place and retreat moves of a plan are straight lines of the tool.
They are in-phase joint lines (:func:`joint_line`) when FK shows them within
``straight_tolerance`` of the tool's line, else parabolas through the IK solution of the line's
midpoint, else tracked by IK (:func:`kinematics.cartesian.cartesian_segment`). The search ranks
its candidates by durations computed with :mod:`kinematics.trajectory`'s own Ruckig solver
(:func:`~kinematics.trajectory.compute_segment`, no sampling), so the estimates are the
durations the executed trajectories will have.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from kinematics.exceptions import InfeasibleMotionError, TrajectoryError
from kinematics.ik.base import IKOptions, IKSolver
from kinematics.model import RobotModel
from kinematics.reorient.options import PlannerOptions
from kinematics.trajectory import (
    JointLimits,
    Trajectory,
    TrajectoryState,
    compute_segment,
    plan_segment,
)

__all__ = ["BENT_TIME_FACTOR", "StraightMoves", "joint_line", "line_duration", "line_speed"]

# A straight move whose joint line is not straight enough takes about this much longer (measured
# on the Panda and UR5 approach/lift/place moves: 1.2-1.35).
BENT_TIME_FACTOR = 1.3


def line_speed(q0: np.ndarray, q1: np.ndarray, limits: JointLimits) -> float:
    """The top path speed ``sd`` [1/s] of :func:`joint_line` on the line ``q0 -> q1``: the
    tightest joint's ``v_max / |q1 - q0|``."""
    b = np.abs(np.asarray(q1, float) - np.asarray(q0, float))
    moving = b > 1e-12
    if not moving.any():
        raise TrajectoryError("line_speed needs two different configurations", field="q1")
    return float(np.min(limits.v_max[moving] / b[moving]))


def line_duration(
    q0: np.ndarray,
    q1: np.ndarray,
    limits: JointLimits,
    dt: float,
    sd_start: float = 0.0,
    sd_end: float = 0.0,
) -> float:
    """Duration [s] of :func:`joint_line` on the line ``q0 -> q1`` with these end speeds (the
    calculation only: no profile is sampled).

    Raises:
        TrajectoryError: As :func:`joint_line` (an end speed the line cannot reach).
    """
    b = np.abs(np.asarray(q1, float) - np.asarray(q0, float))
    moving = b > 1e-12
    if not moving.any():
        raise TrajectoryError("line_duration needs two different configurations", field="q1")
    sd = float(np.min(limits.v_max[moving] / b[moving]))
    for name, value in (("sd_start", sd_start), ("sd_end", sd_end)):
        if not (0.0 <= value <= sd * (1 + 1e-9)):
            raise TrajectoryError(f"must be in [0, {sd:.6g}] [1/s]", field=name, value=value)
    one = JointLimits(
        [0.0], [1.0], [sd], [float(np.min(limits.a_max[moving] / b[moving]))],
        [float(np.min(limits.j_max[moving] / b[moving]))],
    )  # fmt: skip
    segment = compute_segment(
        np.zeros(1), np.ones(1), one, dt, v_start=[min(sd_start, sd)], v_goal=[min(sd_end, sd)]
    )
    return segment.duration


def joint_line(
    q0: np.ndarray,
    q1: np.ndarray,
    limits: JointLimits,
    dt: float,
    q_mid: np.ndarray | None = None,
    *,
    sd_start: float = 0.0,
    sd_end: float = 0.0,
) -> Trajectory:
    """Motion along a joint path: the line ``q0 -> q1``, or the parabola through ``q_mid`` at
    its half; from rest to rest, or on the line (no ``q_mid``) starting or ending at the path
    speed ``sd_start`` or ``sd_end`` [1/s] (at most :func:`line_speed`; the joint velocity
    there is ``(q1 - q0) * sd``, the acceleration 0), to join a motion that goes on moving
    (:mod:`kinematics.reorient.blend`).

    The path is ``q(s) = q0 + s b + s^2 c`` with ``b = q1 - q0``, ``c = 0`` (line) or
    ``b = 4 q_mid - 3 q0 - q1``, ``c = 2 q0 + 2 q1 - 4 q_mid``; so ``dq/ds = b + 2 s c``,
    ``d2q/ds2 = 2 c`` and the third derivative is 0. Per joint, ``Q1 = max(|b|, |b + 2c|)``
    bounds ``|dq/ds|`` (it is linear in ``s``) and ``Q2 = 2 |c|`` bounds ``|d2q/ds2|``. By the
    chain rule (``qd = q_s sd``, ``qdd = q_ss sd^2 + q_s sdd``, ``qddd = 3 q_ss sd sdd + q_s sddd``)
    the joint limits hold when ``sd <= v / Q1``, ``Q2 sd^2 + Q1 sdd <= a`` and
    ``3 Q2 sd sdd + Q1 sddd <= j``; the budget is split as in :mod:`kinematics.cartesian` and
    ``s(t)`` is a 1-D jerk-limited Ruckig profile from 0 to 1. On the line (``c = 0``) this is
    exact: all joints move in phase at the tightest joint's pace.

    Raises:
        TrajectoryError: No joint moves, the path leaves the position limits, or a moving end
            on a parabola or faster than the line allows.
    """
    if (sd_start or sd_end) and q_mid is not None:
        raise TrajectoryError("a moving end needs the straight line (no q_mid)", field="q_mid")
    q0 = np.asarray(q0, float)
    q1 = np.asarray(q1, float)
    if q_mid is None:
        b, c = q1 - q0, np.zeros_like(q0)
    else:
        q_mid = np.asarray(q_mid, float)
        b, c = 4 * q_mid - 3 * q0 - q1, 2 * q0 + 2 * q1 - 4 * q_mid
    Q1 = np.maximum(np.abs(b), np.abs(b + 2 * c))
    Q2 = 2 * np.abs(c)
    if not np.any(Q1 > 1e-12):
        raise TrajectoryError("joint_line needs two different configurations", field="q_goal")
    # Position extrema of the parabola: its ends and its vertex s = -b / (2c) inside (0, 1).
    with np.errstate(divide="ignore", invalid="ignore"):
        s_vertex = np.where(np.abs(c) > 1e-15, -b / (2 * c), 0.0)
    s_vertex = np.clip(s_vertex, 0.0, 1.0)
    for q in (q0, q1, q0 + s_vertex * b + s_vertex**2 * c):
        if np.any(q < limits.q_min) or np.any(q > limits.q_max):
            raise TrajectoryError("the joint path leaves the position limits", field="q_goal")
    v, a, j = limits.v_max, limits.a_max, limits.j_max
    with np.errstate(divide="ignore"):
        sd = min(np.min(v / Q1), np.min(np.sqrt(a / (2 * Q2))))
        sdd = min(np.min((a - Q2 * sd**2) / Q1), np.min(j / (9 * Q2 * sd)))
        sddd = np.min((j - 3 * Q2 * sd * sdd) / Q1)
    for name, value in (("sd_start", sd_start), ("sd_end", sd_end)):
        if not (0.0 <= value <= sd * (1 + 1e-9)):
            raise TrajectoryError(f"must be in [0, {sd:.6g}] [1/s]", field=name, value=value)
    profile = plan_segment(
        [0.0], [1.0], JointLimits([0.0], [1.0], [sd], [sdd], [sddd]), dt,
        v_start=[min(sd_start, sd)], v_goal=[min(sd_end, sd)],
    )  # fmt: skip

    def evaluate(times: np.ndarray) -> TrajectoryState:
        st = profile.sample(times)
        x = np.clip(st.q, 0.0, 1.0)  # (N, 1)
        d1 = b + 2 * x * c
        return TrajectoryState(
            q0 + x * b + x**2 * c,
            d1 * st.qd,
            2 * c * st.qd**2 + d1 * st.qdd,
            6 * c * st.qd * st.qdd + d1 * st.qddd,
        )

    state = evaluate(profile.t)
    return Trajectory(profile.t, *state, knot_times=(0.0, profile.duration), evaluator=evaluate)


class StraightMoves:
    """Straight tool moves and duration estimates of one arm.

    Args:
        model: The arm.
        ik: Its IK solver (the bent and tracked moves).
        limits: Joint limits of every trajectory.
        options: The planner's settings (``dt``, ``straight_tolerance``).
        ik_local: IK options of a local solve (no restarts).
    """

    def __init__(
        self,
        model: RobotModel,
        ik: IKSolver,
        limits: JointLimits,
        options: PlannerOptions,
        ik_local: IKOptions,
    ) -> None:
        self.model = model
        self.ik = ik
        self.limits = limits
        self.options = options
        self.ik_local = ik_local

    def straight(self, q0: np.ndarray, q1: np.ndarray, T0: np.ndarray, T1: np.ndarray):
        """A straight-line tool motion from ``q0`` to (about) ``T1``.

        The short moves here are nearly straight in joint space too, so the joint line
        ``q0 -> q1`` (:func:`joint_line`) is tried first and kept when FK shows it within
        ``straight_tolerance`` of the tool line; otherwise the line is tracked by IK
        (:func:`kinematics.cartesian.cartesian_segment`), which ends within the IK tolerance.

        Raises:
            InfeasibleMotionError: IK cannot track the line.
        """
        if float(np.max(np.abs(np.asarray(q1) - np.asarray(q0)))) <= 1e-12:
            return plan_segment(q0, q1, self.limits, self.options.dt)
        p0, p1 = T0[:3, 3], T1[:3, 3]
        tol = self.options.straight_tolerance
        if self.deviation(lambda s: q0 + s * (q1 - q0), p0, p1) <= tol:
            return joint_line(q0, q1, self.limits, self.options.dt)
        from kinematics.cartesian import cartesian_segment

        # Bend the joint line through the IK solution of the line's midpoint: a parabola in
        # joint space, usually well within the tolerance.
        T_mid = T1.copy()
        T_mid[:3, 3] = 0.5 * (p0 + p1)
        result = self.ik.solve(T_mid, 0.5 * (q0 + q1), self.ik_local)
        if result.success:
            qm = result.q
            b, c = 4 * qm - 3 * q0 - q1, 2 * q0 + 2 * q1 - 4 * qm
            if self.deviation(lambda s: q0 + s * b + s * s * c, p0, p1) <= tol:
                try:
                    return joint_line(q0, q1, self.limits, self.options.dt, q_mid=qm)
                except TrajectoryError:
                    pass  # the bend leaves a limit: track the line in full below
        length = float(np.linalg.norm(p1 - p0))
        try:
            return cartesian_segment(
                self.model, self.ik, self.model.fk(q0), T1, q0, self.limits, self.options.dt,
                max_step=max(length / 4.0, 1e-3), ik_options=self.ik_local,
            )  # fmt: skip
        except TrajectoryError as error:
            raise InfeasibleMotionError(f"the straight move cannot be tracked: {error}") from error

    def deviation(self, path, p0: np.ndarray, p1: np.ndarray, at=(0.25, 0.5, 0.75)) -> float:
        """Largest distance [m] of the tool from the segment p0-p1 along a joint path q(s),
        sampled at the path parameters ``at``."""
        d = p1 - p0
        length_sq = float(d @ d)
        worst = 0.0
        pm, pd, frame = self.model.pin_model, self.model.pin_data, self.model.tool_frame_id
        for s in at:
            pin.forwardKinematics(pm, pd, np.asarray(path(s), float))
            p = pin.updateFramePlacement(pm, pd, frame).translation
            u = 0.0 if length_sq == 0 else float(np.clip((p - p0) @ d / length_sq, 0.0, 1.0))
            worst = max(worst, float(np.linalg.norm(p - (p0 + u * d))))
        return worst

    def duration(self, q0: np.ndarray, q1: np.ndarray) -> float:
        """Rest-to-rest time [s] of :func:`~kinematics.trajectory.plan_segment` from ``q0`` to
        ``q1`` (the calculation only: no profile is sampled).

        Raises:
            TrajectoryError: Ruckig finds no trajectory.
        """
        q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
        if float(np.max(np.abs(q1 - q0))) <= 1e-12:
            return 0.0
        return compute_segment(q0, q1, self.limits, self.options.dt).duration

    def estimate(self, q0: np.ndarray, q1: np.ndarray) -> float:
        """Expected duration [s] of a straight move: the joint line's when FK shows the line
        straight, else that times :data:`BENT_TIME_FACTOR` (a bent or tracked path must go
        slower: its joint speed along the path varies)."""
        p0, p1 = self.model.fk(q0)[:3, 3], self.model.fk(q1)[:3, 3]
        duration = self.line_duration(q0, q1)
        # The bow of a near-straight line is largest about its middle: one FK is enough here.
        line = lambda s: q0 + s * (q1 - q0)  # noqa: E731
        if self.deviation(line, p0, p1, at=(0.5,)) > self.options.straight_tolerance:
            duration *= BENT_TIME_FACTOR
        return duration

    def line_duration(self, q0: np.ndarray, q1: np.ndarray) -> float:
        """Duration [s] of :func:`joint_line` from ``q0`` to ``q1``: the 1-D path profile's, with
        the limits :func:`joint_line` gives it on a line."""
        dq = np.abs(np.asarray(q1) - np.asarray(q0))
        moving = dq > 1e-12
        if not moving.any():
            return 0.0
        lim = self.limits
        one = JointLimits(
            [0.0],
            [1.0],
            [float(np.min(lim.v_max[moving] / dq[moving]))],
            [float(np.min(lim.a_max[moving] / dq[moving]))],
            [float(np.min(lim.j_max[moving] / dq[moving]))],
        )
        return compute_segment(np.zeros(1), np.ones(1), one, self.options.dt).duration
