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

import functools
import math
import operator
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np
import ruckig
from numpy.typing import ArrayLike, NDArray

from kinematics.exceptions import TrajectoryError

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

# check_limits tolerance: a value counts as a violation when it exceeds its limit by more than
# ATOL + RTOL * |limit|. Ruckig meets its limits to about 1e-12 relative; the closed-form sampling
# adds a few ulps. Anything larger is a real violation.
RTOL = 1e-9
ATOL = 1e-12

PassThrough = Literal["zero", "mean_velocity"]
PASS_THROUGH_CHOICES: tuple[str, ...] = ("zero", "mean_velocity")
# Mean-speed multiples tried at inner waypoints, in order (see plan_chain).
PASS_THROUGH_SCALES: tuple[float, ...] = (3.0, 1.0)


def _float_vector(value: object, size: int | None, name: str) -> NDArray[np.float64]:
    try:
        array = np.array(value, dtype=float, ndmin=1)
    except (TypeError, ValueError) as error:
        raise TrajectoryError("must be a vector of numbers", field=name, value=value) from error
    if array.ndim != 1 or (size is not None and array.shape[0] != size):
        want = f"({size},)" if size is not None else "(n,)"
        raise TrajectoryError(f"must have shape {want}, not {array.shape}", field=name)
    if np.any(np.isnan(array)):
        raise TrajectoryError("must not contain NaN", field=name, value=array.tolist())
    return array


def _readonly(array: NDArray[np.float64]) -> NDArray[np.float64]:
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class JointLimits:
    """Per-joint kinematic limits, in the joint order of the robot model.

    Attributes:
        q_min: Lower position limits [rad] (``-inf`` allowed for unbounded joints), shape (nq,).
        q_max: Upper position limits [rad], ``> q_min``, shape (nq,).
        v_max: Velocity limits [rad/s], finite and ``> 0``.
        a_max: Acceleration limits [rad/s^2], finite and ``> 0``.
        j_max: Jerk limits [rad/s^3], finite and ``> 0``.

    Raises:
        TrajectoryError: mismatched sizes, NaN, ``q_min >= q_max``, or a non-positive or infinite
            velocity, acceleration or jerk limit (the error names the field and joint).
    """

    q_min: NDArray[np.float64]
    q_max: NDArray[np.float64]
    v_max: NDArray[np.float64]
    a_max: NDArray[np.float64]
    j_max: NDArray[np.float64]

    def __post_init__(self) -> None:
        q_min = _float_vector(self.q_min, None, "limits.q_min")
        nq = q_min.shape[0]
        if nq == 0:
            raise TrajectoryError("must have at least one joint", field="limits.q_min")
        for name in ("q_min", "q_max", "v_max", "a_max", "j_max"):
            array = _float_vector(getattr(self, name), nq, f"limits.{name}")
            if name in ("v_max", "a_max", "j_max"):
                bad = np.flatnonzero(~(np.isfinite(array) & (array > 0.0)))
                if bad.size:
                    raise TrajectoryError(
                        f"joint {int(bad[0])} limit must be finite and > 0",
                        field=f"limits.{name}",
                        value=float(array[bad[0]]),
                    )
            object.__setattr__(self, name, _readonly(array))
        bad = np.flatnonzero(~(self.q_min < self.q_max))
        if bad.size:
            i = int(bad[0])
            raise TrajectoryError(
                f"joint {i} needs q_min < q_max",
                field="limits.q_max",
                value=(float(self.q_min[i]), float(self.q_max[i])),
            )

    @property
    def nq(self) -> int:
        """Number of joints."""
        return int(self.q_min.shape[0])

    @functools.cached_property
    def _zeros(self) -> NDArray[np.float64]:
        return _readonly(np.zeros(self.nq))

    @functools.cached_property
    def _state_bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Lower and upper bounds, with tolerance, of the rows (q_start, q_goal, v_start,
        a_start, v_goal) of a segment's boundary states."""
        span = self.q_max - self.q_min
        slack = RTOL * np.where(np.isfinite(span), span, 0.0)
        v_tol = self.v_max * (1.0 + RTOL)
        upper = np.stack(
            [self.q_max + slack, self.q_max + slack, v_tol, self.a_max * (1.0 + RTOL), v_tol]
        )
        lower = np.stack(
            [self.q_min - slack, self.q_min - slack, -v_tol, -self.a_max * (1.0 + RTOL), -v_tol]
        )
        # Finite bounds (unbounded joints get +-float max) so that Inf states fail the check.
        big = np.finfo(float).max
        return _readonly(np.maximum(lower, -big)), _readonly(np.minimum(upper, big))

    @functools.cached_property
    def _state_bounds_lists(self) -> tuple[list[list[float]], list[list[float]]]:
        lower, upper = self._state_bounds
        return lower.tolist(), upper.tolist()

    @functools.cached_property
    def _zeros_list(self) -> list[float]:
        return [0.0] * self.nq

    @functools.cached_property
    def _j_max_list(self) -> list[float]:
        return self.j_max.tolist()

    @functools.cached_property
    def _brake_free_lists(self) -> tuple[list[float], list[float]]:
        """Speeds and accelerations below which Ruckig never brakes (see ``_may_brake``)."""
        keep = 1.0 - _BRAKE_MARGIN
        return (self.v_max * keep).tolist(), (self.a_max * keep).tolist()

    @functools.cached_property
    def _position_bounds(self) -> tuple[list[float], list[float]]:
        """The position rows of :attr:`_state_bounds` as plain lists (for the extrema check)."""
        lower, upper = self._state_bounds
        return lower[0].tolist(), upper[0].tolist()

    @classmethod
    def from_model(cls, model: object) -> JointLimits:
        """Limits of a :class:`kinematics.model.RobotModel` (its ``q_min`` ... ``j_max``)."""
        return cls(model.q_min, model.q_max, model.v_max, model.a_max, model.j_max)

    def scaled(
        self, velocity: float = 1.0, acceleration: float = 1.0, jerk: float = 1.0
    ) -> JointLimits:
        """Copy with velocity, acceleration and jerk limits multiplied by factors in (0, 1]."""
        for name, factor in (
            ("velocity", velocity),
            ("acceleration", acceleration),
            ("jerk", jerk),
        ):
            if not 0.0 < factor <= 1.0:
                raise TrajectoryError("scale factor must be in (0, 1]", field=name, value=factor)
        return JointLimits(
            self.q_min, self.q_max, self.v_max * velocity, self.a_max * acceleration,
            self.j_max * jerk,
        )  # fmt: skip


class TrajectoryState(NamedTuple):
    """Joint state at one instant: ``q`` [rad], ``qd`` [rad/s], ``qdd`` [rad/s^2],
    ``qddd`` [rad/s^3], each shape (nq,) (or (N, nq) for N instants)."""

    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    qdd: NDArray[np.float64]
    qddd: NDArray[np.float64]


Evaluator = Callable[[NDArray[np.float64]], TrajectoryState]


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A joint trajectory sampled at the control period.

    Attributes:
        t: Sample times [s], shape (N,), starting at 0, strictly increasing.
        q: Positions [rad], shape (N, nq).
        qd: Velocities [rad/s], shape (N, nq).
        qdd: Accelerations [rad/s^2], shape (N, nq).
        qddd: Jerks [rad/s^3], shape (N, nq). At an instant where the jerk switches (a Ruckig
            phase boundary) this is the jerk of the phase that starts there.
        knot_times: Times [s] of the waypoints the trajectory passes (start, ..., end).
        evaluator: Exact continuous-time evaluation, when the trajectory was built from an
            analytic model (every planner here does); ``None`` for sample-only trajectories.
    """

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    qdd: NDArray[np.float64]
    qddd: NDArray[np.float64]
    knot_times: tuple[float, ...] = ()
    evaluator: Evaluator | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        if t.ndim != 1 or t.shape[0] < 1:
            raise TrajectoryError("must be a non-empty 1-D array", field="t")
        if not np.all(np.isfinite(t)) or t[0] != 0.0 or np.any(np.diff(t) <= 0.0):
            raise TrajectoryError("must start at 0 and increase strictly", field="t")
        object.__setattr__(self, "t", _readonly(t))
        shape = None
        for name in ("q", "qd", "qdd", "qddd"):
            array = np.asarray(getattr(self, name), dtype=float)
            if array.ndim != 2 or array.shape[0] != t.shape[0]:
                raise TrajectoryError(
                    f"must have shape ({t.shape[0]}, nq), not {array.shape}", field=name
                )
            if shape is not None and array.shape != shape:
                raise TrajectoryError(f"must have shape {shape}, not {array.shape}", field=name)
            shape = array.shape
            if not np.all(np.isfinite(array)):
                raise TrajectoryError("must be finite", field=name)
            object.__setattr__(self, name, _readonly(array))
        object.__setattr__(self, "knot_times", tuple(float(k) for k in self.knot_times))

    @property
    def duration(self) -> float:
        """Duration [s]."""
        return float(self.t[-1])

    @property
    def nq(self) -> int:
        """Number of joints."""
        return int(self.q.shape[1])

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def sample(self, t: float | ArrayLike) -> TrajectoryState:
        """State at time(s) ``t`` [s] in ``[0, duration]``.

        Exact (closed form) when the trajectory has an evaluator; otherwise linear interpolation
        between the stored samples.

        Args:
            t: A time or an array of times [s].

        Returns:
            A :class:`TrajectoryState`; arrays of shape (nq,) for a scalar ``t``, else (N, nq).

        Raises:
            TrajectoryError: a time outside ``[0, duration]`` or not finite.
        """
        times = np.asarray(t, dtype=float)
        scalar = times.ndim == 0
        times = np.atleast_1d(times)
        slack = 1e-9 * max(1.0, self.duration)
        if (
            not np.all(np.isfinite(times))
            or np.any(times < -slack)
            or np.any(times > self.duration + slack)
        ):
            raise TrajectoryError(
                f"sample time must be within [0, {self.duration:.6g}] s", field="t", value=t
            )
        times = np.clip(times, 0.0, self.duration)
        if self.evaluator is not None:
            state = self.evaluator(times)
        else:
            state = TrajectoryState(
                *(
                    np.stack([np.interp(times, self.t, a[:, i]) for i in range(self.nq)], axis=1)
                    for a in (self.q, self.qd, self.qdd, self.qddd)
                )
            )
        if scalar:
            return TrajectoryState(*(a[0] for a in state))
        return state

    @classmethod
    def from_evaluator(
        cls, evaluator: Evaluator, duration: float, dt: float, knot_times: Sequence[float] = ()
    ) -> Trajectory:
        """Sample an exact evaluator on the grid ``0, dt, 2 dt, ...``, ending exactly at
        ``duration`` (the last interval is shorter than ``dt`` unless ``duration`` is a multiple
        of ``dt``)."""
        # A positive duration always gets its end sample, however short (Ruckig returns
        # durations like 1e-244 for a start acceleration that small): the grid is then (0, T).
        n = max(int(math.ceil(duration / dt - 1e-9)), 1 if duration > 0 else 0)
        times = np.arange(n + 1, dtype=float) * dt
        times[-1] = duration  # exact end, free of the rounding in n * dt
        state = evaluator(times)
        return cls(times, *state, knot_times=tuple(knot_times), evaluator=evaluator)


class LimitViolation(NamedTuple):
    """One sample of one joint beyond one limit.

    Attributes:
        kind: ``"position"``, ``"velocity"``, ``"acceleration"`` or ``"jerk"``.
        joint: Joint index (model order).
        index: Sample index.
        time: Sample time [s].
        value: The offending value (position, or signed velocity/acceleration/jerk).
        limit: The bound it crossed (``q_min`` or ``q_max`` for positions, ``+-v_max`` ...).
        excess: How far beyond the bound, in the quantity's unit, ``> 0``.
    """

    kind: str
    joint: int
    index: int
    time: float
    value: float
    limit: float
    excess: float


def check_limits(
    trajectory: Trajectory, limits: JointLimits, rtol: float = RTOL, atol: float = ATOL
) -> list[LimitViolation]:
    """Every sample of every joint that breaks a position, velocity, acceleration or jerk limit.

    A value ``x`` violates a limit ``L`` when it lies beyond it by more than ``atol + rtol |L|``
    (for positions, ``rtol`` scales the joint range). Jerk is the trajectory's own ``qddd``
    (exact from the planner), not a finite difference.

    Args:
        trajectory: The trajectory to check.
        limits: The limits, same joint count.
        rtol: Relative tolerance (default :data:`RTOL`).
        atol: Absolute tolerance (default :data:`ATOL`).

    Returns:
        The violations, ordered by kind, then joint, then sample; empty when there are none.

    Raises:
        TrajectoryError: the joint counts differ.
    """
    if trajectory.nq != limits.nq:
        raise TrajectoryError(
            f"trajectory has {trajectory.nq} joints but the limits have {limits.nq}",
            field="limits",
        )
    violations: list[LimitViolation] = []
    span = np.where(np.isfinite(limits.q_max - limits.q_min), limits.q_max - limits.q_min, 0.0)
    pos_tol = atol + rtol * span
    for name, values, lower, upper, tol in (
        ("position", trajectory.q, limits.q_min, limits.q_max, pos_tol),
        ("velocity", trajectory.qd, -limits.v_max, limits.v_max, atol + rtol * limits.v_max),
        ("acceleration", trajectory.qdd, -limits.a_max, limits.a_max, atol + rtol * limits.a_max),
        ("jerk", trajectory.qddd, -limits.j_max, limits.j_max, atol + rtol * limits.j_max),
    ):
        below = lower - values
        above = values - upper
        bad_rows, bad_joints = np.nonzero((below > tol) | (above > tol))
        for row, joint in sorted(zip(bad_rows.tolist(), bad_joints.tolist(), strict=True),
                                 key=lambda rj: (rj[1], rj[0])):  # fmt: skip
            is_low = below[row, joint] > tol[joint]
            violations.append(
                LimitViolation(
                    kind=name,
                    joint=joint,
                    index=row,
                    time=float(trajectory.t[row]),
                    value=float(values[row, joint]),
                    limit=float(lower[joint] if is_low else upper[joint]),
                    excess=float(below[row, joint] if is_low else above[row, joint]),
                )
            )
    return violations


# --------------------------------------------------------------------------------------------
# Closed-form evaluation of Ruckig profiles


_EPS_V = 1e-12  # [rad/s] velocity residue treated as zero by the extrema fast path
_EPS_A = 1e-9  # [rad/s^2] acceleration residue treated as zero by the extrema fast path


def _is_monotone(v: list[float], a: list[float]) -> bool:
    """Whether the boundary states prove the motion monotone (extremes at its two ends).

    If no boundary velocity is negative, a dip below zero needs an interior velocity minimum,
    i.e. an acceleration crossing from - to + inside a phase (it is linear there); without one
    the motion is monotone. Likewise mirrored. Ruckig leaves ~1e-15 residues at the ends
    (v = -3e-16, a = 1e-17 at rest), so signs are judged with the tolerances EPS_V, EPS_A; what
    they can hide is a motion below EPS_V * duration + EPS_A^2 / (2 j), far below RTOL. This is
    the common case, and it needs neither positions nor phase durations.
    """
    if min(v) >= -_EPS_V:
        previous = a[0]
        for current in a:
            if previous < -_EPS_A and current > _EPS_A:
                return False
            previous = current
        return True
    if max(v) <= _EPS_V:
        previous = a[0]
        for current in a:
            if previous > _EPS_A and current < -_EPS_A:
                return False
            previous = current
        return True
    return False


class _JointPhases(NamedTuple):
    """One joint's solved motion as plain lists: phase durations ``t`` and jerks ``j`` (n each),
    and the states ``p``, ``v``, ``a`` at the n + 1 phase boundaries.

    Plain Python on purpose: for 7 joints and ~8 phases, list arithmetic is several times faster
    than numpy's per-call overhead, and this runs inside every timed segment calculation.
    """

    t: list[float]
    j: list[float]
    p: list[float]
    v: list[float]
    a: list[float]

    @staticmethod
    def from_profile(profile: ruckig.Profile, may_brake: bool) -> _JointPhases:
        """Read one joint's Ruckig profile; ``may_brake=False`` (a start at rest, which never
        needs a brake pre-trajectory) skips reading the brake profile."""
        brake = profile.brake if may_brake else None
        if brake is not None and brake.duration > 0.0:  # the start state had to be braked
            p, v, a = brake.p, brake.v, brake.a
            return _JointPhases(
                [*brake.t, *profile.t],
                [*brake.j, *profile.j],
                [p[0], p[1], *profile.p],
                [v[0], v[1], *profile.v],
                [a[0], a[1], *profile.a],
            )
        return _JointPhases(profile.t, profile.j, profile.p, profile.v, profile.a)

    def position_range(self) -> tuple[float, float]:
        """Exact minimum and maximum position over the motion.

        Extremes lie at phase boundaries or where the velocity ``v + a tau + j tau^2 / 2``
        crosses zero inside a phase: either its sign differs at the two ends, or the
        acceleration (linear in the phase) crosses zero inside and the velocity extreme there
        has the other sign. (Ruckig 0.19.4's own ``position_extrema`` misses extremes inside
        constant-acceleration phases, so it is not used.)
        """
        if _is_monotone(self.v, self.a):
            return min(self.p), max(self.p)
        return self._phase_range()

    def _phase_range(self) -> tuple[float, float]:
        p, v, a = self.p, self.v, self.a
        low, high = min(p), max(p)
        v0, a0 = v[0], a[0]
        # zip: phase k's duration, jerk, start position and end velocity/acceleration.
        for d, jk, pk, v1, a1 in zip(self.t, self.j, p, v[1:], a[1:]):  # noqa: B905
            crossing = (v0 < 0.0) != (v1 < 0.0)
            if not crossing and (a0 < 0.0) != (a1 < 0.0) and jk != 0.0:
                crossing = (v0 - a0 * a0 / (2.0 * jk) < 0.0) != (v0 + v1 < 0.0)
            if crossing:
                if jk == 0.0:
                    roots = (-v0 / a0,) if a0 != 0.0 else ()
                else:
                    disc = a0 * a0 - 2.0 * jk * v0
                    root = math.sqrt(disc) if disc > 0.0 else 0.0
                    roots = ((-a0 + root) / jk, (-a0 - root) / jk)
                for tau in roots:
                    if 0.0 < tau < d:
                        x = pk + tau * (v0 + tau * (a0 / 2.0 + tau * jk / 6.0))
                        low, high = min(low, x), max(high, x)
            v0, a0 = v1, a1
        return low, high


class _PhaseTable:
    """Piecewise-constant-jerk motion of every joint: phase start times and start states.

    For joint ``i`` and phase ``k`` starting at ``start[i, k]`` with state ``(p, v, a)`` and jerk
    ``j``, the motion at ``tau = t - start`` is ``p + v tau + a tau^2/2 + j tau^3/6`` (Ruckig's
    ``integrate``). Start times are absolute (the segment's offset within its chain added).
    """

    def __init__(self, start, p, v, a, j) -> None:
        self.start, self.p, self.v, self.a, self.j = start, p, v, a, j

    @classmethod
    def from_phases(cls, phases: Sequence[_JointPhases], t_offset: float) -> _PhaseTable:
        """Stack per-joint phase lists; shorter ones (no brake) are padded at the end with
        zero-length copies of the final state, which are never selected."""
        width = max(len(ph.t) for ph in phases) + 1  # phases + the held final state
        start = np.empty((len(phases), width))
        p, v, a, j = (np.empty((len(phases), width)) for _ in range(4))
        for i, ph in enumerate(phases):
            n = len(ph.t)
            start[i, 0] = t_offset
            start[i, 1 : n + 1] = np.cumsum(ph.t) + t_offset
            start[i, n + 1 :] = start[i, n]
            p[i, : n + 1], v[i, : n + 1], a[i, : n + 1] = ph.p, ph.v, ph.a
            p[i, n + 1 :], v[i, n + 1 :], a[i, n + 1 :] = ph.p[-1], ph.v[-1], ph.a[-1]
            j[i, :n] = ph.j
            j[i, n:] = 0.0
        return cls(start, p, v, a, j)

    @classmethod
    def at_rest(cls, q: NDArray[np.float64], t_offset: float) -> _PhaseTable:
        """A joint configuration held still (a zero-length segment)."""
        column = np.zeros((q.shape[0], 1))
        return cls(column + t_offset, q[:, None].copy(), column, column.copy(), column.copy())

    def __call__(self, times: NDArray[np.float64]) -> TrajectoryState:
        # Phase index per joint and time: the last phase starting at or before t (Ruckig's
        # upper_bound, so at a switching instant the phase that starts there, and zero-length
        # phases are skipped). Counting by broadcasting evaluates every joint in one pass.
        k = np.count_nonzero(self.start[:, :, None] <= times[None, None, :], axis=1) - 1
        np.maximum(k, 0, out=k)
        tau = times[None, :] - np.take_along_axis(self.start, k, axis=1)
        p, v, a, j = (np.take_along_axis(x, k, axis=1) for x in (self.p, self.v, self.a, self.j))
        return TrajectoryState(
            (p + tau * (v + tau * (a / 2.0 + tau * j / 6.0))).T,
            (v + tau * (a + tau * j / 2.0)).T,
            (a + tau * j).T,
            np.ascontiguousarray(j.T),
        )


class _ChainEvaluator:
    """Exact evaluation of consecutive segments: each time goes to the segment it falls in."""

    def __init__(self, tables: Sequence[_PhaseTable], knot_times: NDArray[np.float64]) -> None:
        self.tables = list(tables)
        self.knot_times = knot_times

    def __call__(self, times: NDArray[np.float64]) -> TrajectoryState:
        # A knot time belongs to the segment that starts there (its state equals the previous
        # segment's end state; the jerk is the new segment's).
        which = np.searchsorted(self.knot_times[1:-1], times, side="right")
        nq = self.tables[0].start.shape[0]
        out = [np.empty((times.shape[0], nq)) for _ in range(4)]
        for s, table in enumerate(self.tables):
            mask = which == s
            if mask.any():
                for target, part in zip(out, table(times[mask]), strict=True):
                    target[mask] = part
        return TrajectoryState(*out)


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
    array = _float_vector(value, nq, name)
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


_BRAKE_MARGIN = 1e-6  # relative: start states this close to a limit may get a Ruckig brake


def _may_brake(v_start: list[float], a_start: list[float], limits: JointLimits) -> bool:
    """Whether Ruckig may prepend a brake pre-trajectory for this (validated) start state.

    Ruckig brakes when ``|a| > a_max``, ``|v| > v_max`` or ``|v + a|a|/(2 j)| > v_max``.
    Validation allows these up to a relative 1e-9 (rounding), so only a start within
    ``_BRAKE_MARGIN`` of a threshold can be braked; only then are the brake profiles read.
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
        self._table: _PhaseTable | None = None
        self.duration = duration
        self.t_offset = t_offset

    def _phases(self) -> list[_JointPhases]:
        return [_JointPhases.from_profile(pr, self._may_brake) for pr in self._profiles]

    @property
    def table(self) -> _PhaseTable:
        """The closed-form description for sampling (built on first use)."""
        if self._table is None:
            if self._profiles is None:
                self._table = _PhaseTable.at_rest(self._q_rest, self.t_offset)
            else:
                self._table = _PhaseTable.from_phases(self._phases(), self.t_offset)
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
            low, high = _JointPhases.from_profile(profile, True).position_range()
        else:
            p, v, a = profile.p, profile.v, profile.a
            if _is_monotone(v, a):
                # Extremes at the ends; Ruckig's end point (not q_goal: it can differ by ~1e-8
                # when arriving with a velocity) is what the samples will show.
                low, high = (p[0], p[-1]) if p[0] <= p[-1] else (p[-1], p[0])
            else:
                low, high = _JointPhases(profile.t, profile.j, p, v, a)._phase_range()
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
    evaluator = _ChainEvaluator([s.table for s in segments], knots)
    return Trajectory.from_evaluator(evaluator, float(knots[-1]), dt, tuple(knots))
