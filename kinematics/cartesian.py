"""Straight-line Cartesian motions: a tool path tracked by IK, then timed within the joint limits.

Where it sits: the pick-place planner asks for straight approaches and retreats (down onto a part,
up after the grasp). This module turns a start and a goal tool pose into a joint
:class:`~kinematics.trajectory.Trajectory` whose tool point moves along the straight segment,
sampled at the control period like every other motion the cell executes.

Method:

1. **Path.** ``p(s) = p_start + s (p_goal - p_start)`` and
   ``R(s) = R_start exp(s log(R_start^T R_goal))`` (slerp), ``s`` in ``[0, 1]``, cut into
   ``M`` equal steps of at most ``max_step`` [m] and ``max_angle_step`` [rad].
2. **Tracking.** IK at each point, seeded with the previous solution and without random restarts,
   so the joint path stays on one branch. A failed solve, or a joint step larger than
   ``max_joint_step`` between neighbouring points (a branch jump), raises
   :class:`~kinematics.exceptions.CartesianPathError` with the failing path fraction.
3. **Joint path.** A cubic spline ``q(s)`` through the IK points (not-a-knot). Its derivatives
   are bounded exactly per joint from the spline coefficients:
   ``Q1 = max |q'|``, ``Q2 = max |q''|``, ``Q3 = max |q'''|``.
4. **Timing.** With ``s(t)``, the chain rule gives

   .. math::
       \\dot q = q' \\dot s,\\quad
       \\ddot q = q'' \\dot s^2 + q' \\ddot s,\\quad
       \\dddot q = q''' \\dot s^3 + 3 q'' \\dot s \\ddot s + q' \\dddot s.

   So ``|qd| <= v``, ``|qdd| <= a`` and ``|qddd| <= j`` hold for every joint when
   ``sd <= v / Q1``, ``Q2 sd^2 + Q1 sdd <= a`` and ``Q3 sd^3 + 3 Q2 sd sdd + Q1 sddd <= j``.
   We split each budget: ``sd_max = min(v / Q1, sqrt(a / (2 Q2)), cbrt(j / (3 Q3)))``, then
   ``sdd_max = min((a - Q2 sd_max^2) / Q1, j / (9 Q2 sd_max))``, then
   ``sddd_max = (j - Q3 sd_max^3 - 3 Q2 sd_max sdd_max) / Q1`` (minimum over joints), and plan
   ``s`` from rest at 0 to rest at 1 with a 1-D jerk-limited Ruckig profile under these limits.
   This is guaranteed but conservative (the worst joint and the worst path point set the pace
   for the whole path, each term at its own maximum), so the profile is then sped up
   uniformly, ``s(lambda t)`` (velocities scale by ``lambda``, accelerations ``lambda^2``, jerks
   ``lambda^3``), until the most loaded joint uses 98 % of a limit, measured on a grid 4x finer
   than the samples; the faster timing is kept only if it passes that dense check and
   :func:`~kinematics.trajectory.check_limits`. Either way the returned samples are verified
   with :func:`~kinematics.trajectory.check_limits`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from kinematics.exceptions import CartesianPathError, RotationError, TrajectoryError
from kinematics.rotations import _as_transform, rotation_distance, slerp_matrix
from kinematics.trajectory import (
    DEFAULT_DT,
    JointLimits,
    Trajectory,
    TrajectoryState,
    check_limits,
    plan_segment,
)

__all__ = ["CartesianPath", "cartesian_segment", "track_cartesian_path"]

# How far the robot's pose at q_start may be from T_world_start.
START_POSITION_TOLERANCE = 1e-4  # [m]
START_ROTATION_TOLERANCE = 1e-3  # [rad]


class CartesianPath(NamedTuple):
    """An IK-tracked straight tool path: path parameters and joint configurations.

    Attributes:
        s: Path parameters, shape (M + 1,), ``0 = s_0 < ... < s_M = 1``.
        q: IK solutions [rad], shape (M + 1, nq); ``q[0]`` is the start configuration.
        T_world_tool: The target tool poses, shape (M + 1, 4, 4).
    """

    s: NDArray[np.float64]
    q: NDArray[np.float64]
    T_world_tool: NDArray[np.float64]


def _pose(value: ArrayLike, name: str) -> NDArray[np.float64]:
    try:
        return _as_transform(value, name)
    except RotationError as error:
        raise TrajectoryError(str(error), field=name) from error


def _positive(value: float, name: str) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError) as error:
        raise TrajectoryError("must be a number", field=name, value=value) from error
    if not (math.isfinite(value) and value > 0.0):
        raise TrajectoryError("must be finite and > 0", field=name, value=value)
    return value


def track_cartesian_path(
    model,
    ik,
    T_world_start: ArrayLike,
    T_world_goal: ArrayLike,
    q_start: ArrayLike,
    max_step: float = 0.005,
    max_angle_step: float = 0.05,
    max_joint_step: float = 0.2,
    ik_options=None,
) -> CartesianPath:
    """Steps 1 and 2 of the module docstring: the straight path solved by IK point by point.

    Args:
        model: The arm (:class:`kinematics.model.RobotModel`).
        ik: An IK solver for ``model`` (``solve(T_world_target, q_seed, options) -> IKResult``).
        T_world_start: Start tool pose, 4x4; must be the pose of ``q_start`` (1e-4 m, 1e-3 rad).
        T_world_goal: Goal tool pose, 4x4.
        q_start: Start configuration [rad], shape (nq,).
        max_step: Largest tool translation between path points [m].
        max_angle_step: Largest tool rotation between path points [rad].
        max_joint_step: Largest joint motion between neighbouring points [rad] before it counts
            as a jump to another IK branch.
        ik_options: Options for every solve; default ``IKOptions(max_restarts=0,
            time_budget=0.05, budget_clock="cpu")`` (restarts would allow jumps between branches).

    Raises:
        TrajectoryError: malformed poses or arguments, or ``q_start`` not at ``T_world_start``.
        CartesianPathError: IK failed, or jumped, at some path fraction.
    """
    T_start = _pose(T_world_start, "T_world_start")
    T_goal = _pose(T_world_goal, "T_world_goal")
    max_step = _positive(max_step, "max_step")
    max_angle_step = _positive(max_angle_step, "max_angle_step")
    max_joint_step = _positive(max_joint_step, "max_joint_step")
    try:
        q0 = np.array(q_start, dtype=float)
    except (TypeError, ValueError) as error:
        raise TrajectoryError("must be a joint vector", field="q_start") from error
    if q0.shape != (model.nq,) or not np.all(np.isfinite(q0)):
        raise TrajectoryError(
            f"must be {model.nq} finite joint positions", field="q_start", value=q0.tolist()
        )
    if ik_options is None:
        from kinematics.ik.base import IKOptions

        # Warm-started solves converge in a few iterations; the generous budget only keeps a
        # busy machine's scheduling hiccups from turning into spurious failures.
        ik_options = IKOptions(max_restarts=0, time_budget=0.05, budget_clock="cpu")

    T_at_start = np.asarray(model.fk(q0), dtype=float)
    position_gap = float(np.linalg.norm(T_at_start[:3, 3] - T_start[:3, 3]))
    rotation_gap = rotation_distance(T_at_start[:3, :3], T_start[:3, :3])
    if position_gap > START_POSITION_TOLERANCE or rotation_gap > START_ROTATION_TOLERANCE:
        raise TrajectoryError(
            f"the tool at q_start is {position_gap * 1e3:.3f} mm and {rotation_gap:.4f} rad from "
            f"T_world_start (tolerance {START_POSITION_TOLERANCE * 1e3:g} mm, "
            f"{START_ROTATION_TOLERANCE:g} rad)",
            field="q_start",
        )

    length = float(np.linalg.norm(T_goal[:3, 3] - T_start[:3, 3]))
    angle = rotation_distance(T_start[:3, :3], T_goal[:3, :3])
    if length < 1e-9 and angle < 1e-9:  # nothing to track: the path is the start point
        n_points = 5
        return CartesianPath(
            np.linspace(0.0, 1.0, n_points),
            np.tile(q0, (n_points, 1)),
            np.tile(T_start, (n_points, 1, 1)),
        )
    # At least 4 steps so the spline has curvature to fit; more when the path is long.
    n_steps = max(  # (the 1e-9 keeps 0.1 m / 5 mm at 20 steps despite rounding)
        4, math.ceil(length / max_step - 1e-9), math.ceil(angle / max_angle_step - 1e-9)
    )
    s = np.linspace(0.0, 1.0, n_steps + 1)
    q = np.empty((n_steps + 1, model.nq))
    poses = np.empty((n_steps + 1, 4, 4))
    q[0], poses[0] = q0, T_start
    for k in range(1, n_steps + 1):
        T = np.eye(4)
        T[:3, :3] = slerp_matrix(T_start[:3, :3], T_goal[:3, :3], float(s[k]))
        T[:3, 3] = T_start[:3, 3] + s[k] * (T_goal[:3, 3] - T_start[:3, 3])
        poses[k] = T
        result = ik.solve(T, q[k - 1], ik_options)
        if not result.success:
            raise CartesianPathError(
                f"IK did not reach the path point (errors {result.position_error:.2e} m, "
                f"{result.rotation_error:.2e} rad)",
                fraction=float(s[k]),
                reason="ik",
                q_last=q[k - 1].copy(),
            )
        step = np.abs(np.asarray(result.q) - q[k - 1])
        if np.max(step) > max_joint_step:
            joint = int(np.argmax(step))
            raise CartesianPathError(
                f"joint {joint} jumped {step[joint]:.3f} rad between neighbouring path points "
                f"(limit max_joint_step = {max_joint_step:g} rad): another IK branch",
                fraction=float(s[k]),
                reason="jump",
                q_last=q[k - 1].copy(),
            )
        q[k] = result.q
    return CartesianPath(s, q, poses)


def _spline_bounds(spline: CubicSpline) -> tuple[NDArray[np.float64], ...]:
    """Exact per-joint maxima of ``|q'|``, ``|q''|``, ``|q'''|`` over a cubic spline.

    On a piece ``q = c0 x^3 + c1 x^2 + c2 x + c3``, ``x`` in ``[0, h]``: ``q'`` is a parabola
    (extremes at the ends or at ``x = -c1 / (3 c0)``), ``q''`` is linear (extremes at the ends),
    ``q'''`` is constant.
    """
    c0, c1, c2 = spline.c[0], spline.c[1], spline.c[2]  # (pieces, nq)
    h = np.diff(spline.x)[:, None]
    d1_start = np.abs(c2)
    d1_end = np.abs(3 * c0 * h**2 + 2 * c1 * h + c2)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_vertex = np.where(c0 != 0.0, -c1 / (3 * c0), -1.0)
    inside = (x_vertex > 0.0) & (x_vertex < h)
    x_vertex = np.where(inside, x_vertex, 0.0)
    d1_vertex = np.where(inside, np.abs(3 * c0 * x_vertex**2 + 2 * c1 * x_vertex + c2), 0.0)
    Q1 = np.max(np.maximum(np.maximum(d1_start, d1_end), d1_vertex), axis=0)
    Q2 = np.max(np.maximum(np.abs(2 * c1), np.abs(6 * c0 * h + 2 * c1)), axis=0)
    Q3 = np.max(np.abs(6 * c0), axis=0)
    return Q1, Q2, Q3


def _path_rate_limits(Q1, Q2, Q3, limits: JointLimits) -> tuple[float, float, float]:
    """The (sd_max, sdd_max, sddd_max) split of the module docstring, step 4."""
    v, a, j = limits.v_max, limits.a_max, limits.j_max
    with np.errstate(divide="ignore"):
        sd = min(np.min(v / Q1), np.min(np.sqrt(a / (2 * Q2))), np.min(np.cbrt(j / (3 * Q3))))
        sdd = min(np.min((a - Q2 * sd**2) / Q1), np.min(j / (9 * Q2 * sd)))
        sddd = np.min((j - Q3 * sd**3 - 3 * Q2 * sd * sdd) / Q1)
    return float(sd), float(sdd), float(sddd)


class _CartesianEvaluator:
    """Exact q(s(t)) and its time derivatives by the chain rule."""

    def __init__(self, spline: CubicSpline, s_trajectory: Trajectory) -> None:
        self.spline = spline
        self.s_trajectory = s_trajectory

    def __call__(self, times: NDArray[np.float64]) -> TrajectoryState:
        s, sd, sdd, sddd = (x[:, 0] for x in self.s_trajectory.sample(times))
        s = np.clip(s, 0.0, 1.0)  # Ruckig lands on 1 to ~1e-15; never extrapolate the spline
        q = self.spline(s)
        d1, d2, d3 = (self.spline(s, k) for k in (1, 2, 3))
        sd_, sdd_, sddd_ = sd[:, None], sdd[:, None], sddd[:, None]
        return TrajectoryState(
            q,
            d1 * sd_,
            d2 * sd_**2 + d1 * sdd_,
            d3 * sd_**3 + 3 * d2 * sd_ * sdd_ + d1 * sddd_,
        )


SPEEDUP_MARGIN = 0.98  # fraction of the binding limit the uniform speed-up aims at


def _timed(spline: CubicSpline, sd: float, sdd: float, sddd: float, dt: float) -> Trajectory:
    """q(s(t)) with s a rest-to-rest jerk-limited Ruckig profile under (sd, sdd, sddd)."""
    s_trajectory = plan_segment([0.0], [1.0], JointLimits([0.0], [1.0], [sd], [sdd], [sddd]), dt)
    evaluator = _CartesianEvaluator(spline, s_trajectory)
    duration = s_trajectory.duration
    return Trajectory.from_evaluator(evaluator, duration, dt, (0.0, duration))


def _limit_usage(trajectory: Trajectory, limits: JointLimits) -> float:
    """The uniform time compression the binding limit allows, as a usage ratio:
    ``max(|qd|/v, sqrt(|qdd|/a), cbrt(|qddd|/j))`` over joints, on a grid 4x finer than the
    samples (so a peak between samples is not missed)."""
    times = np.linspace(0.0, trajectory.duration, 4 * len(trajectory) + 1)
    state = trajectory.evaluator(times)
    return max(
        float(np.max(np.abs(state.qd) / limits.v_max)),
        float(np.sqrt(np.max(np.abs(state.qdd) / limits.a_max))),
        float(np.cbrt(np.max(np.abs(state.qddd) / limits.j_max))),
    )


def time_cartesian_path(path: CartesianPath, limits: JointLimits, dt: float) -> Trajectory:
    """Steps 3 and 4 of the module docstring: spline and time a tracked path.

    Raises:
        TrajectoryError: the timed path breaks a limit (a spline between IK points that sit on
            a position limit can overshoot it), with the first violation.
    """
    if limits.nq != path.q.shape[1]:
        raise TrajectoryError(
            f"limits have {limits.nq} joints, the path {path.q.shape[1]}", field="limits"
        )
    spline = CubicSpline(path.s, path.q, axis=0, bc_type="not-a-knot")
    Q1, Q2, Q3 = _spline_bounds(spline)
    if not np.any(Q1 > 1e-12):  # no joint moves (start pose = goal pose): stay put
        q = path.q[:1]
        zeros = np.zeros_like(q)
        return Trajectory(np.zeros(1), q, zeros, zeros, zeros, knot_times=(0.0, 0.0))
    sd, sdd, sddd = _path_rate_limits(Q1, Q2, Q3, limits)
    trajectory = _timed(spline, sd, sdd, sddd, dt)
    # The bound above holds everywhere but is conservative (worst joint, worst path point, each
    # term at its own maximum). Speed the whole profile up uniformly, s(lambda t), so the most
    # loaded joint reaches SPEEDUP_MARGIN of a limit on a 4x finer grid than the samples; keep
    # the result only if it then passes the same dense check and check_limits.
    usage = _limit_usage(trajectory, limits)
    if usage < SPEEDUP_MARGIN / 1.02:
        lam = SPEEDUP_MARGIN / usage
        faster = _timed(spline, sd * lam, sdd * lam**2, sddd * lam**3, dt)
        if _limit_usage(faster, limits) <= 1.0 and not check_limits(faster, limits):
            trajectory = faster
    violations = check_limits(trajectory, limits)
    if violations:
        first = violations[0]
        raise TrajectoryError(
            f"the timed Cartesian path breaks {len(violations)} limit(s); first: joint "
            f"{first.joint} {first.kind} {first.value:.6g} beyond {first.limit:.6g} at "
            f"t = {first.time:.4f} s",
            field="T_world_goal",
        )
    return trajectory


def cartesian_segment(
    model,
    ik,
    T_world_start: ArrayLike,
    T_world_goal: ArrayLike,
    q_start: ArrayLike,
    limits: JointLimits,
    dt: float = DEFAULT_DT,
    max_step: float = 0.005,
    max_angle_step: float = 0.05,
    max_joint_step: float = 0.2,
    ik_options=None,
) -> Trajectory:
    """A straight-line tool motion from rest to rest, within the joint limits.

    The tool point moves along the segment from ``T_world_start`` to ``T_world_goal``
    (orientation by slerp), tracked by IK to the solver's tolerance at every path point, with a
    cubic joint spline in between (sub-millimetre deviation at the default 5 mm step).

    Args:
        model: The arm (:class:`kinematics.model.RobotModel`).
        ik: Its IK solver (:func:`kinematics.ik.make_ik`).
        T_world_start: Start tool pose, 4x4; the pose of ``q_start``.
        T_world_goal: Goal tool pose, 4x4.
        q_start: Start configuration [rad], shape (nq,).
        limits: Joint limits (:meth:`JointLimits.from_model`).
        dt: Control period [s].
        max_step: Largest tool translation between IK points [m].
        max_angle_step: Largest tool rotation between IK points [rad].
        max_joint_step: Joint step between IK points that counts as a branch jump [rad].
        ik_options: IK options for the tracking; default no restarts.

    Returns:
        The sampled :class:`~kinematics.trajectory.Trajectory`, ``knot_times = (0, duration)``.

    Raises:
        TrajectoryError: bad arguments, or a timed path that would break a limit.
        CartesianPathError: IK failed or jumped; ``fraction`` says where along the path.
    """
    if not isinstance(limits, JointLimits):
        raise TrajectoryError(f"must be a JointLimits, not {type(limits).__name__}", field="limits")
    if limits.nq != model.nq:
        raise TrajectoryError(
            f"limits have {limits.nq} joints, the model {model.nq}", field="limits"
        )
    path = track_cartesian_path(
        model,
        ik,
        T_world_start,
        T_world_goal,
        q_start,
        max_step,
        max_angle_step,
        max_joint_step,
        ik_options,
    )
    return time_cartesian_path(path, limits, dt)
