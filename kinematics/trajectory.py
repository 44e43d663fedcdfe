"""Jerk-limited joint trajectories: Ruckig state-to-state segments, chains, and limit checks.

Where it sits: IK (:mod:`kinematics.ik`) turns task poses into joint configurations; this module
turns those configurations into time-parameterised motions sampled at the control period
``dt`` [s], which :mod:`cell` feeds to the PyBullet motors. :mod:`kinematics.cartesian` builds
straight-line motions on the same :class:`Trajectory` type.

The community Ruckig (``ruckig`` 0.19) computes time-optimal, time-synchronised, jerk-limited
state-to-state motions offline (``Ruckig.calculate``). It has no intermediate waypoints (that is
Ruckig Pro, a cloud call) and it ignores position limits, so:

* chains are sequences of state-to-state segments with pass-through velocities chosen here
  (:func:`plan_chain`);
* position limits are enforced by computing each joint's exact position extrema from the
  solved profile (Ruckig 0.19.4's own ``position_extrema`` misses extremes inside
  constant-acceleration phases) and rejecting a motion that leaves ``[q_min, q_max]``;
* a valid problem on which Ruckig's step 1 fails (a boundary between two profile shapes) is
  retried with limits lowered by a relative 1e-9.

Bad input (NaN, wrong sizes, states beyond the limits, non-positive limits) is rejected before
Ruckig sees it, as a :class:`~kinematics.exceptions.TrajectoryError` naming the argument, joint
and value; Ruckig's own exceptions never escape.

Segment durations are rounded up to whole control periods (Ruckig's discrete duration), so every
segment of a chain starts and ends on a sample and the waypoints are hit exactly.

Samples are exact: position, velocity, acceleration and jerk are integrated in closed form from
Ruckig's piecewise-constant-jerk profiles (the same formula as ``Trajectory.at_time``), so
:func:`check_limits` sees Ruckig's true jerk, not a finite difference that would spike at phase
switches and segment joins.
"""

from __future__ import annotations

import math
import operator
from typing import Literal

import numpy as np
import ruckig
from numpy.typing import ArrayLike, NDArray

from kinematics.exceptions import TrajectoryError
from kinematics.joint_trajectory import (
    JointLimits,
    LimitViolation,
    Trajectory,
    check_limits,
    float_vector,
)
from kinematics.profiles import (
    ChainEvaluator,
    JointPhases,
    PhaseTable,
    TrajectoryState,
    is_monotone,
)

__all__ = [
    "DEFAULT_DT",
    "JointLimits",
    "LimitViolation",
    "Trajectory",
    "TrajectoryState",
    "check_limits",
    "Segment",
    "compute_segment",
    "plan_chain",
    "plan_segment",
]

DEFAULT_DT = 1.0 / 240.0  # [s] PyBullet's default simulation step, the cell's control period.


PassThrough = Literal["zero", "mean_velocity"]
PASS_THROUGH_CHOICES: tuple[str, ...] = ("zero", "mean_velocity")
# Mean-speed multiples tried at inner waypoints, in order (see plan_chain).
PASS_THROUGH_SCALES: tuple[float, ...] = (3.0, 1.0)


# --------------------------------------------------------------------------------------------
# Segments


class _Solver:
    """One Ruckig instance per (joint count, dt), reused: construction costs more than a solve.

    Shared per process, so planning is not thread-safe (the cell plans from one thread; process
    pools get their own copies).
    """

    _cache: dict[tuple[int, float], _Solver] = {}

    def __init__(self, nq: int, dt: float) -> None:
        self.otg = ruckig.Ruckig(nq, dt)
        self.inp = ruckig.InputParameter(nq)
        self.inp.duration_discretization = ruckig.DurationDiscretization.Discrete
        self.inp.synchronization = ruckig.Synchronization.Time
        self.inp.target_acceleration = np.zeros(nq)
        self.limits: JointLimits | None = None  # the limits last written into self.inp

    def set_limits(self, limits: JointLimits) -> None:
        if self.limits is not limits:  # writing three vectors costs as much as a solve
            self.inp.max_velocity = limits.v_max
            self.inp.max_acceleration = limits.a_max
            self.inp.max_jerk = limits.j_max
            self.limits = limits

    @classmethod
    def get(cls, nq: int, dt: float) -> _Solver:
        key = (nq, dt)
        solver = cls._cache.get(key)
        if solver is None:
            solver = cls._cache[key] = cls(nq, dt)
        return solver


def _check_dt(dt: float) -> float:
    try:
        dt = float(dt)
    except (TypeError, ValueError) as error:
        raise TrajectoryError("must be a number of seconds", field="dt", value=dt) from error
    if not (math.isfinite(dt) and dt > 0.0):
        raise TrajectoryError("control period must be finite and > 0 s", field="dt", value=dt)
    return dt


def _state(value: object, nq: int, name: str) -> NDArray[np.float64]:
    array = float_vector(value, nq, name)
    if not np.all(np.isfinite(array)):
        raise TrajectoryError("must be finite", field=name, value=array.tolist())
    return array


_STATE_NAMES = ("q_start", "q_goal", "v_start", "a_start", "v_goal")


def _validate_segment_fast(
    q_start, q_goal, limits: JointLimits, v_start, a_start, v_goal
) -> list[list[float]] | None:
    """The five boundary vectors as checked lists, or ``None`` when anything is unusual (then
    :func:`_validate_segment` words the error). Plain Python: for 5 x 7 numbers it beats
    numpy's per-call overhead, and it runs inside every timed calculation."""
    if type(limits) is not JointLimits:
        return None
    nq = limits.nq
    lower, upper = limits._state_bounds_lists
    rows = []
    for value, low, high in zip(
        (q_start, q_goal, v_start, a_start, v_goal), lower, upper, strict=True
    ):
        if value is None:
            rows.append(limits._zeros_list)
            continue
        if type(value) is not np.ndarray or value.shape != (nq,):
            return None
        row = value.tolist()
        # NaN fails both comparisons; Inf fails against the finite bounds.
        if not (all(map(operator.le, low, row)) and all(map(operator.le, row, high))):
            return None
        rows.append(row)
    if a_start is not None:
        # |v + a|a| / (2 j)|: the speed reached while the jerk brings the acceleration to 0.
        reach = [
            abs(v + a * abs(a) / (2.0 * j))
            for v, a, j in zip(rows[2], rows[3], limits._j_max_list)  # noqa: B905 - same nq
        ]
        if not all(map(operator.le, reach, upper[2])):
            return None
    return rows


_SHAVES = (1e-9, 1e-7)  # relative limit reductions retried after a Ruckig step failure


def _calculate_with_shaved_limits(
    solver: _Solver, limits: JointLimits, trajectory: ruckig.Trajectory
) -> ruckig.Result:
    """Retry a calculation that Ruckig 0.19.4 failed on with slightly lower limits.

    Ruckig's step 1 can fail on a valid problem that sits exactly on the boundary between two
    profile shapes (e.g. a 0.01 rad move with a_max = 0.5, j_max = 5, where the acceleration
    peaks at exactly a_max: "error in step 1"). Lowering the velocity, acceleration and jerk
    limits by a relative 1e-9 (then 1e-7) moves it off the boundary; the result still meets the
    true limits.

    Raises:
        TrajectoryError: still failing, with Ruckig's message.
    """
    inp = solver.inp
    message = ""
    try:
        for shave in _SHAVES:
            factor = 1.0 - shave
            inp.max_velocity = (limits.v_max * factor).tolist()
            inp.max_acceleration = (limits.a_max * factor).tolist()
            inp.max_jerk = (limits.j_max * factor).tolist()
            try:
                return solver.otg.calculate(inp, trajectory)
            except ruckig.RuckigError as error:
                message = str(error).strip().replace("\n", " ")
    finally:
        solver.limits = None  # the solver's limits are no longer the caller's: rewrite them
    raise TrajectoryError(f"Ruckig found no trajectory: {message[:300]}", field="q_goal")


def _may_brake(v_start: list[float], a_start: list[float], limits: JointLimits) -> bool:
    """Whether Ruckig may prepend a brake pre-trajectory for this (validated) start state.

    Ruckig brakes when ``|a| > a_max``, ``|v| > v_max`` or ``|v + a|a|/(2 j)| > v_max``.
    Validation allows these up to a relative 1e-9 (rounding), so only a start within
    ``BRAKE_MARGIN`` of a threshold can be braked; only then are the brake profiles read.
    """
    v_keep, a_keep = limits._brake_free_lists
    if any(map(operator.gt, map(abs, v_start), v_keep)):
        return True
    if not any(a_start):
        return False
    if any(map(operator.gt, map(abs, a_start), a_keep)):
        return True
    reach = [
        abs(v + a * abs(a) / (2.0 * j))
        for v, a, j in zip(v_start, a_start, limits._j_max_list)  # noqa: B905 - same nq
    ]
    return any(map(operator.gt, reach, v_keep))


def _validate_segment(
    q_start, q_goal, limits: JointLimits, v_start, a_start, v_goal
) -> NDArray[np.float64]:
    """The five boundary vectors, checked, stacked as rows of a (5, nq) array, or the
    :class:`TrajectoryError` that names the bad argument, joint and value."""
    if not isinstance(limits, JointLimits):
        raise TrajectoryError(f"must be a JointLimits, not {type(limits).__name__}", field="limits")
    nq = limits.nq
    zeros = limits._zeros

    def rate(value):  # a scalar velocity or acceleration applies to every joint (v_start=0)
        if value is None:
            return zeros
        if isinstance(value, int | float) and not isinstance(value, bool):
            return np.full(nq, float(value))
        return value

    values = [q_start, q_goal, rate(v_start), rate(a_start), rate(v_goal)]
    try:
        states = np.array(values, dtype=float)
    except (TypeError, ValueError):
        states = None
    if states is None or states.shape != (5, nq):
        # Slow path: name the bad argument, or accept what only failed to stack (scalars, nq = 1).
        states = np.stack(
            [_state(value, nq, name) for name, value in zip(_STATE_NAMES, values, strict=True)]
        )
    lower, upper = limits._state_bounds
    # Written so that NaN and Inf fail too (the bounds are finite), in one pass.
    outside = ~((states >= lower) & (states <= upper))
    if outside.any():
        row, i = (int(x[0]) for x in np.nonzero(outside))
        if not math.isfinite(states[row, i]):
            raise TrajectoryError(
                "must be finite", field=_STATE_NAMES[row], value=states[row].tolist()
            )
        kind = "position limits" if row < 2 else "limits"
        raise TrajectoryError(
            f"joint {i} is outside its {kind} [{lower[row, i]:.6g}, {upper[row, i]:.6g}]",
            field=_STATE_NAMES[row],
            value=float(states[row, i]),
        )
    # With a_start != 0 the velocity keeps changing while the jerk brings the acceleration to 0;
    # it reaches v + a|a|/(2 j). Beyond v_max no motion can stay within the limits (Ruckig would
    # prepend a brake that violates them).
    if a_start is None:  # v_reach = v_start, checked above
        return states
    v_reach = states[2] + states[3] * np.abs(states[3]) / (2.0 * limits.j_max)
    bad = np.abs(v_reach) > upper[2]
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise TrajectoryError(
            f"joint {i}: start velocity {states[2, i]:.6g} with acceleration {states[3, i]:.6g} "
            f"must overshoot the velocity limit {limits.v_max[i]:.6g} (reaches "
            f"{v_reach[i]:.6g} rad/s before the jerk limit can stop the acceleration)",
            field="a_start",
            value=float(states[3, i]),
        )
    return states


class Segment:
    """One solved state-to-state motion, before sampling.

    Attributes:
        duration: Duration [s], a whole number of control periods.
        t_offset: Start time [s] of the segment within its chain.
    """

    __slots__ = ("_may_brake", "_profiles", "_q_rest", "_table", "duration", "t_offset")

    def __init__(self, profiles, may_brake: bool, q_rest, duration: float, t_offset: float):
        self._profiles = profiles  # Ruckig's per-joint profiles, or None for a zero-length motion
        self._may_brake = may_brake
        self._q_rest = np.asarray(q_rest, dtype=float) if profiles is None else q_rest
        self._table: PhaseTable | None = None
        self.duration = duration
        self.t_offset = t_offset

    def _phases(self) -> list[JointPhases]:
        return [JointPhases.from_profile(pr, self._may_brake) for pr in self._profiles]

    @property
    def table(self) -> PhaseTable:
        """The closed-form description for sampling (built on first use)."""
        if self._table is None:
            if self._profiles is None:
                self._table = PhaseTable.at_rest(self._q_rest, self.t_offset)
            else:
                self._table = PhaseTable.from_phases(self._phases(), self.t_offset)
        return self._table

    def position_range(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Exact per-joint minimum and maximum positions [rad]."""
        if self._profiles is None:
            return self._q_rest.copy(), self._q_rest.copy()
        low, high = zip(*(ph.position_range() for ph in self._phases()), strict=True)
        return np.array(low), np.array(high)


def compute_segment(
    q_start: ArrayLike,
    q_goal: ArrayLike,
    limits: JointLimits,
    dt: float = DEFAULT_DT,
    v_start: ArrayLike | None = None,
    a_start: ArrayLike | None = None,
    v_goal: ArrayLike | None = None,
    t_offset: float = 0.0,
) -> Segment:
    """Validate and solve one state-to-state problem with Ruckig, and check its position
    extrema; no sampling.

    This is the calculation the benchmark times. See :func:`plan_segment` for the arguments.

    Args:
        t_offset: Start time [s] of this segment within a chain.

    Returns:
        The solved :class:`Segment`.
    """
    dt = _check_dt(dt)
    rows = _validate_segment_fast(q_start, q_goal, limits, v_start, a_start, v_goal)
    if rows is None:  # raises with the details, or accepts what the fast path would not read
        rows = _validate_segment(q_start, q_goal, limits, v_start, a_start, v_goal).tolist()
    solver = _Solver.get(limits.nq, dt)
    inp = solver.inp
    # Plain lists convert into Ruckig's vectors ~10x faster than numpy arrays.
    q_start_, q_goal_, v_start_, a_start_, v_goal_ = rows
    inp.current_position = q_start_
    inp.target_position = q_goal_
    inp.current_velocity = v_start_
    inp.current_acceleration = a_start_
    inp.target_velocity = v_goal_
    solver.set_limits(limits)
    trajectory = ruckig.Trajectory(limits.nq)
    try:
        result = solver.otg.calculate(inp, trajectory)
    except ruckig.RuckigError:
        result = _calculate_with_shaved_limits(solver, limits, trajectory)
    if result not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise TrajectoryError(f"Ruckig found no trajectory: {result.name}", field="q_goal")
    if trajectory.duration <= 0.0:  # already there: Ruckig leaves the profiles unset
        return Segment(None, False, q_goal_, 0.0, t_offset)
    moving = (v_start is not None and any(v_start_)) or (a_start is not None and any(a_start_))
    may_brake = moving and _may_brake(v_start_, a_start_, limits)
    profiles = trajectory.profiles[0]
    # Community Ruckig ignores position limits: check the exact extrema ourselves (monotone
    # joints from three lists; the rest phase by phase).
    q_low, q_high = limits._position_bounds
    for i, profile in enumerate(profiles):
        if may_brake and profile.brake.duration > 0.0:
            low, high = JointPhases.from_profile(profile, True).position_range()
        else:
            p, v, a = profile.p, profile.v, profile.a
            if is_monotone(v, a):
                # Extremes at the ends; Ruckig's end point (not q_goal: it can differ by ~1e-8
                # when arriving with a velocity) is what the samples will show.
                low, high = (p[0], p[-1]) if p[0] <= p[-1] else (p[-1], p[0])
            else:
                low, high = JointPhases(profile.t, profile.j, p, v, a)._phase_range()
        if low < q_low[i] or high > q_high[i]:
            culprit = "v_start" if v_start_[i] != 0.0 else "v_goal"
            raise TrajectoryError(
                f"joint {i} would leave its position limits [{limits.q_min[i]:.6g}, "
                f"{limits.q_max[i]:.6g}] rad (reaches [{low:.6g}, {high:.6g}]): the boundary "
                "velocities cannot be braked in the room left",
                field=culprit,
                value=v_start_[i] if culprit == "v_start" else v_goal_[i],
            )
    return Segment(profiles, may_brake, q_goal_, float(trajectory.duration), t_offset)


def plan_segment(
    q_start: ArrayLike,
    q_goal: ArrayLike,
    limits: JointLimits,
    dt: float = DEFAULT_DT,
    v_start: ArrayLike | None = None,
    a_start: ArrayLike | None = None,
    v_goal: ArrayLike | None = None,
) -> Trajectory:
    """Time-optimal, time-synchronised, jerk-limited motion from one state to another.

    Every joint starts at ``(q_start, v_start, a_start)`` and ends together at
    ``(q_goal, v_goal, 0)``; the duration is the shortest that every joint can make within
    ``limits``, rounded up to a whole number of control periods. Samples are at
    ``0, dt, ..., duration``.

    Args:
        q_start: Start positions [rad], shape (nq,), within the position limits.
        q_goal: Goal positions [rad], shape (nq,), within the position limits.
        limits: Joint limits.
        dt: Control period [s] (default :data:`DEFAULT_DT`, 1/240 s).
        v_start: Start velocities [rad/s], shape (nq,), or one number for every joint
            (default 0); ``|v_start| <= v_max``.
        a_start: Start accelerations [rad/s^2], likewise (default 0); ``|a_start| <= a_max``,
            and such that the velocity does not overshoot ``v_max`` before the jerk can stop it.
        v_goal: Goal velocities [rad/s], likewise (default 0); ``|v_goal| <= v_max``.

    Returns:
        The sampled :class:`Trajectory`, with ``knot_times = (0, duration)``.

    Raises:
        TrajectoryError: wrong sizes, NaN/Inf, states outside the limits, a start state whose
            motion must leave the position limits, or a Ruckig failure. The message names the
            argument and the joint.
    """
    segment = compute_segment(q_start, q_goal, limits, dt, v_start, a_start, v_goal)
    return Trajectory.from_evaluator(
        segment.table, segment.duration, _check_dt(dt), (0.0, segment.duration)
    )


# --------------------------------------------------------------------------------------------
# Chains


def _mean_velocity_pass_through(
    waypoints: NDArray[np.float64],
    durations: NDArray[np.float64],
    v_max: NDArray[np.float64],
    scale: float = 1.0,
) -> NDArray[np.float64]:
    """Pass-through velocities: per joint, ``scale`` times the smaller mean speed of the two
    adjacent segments when the joint keeps its direction (capped at ``v_max``), else 0."""
    v = np.zeros_like(waypoints)
    d_in = np.diff(waypoints, axis=0)[:-1]
    d_out = np.diff(waypoints, axis=0)[1:]
    speed_in = scale * np.abs(d_in) / np.maximum(durations[:-1, None], 1e-12)
    speed_out = scale * np.abs(d_out) / np.maximum(durations[1:, None], 1e-12)
    same_direction = d_in * d_out > 0.0
    v[1:-1] = np.where(
        same_direction, np.sign(d_in) * np.minimum(np.minimum(speed_in, speed_out), v_max), 0.0
    )
    return v


def _flow_through(solve, v: NDArray[np.float64], n_seg: int, v_max) -> list[Segment]:
    """Plan every segment of a chain with pass-through velocities ``v`` (waypoints x joints),
    slowing them where a segment does not fit."""
    segments: list[Segment] = []
    k = 0
    while k < n_seg:
        try:
            segments.append(solve(k, v, sum(s.duration for s in segments)))
            k += 1
        except TrajectoryError:
            # Too fast to fit: halve the pass-through velocity at the goal (0 after a few
            # halvings), else at the start, which re-plans the previous segment.
            if np.any(v[k + 1] != 0.0):
                v[k + 1] = _slow_down(v[k + 1], v_max)
            elif np.any(v[k] != 0.0):
                v[k] = _slow_down(v[k], v_max)
                segments.pop()
                k -= 1
            else:
                raise
    return segments


def _slow_down(v: NDArray[np.float64], v_max: NDArray[np.float64]) -> NDArray[np.float64]:
    """Half the velocities; 0 once they are below 1/16 of a scale-1 guess (about v_max / 64)."""
    half = 0.5 * v
    return np.where(np.abs(half) < v_max / 64.0, 0.0, half)


def plan_chain(
    waypoints: ArrayLike,
    limits: JointLimits,
    dt: float = DEFAULT_DT,
    pass_through: PassThrough = "mean_velocity",
) -> Trajectory:
    """Jerk-limited motion through a sequence of joint waypoints, from rest to rest.

    The free Ruckig has no intermediate waypoints, so the chain is a sequence of state-to-state
    segments; what matters is the velocity chosen at each inner waypoint (acceleration there is
    0):

    * ``"zero"``: stop at every waypoint. Always feasible, slowest.
    * ``"mean_velocity"`` (default): plan the zero-velocity chain first to get each segment's
      synchronised duration ``T_k``; then a joint that keeps its direction through waypoint
      ``i`` passes it at ``sign(d) * min(c |d_in| / T_in, c |d_out| / T_out, v_max)``: ``c``
      times the smaller of its mean speeds over the two adjacent segments (a joint reversing
      passes at 0), for ``c = 3`` and ``c = 1`` (:data:`PASS_THROUGH_SCALES`). On the Panda,
      ``c = 3`` alone cut chains of steady moves to ~0.70 of the stopping time
      (``c = 1``: 0.86, ``c = 2``: 0.76), while ``c >= 4`` made the time-synchronised joints
      detour to arrive with their speeds and lost. Every segment is re-planned with these
      boundary states; where one does not fit (its exact position extrema leave the limits, or
      Ruckig fails) the velocity at its goal, then at its start, is halved (0 after a few
      halvings) and the affected segments re-planned. The fastest of the candidates and the
      stopping chain is returned: never slower than ``"zero"``, and feasible whenever it is.

    Segments are whole numbers of ``dt`` long, so every waypoint is hit exactly by a sample.

    Args:
        waypoints: Joint configurations [rad], shape (M, nq), ``M >= 2``, within the limits.
        limits: Joint limits.
        dt: Control period [s].
        pass_through: ``"zero"`` or ``"mean_velocity"``.

    Returns:
        The sampled :class:`Trajectory`; ``knot_times`` are the waypoint times.

    Raises:
        TrajectoryError: bad waypoints (shape, NaN, outside limits), unknown ``pass_through``
            (the message lists the choices), or an infeasible segment.
    """
    dt = _check_dt(dt)
    if pass_through not in PASS_THROUGH_CHOICES:
        raise TrajectoryError(
            f"unknown pass-through rule; valid choices: {', '.join(PASS_THROUGH_CHOICES)}",
            field="pass_through",
            value=pass_through,
        )
    if not isinstance(limits, JointLimits):
        raise TrajectoryError(f"must be a JointLimits, not {type(limits).__name__}", field="limits")
    try:
        points = np.array(waypoints, dtype=float)
    except (TypeError, ValueError) as error:
        raise TrajectoryError("must be an (M, nq) array", field="waypoints") from error
    if points.ndim != 2 or points.shape[0] < 2 or points.shape[1] != limits.nq:
        raise TrajectoryError(
            f"must have shape (M >= 2, {limits.nq}), not {points.shape}", field="waypoints"
        )
    if not np.all(np.isfinite(points)):
        raise TrajectoryError("must be finite", field="waypoints")

    def solve(k: int, v: NDArray[np.float64], t0: float) -> Segment:
        try:
            return compute_segment(
                points[k], points[k + 1], limits, dt, v_start=v[k], v_goal=v[k + 1], t_offset=t0
            )
        except TrajectoryError as error:
            raise TrajectoryError(
                f"segment {k} (waypoint {k} -> {k + 1}): {error}", field="waypoints"
            ) from error

    n_seg = points.shape[0] - 1
    v = np.zeros_like(points)
    segments: list[Segment] = []
    for k in range(n_seg):
        segments.append(solve(k, v, sum(s.duration for s in segments)))
    if pass_through == "mean_velocity" and n_seg > 1:
        durations = np.array([s.duration for s in segments])
        best, best_duration = segments, float(durations.sum())
        for scale in PASS_THROUGH_SCALES:
            v = _mean_velocity_pass_through(points, durations, limits.v_max, scale)
            flowing = _flow_through(solve, v, n_seg, limits.v_max)
            total = sum(s.duration for s in flowing)
            if total < best_duration:
                best, best_duration = flowing, total
        segments = best
    knots = np.concatenate([[0.0], np.cumsum([s.duration for s in segments])])
    evaluator = ChainEvaluator([s.table for s in segments], knots)
    return Trajectory.from_evaluator(evaluator, float(knots[-1]), dt, tuple(knots))
