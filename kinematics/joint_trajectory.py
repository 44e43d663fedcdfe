"""Joint trajectories as values: the arm's joint limits, a trajectory sampled at the control
period, and the check of a trajectory against the limits.

Where it sits: :mod:`kinematics.trajectory` plans these with Ruckig (and re-exports them, its
public names); the controller in ``cell/`` executes and checks them.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kinematics.exceptions import TrajectoryError
from kinematics.profiles import TrajectoryState

__all__ = [
    "ATOL",
    "BRAKE_MARGIN",
    "RTOL",
    "JointLimits",
    "LimitViolation",
    "Trajectory",
    "check_limits",
]

# check_limits tolerance: a value counts as a violation when it exceeds its limit by more than
# ATOL + RTOL * |limit|. Ruckig meets its limits to about 1e-12 relative; the closed-form sampling
# adds a few ulps. Anything larger is a real violation.
RTOL = 1e-9
ATOL = 1e-12
BRAKE_MARGIN = 1e-6  # relative: start states this close to a limit may get a Ruckig brake


def float_vector(value: object, size: int | None, name: str) -> NDArray[np.float64]:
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


def readonly(array: NDArray[np.float64]) -> NDArray[np.float64]:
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
        q_min = float_vector(self.q_min, None, "limits.q_min")
        nq = q_min.shape[0]
        if nq == 0:
            raise TrajectoryError("must have at least one joint", field="limits.q_min")
        for name in ("q_min", "q_max", "v_max", "a_max", "j_max"):
            array = float_vector(getattr(self, name), nq, f"limits.{name}")
            if name in ("v_max", "a_max", "j_max"):
                bad = np.flatnonzero(~(np.isfinite(array) & (array > 0.0)))
                if bad.size:
                    raise TrajectoryError(
                        f"joint {int(bad[0])} limit must be finite and > 0",
                        field=f"limits.{name}",
                        value=float(array[bad[0]]),
                    )
            object.__setattr__(self, name, readonly(array))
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
        return readonly(np.zeros(self.nq))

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
        return readonly(np.maximum(lower, -big)), readonly(np.minimum(upper, big))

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
        keep = 1.0 - BRAKE_MARGIN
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
        object.__setattr__(self, "t", readonly(t))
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
            object.__setattr__(self, name, readonly(array))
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
