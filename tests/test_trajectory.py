"""kinematics.trajectory: Ruckig segments and chains, sampled exactly, and the limit checker.

Properties over random limits and states (hypothesis): every sample within every limit, the
motion starts at the start state and ends at the goal, chains hit every waypoint. Independent
references: Ruckig's own ``Trajectory.at_time`` for the sampled states, finite differences of
the acceleration for the jerk, and a hand-built violating trajectory for the checker.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import ruckig
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from kinematics.exceptions import KinematicsError, TrajectoryError
from kinematics.trajectory import (
    DEFAULT_DT,
    JointLimits,
    Trajectory,
    check_limits,
    compute_segment,
    plan_chain,
    plan_segment,
)

SETTINGS = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.filter_too_much]
)
DT = DEFAULT_DT


@st.composite
def limits_strategy(draw, nq=None):
    nq = nq if nq is not None else draw(st.integers(1, 7))
    q_min = np.array(draw(st.lists(st.floats(-3.0, 0.5), min_size=nq, max_size=nq)))
    width = np.array(draw(st.lists(st.floats(0.2, 4.0), min_size=nq, max_size=nq)))
    v = np.array(draw(st.lists(st.floats(0.1, 5.0), min_size=nq, max_size=nq)))
    a = np.array(draw(st.lists(st.floats(0.5, 50.0), min_size=nq, max_size=nq)))
    j = np.array(draw(st.lists(st.floats(5.0, 5000.0), min_size=nq, max_size=nq)))
    return JointLimits(q_min, q_min + width, v, a, j)


def fractions(draw, nq, low=0.0, high=1.0):
    return np.array(draw(st.lists(st.floats(low, high), min_size=nq, max_size=nq)))


@st.composite
def segment_problem(draw):
    limits = draw(limits_strategy())
    nq = limits.nq
    span = limits.q_max - limits.q_min
    q_start = limits.q_min + fractions(draw, nq) * span
    q_goal = limits.q_min + fractions(draw, nq) * span
    moving = draw(st.booleans())
    v_start = fractions(draw, nq, -1.0, 1.0) * limits.v_max if moving else np.zeros(nq)
    a_start = fractions(draw, nq, -1.0, 1.0) * limits.a_max if moving else np.zeros(nq)
    # Keep only start states that can stay within the velocity limit (see _validate_segment).
    v_reach = v_start + a_start * np.abs(a_start) / (2 * limits.j_max)
    assume(np.all(np.abs(v_reach) <= limits.v_max))
    v_goal = fractions(draw, nq, -1.0, 1.0) * limits.v_max if draw(st.booleans()) else np.zeros(nq)
    return limits, q_start, q_goal, v_start, a_start, v_goal


def reference_ruckig(limits, q_start, q_goal, v_start, a_start, v_goal):
    """Ruckig itself, no position limits, for comparison."""
    nq = limits.nq
    otg = ruckig.Ruckig(nq, DT)
    inp = ruckig.InputParameter(nq)
    inp.duration_discretization = ruckig.DurationDiscretization.Discrete
    inp.current_position, inp.current_velocity = q_start, v_start
    inp.current_acceleration, inp.target_position = a_start, q_goal
    inp.target_velocity = v_goal
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = limits.v_max, limits.a_max, limits.j_max
    trajectory = ruckig.Trajectory(nq)
    otg.calculate(inp, trajectory)
    return trajectory


def limits_rates(limits):
    return limits.v_max, limits.a_max, limits.j_max


def assert_close(actual, expected, atol, what):
    error = np.max(np.abs(np.asarray(actual) - np.asarray(expected)))
    assert error <= atol, f"{what}: max error {error:.3g} > {atol:.3g}"


# ---------------------------------------------------------------- segments


@SETTINGS
@given(segment_problem())
def test_segment_samples_within_limits_and_reach_the_goal(problem):
    limits, q_start, q_goal, v_start, a_start, v_goal = problem
    try:
        trajectory = plan_segment(q_start, q_goal, limits, DT, v_start, a_start, v_goal)
    except TrajectoryError as error:
        # Only allowed when the motion really must leave the position range: sample Ruckig's
        # own solution densely (its position_extrema misses extremes inside phases).
        assert "position limits" in str(error)
        reference = reference_ruckig(*problem)
        times = np.linspace(0.0, reference.duration, 4001)
        q = np.array([reference.at_time(t)[0] for t in times])
        # Between samples the position can pass an extreme by at most a d^2/2 + j d^3/6.
        d = times[1] - times[0]
        slack = limits.a_max * d**2 / 2 + limits.j_max * d**3 / 6
        assert np.any(q.max(axis=0) > limits.q_max - slack) or np.any(
            q.min(axis=0) < limits.q_min + slack
        )
        return
    assert check_limits(trajectory, limits) == []
    span = np.maximum(1.0, np.abs(q_goal))
    assert_close(trajectory.q[0], q_start, 1e-12, "start position")
    assert_close(trajectory.qd[0], v_start, 1e-12, "start velocity")
    assert_close(trajectory.qdd[0], a_start, 1e-9, "start acceleration")
    assert_close(trajectory.q[-1] / span, q_goal / span, 1e-8, "end position")
    assert_close(trajectory.qd[-1], v_goal, 1e-7 * np.max(limits.v_max), "end velocity")
    assert_close(trajectory.qdd[-1], 0.0, 1e-7 * np.max(limits.a_max), "end acceleration")
    # Uniform control-period grid; the duration is a whole number of periods.
    if len(trajectory) > 1:
        assert_close(np.diff(trajectory.t), DT, 1e-9, "sample spacing")
    assert trajectory.duration / DT == pytest.approx(round(trajectory.duration / DT), abs=1e-6)
    assert trajectory.knot_times == (0.0, trajectory.duration)


@SETTINGS
@given(segment_problem())
def test_samples_match_ruckig_at_time_and_jerk_matches_finite_differences(problem):
    limits, q_start, q_goal, v_start, a_start, v_goal = problem
    try:
        trajectory = plan_segment(q_start, q_goal, limits, DT, v_start, a_start, v_goal)
    except TrajectoryError:
        return  # covered by the test above
    try:
        reference = reference_ruckig(*problem)
    except ruckig.RuckigError:  # Ruckig's boundary failure: compare with what the retry used
        shaved = JointLimits(
            limits.q_min, limits.q_max, *(x * (1 - 1e-9) for x in limits_rates(limits))
        )
        reference = reference_ruckig(shaved, *problem[1:])
    assert reference.duration == pytest.approx(trajectory.duration, abs=1e-12)
    for k in range(0, len(trajectory), max(1, len(trajectory) // 25)):
        p, v, a = reference.at_time(trajectory.t[k])
        assert_close(trajectory.q[k], p, 1e-9, "position vs Ruckig")
        assert_close(trajectory.qd[k], v, 1e-9, "velocity vs Ruckig")
        assert_close(trajectory.qdd[k], a, 1e-8 * (1 + np.max(limits.a_max)), "acceleration")
    if trajectory.duration == 0.0:
        return
    # Jerk is piecewise constant: central differences of the acceleration agree with it
    # everywhere except within h of a phase switch.
    h = 1e-6
    times = np.linspace(h, trajectory.duration - h, 301)
    numeric = (trajectory.sample(times + h).qdd - trajectory.sample(times - h).qdd) / (2 * h)
    exact = trajectory.sample(times).qddd
    agree = np.abs(numeric - exact) <= 1e-4 * limits.j_max + 1e-6
    assert agree.mean() > 0.9
    assert np.all(np.abs(exact) <= limits.j_max * (1 + 1e-9))


def test_sample_between_grid_points_is_exact_and_bounded():
    limits = JointLimits([-2.0, -2.0], [2.0, 2.0], [1.0, 2.0], [3.0, 3.0], [30.0, 30.0])
    trajectory = plan_segment([0.0, 1.0], [1.5, -1.0], limits)
    state = trajectory.sample(trajectory.t[10])
    np.testing.assert_allclose(state.q, trajectory.q[10], atol=1e-15)
    mid = trajectory.sample(0.5 * (trajectory.t[10] + trajectory.t[11]))
    assert np.all((mid.q - trajectory.q[10]) * (mid.q - trajectory.q[11]) <= 1e-12)
    many = trajectory.sample(np.linspace(0.0, trajectory.duration, 7))
    assert many.q.shape == (7, 2)
    with pytest.raises(TrajectoryError, match="sample time"):
        trajectory.sample(trajectory.duration + 0.1)
    with pytest.raises(TrajectoryError, match="sample time"):
        trajectory.sample(-0.1)


def test_synchronised_joints_finish_together_and_zero_motion_is_one_sample():
    limits = JointLimits([-3.0] * 3, [3.0] * 3, [1.0] * 3, [2.0] * 3, [20.0] * 3)
    trajectory = plan_segment([0.0, 0.0, 0.0], [2.0, 0.1, 0.0], limits)
    # The short joint still moves for the whole duration (time synchronisation).
    moving = np.abs(trajectory.qd[:, 1]) > 1e-9
    assert moving[1] and moving[-2]
    assert np.all(trajectory.q[:, 2] == 0.0)
    still = plan_segment([0.5, 0.5, 0.5], [0.5, 0.5, 0.5], limits)
    assert len(still) == 1 and still.duration == 0.0
    np.testing.assert_array_equal(still.q[0], [0.5, 0.5, 0.5])


def test_position_range_is_exact_inside_constant_acceleration_phases():
    # Coasting up at 1.5 rad/s and back to 0: the turning point lies inside a phase of constant
    # deceleration (where Ruckig 0.19.4's position_extrema reports 0.85 instead of 1.27).
    limits = JointLimits([-5.0], [5.0], [2.0], [1.0], [5.0])
    segment = compute_segment([0.0], [0.0], limits, v_start=[1.5])
    low, high = segment.position_range()
    dense = plan_segment([0.0], [0.0], limits, dt=1e-4, v_start=[1.5]).q[:, 0]
    assert high[0] == pytest.approx(dense.max(), abs=1e-7)
    assert low[0] == pytest.approx(dense.min(), abs=1e-7)
    assert high[0] > 1.2
    with pytest.raises(TrajectoryError, match="joint 0 would leave its position limits"):
        plan_segment([0.0], [0.0], JointLimits([-1.0], [1.0], [2.0], [1.0], [5.0]), v_start=[1.5])


@SETTINGS
@given(segment_problem())
def test_position_range_bounds_dense_samples_tightly(problem):
    limits, q_start, q_goal, v_start, a_start, v_goal = problem
    wide = JointLimits(
        limits.q_min - 100.0, limits.q_max + 100.0, limits.v_max, limits.a_max, limits.j_max
    )
    segment = compute_segment(q_start, q_goal, wide, DT, v_start, a_start, v_goal)
    low, high = segment.position_range()
    if segment.duration == 0.0:
        return
    times = np.linspace(0.0, segment.duration, 2001)
    q = segment.table(times)[0]
    d = times[1] - times[0]
    slack = limits.a_max * d**2 / 2 + limits.j_max * d**3 / 6 + 1e-12
    assert np.all(q.min(axis=0) >= low - 1e-12) and np.all(q.max(axis=0) <= high + 1e-12)
    assert np.all(q.min(axis=0) <= low + slack) and np.all(q.max(axis=0) >= high - slack)


@pytest.mark.parametrize(
    ("v_start", "a_start"),
    [
        ([1.0, -1.0, 0.5], [0.0, 0.0, 2.0]),  # at v_max; at a_max
        ([0.9, -0.9, 0.0], [1.0, -1.0, -2.0]),  # v + a|a|/(2j) = 0.9 + 1/10 = v_max exactly
        ([1.0 + 1e-10, 0.0, 0.0], [0.0, 2.0 * (1 + 1e-10), 0.0]),  # rounding above the limits
    ],
)
def test_start_states_on_the_limits_plan_exactly(v_start, a_start):
    limits = JointLimits([-10.0] * 3, [10.0] * 3, [1.0] * 3, [2.0] * 3, [5.0] * 3)
    q_start, q_goal = [0.0, 0.0, 0.0], [2.0, -2.0, 1.0]
    trajectory = plan_segment(q_start, q_goal, limits, v_start=v_start, a_start=a_start)
    assert check_limits(trajectory, limits, rtol=1e-8) == []
    reference = reference_ruckig(limits, q_start, q_goal, v_start, a_start, [0.0] * 3)
    for k in range(0, len(trajectory), 10):
        p, v, a = reference.at_time(trajectory.t[k])
        assert_close(trajectory.q[k], p, 1e-9, "position vs Ruckig")
        assert_close(trajectory.qd[k], v, 1e-9, "velocity vs Ruckig")


def test_ruckig_boundary_failure_is_retried():
    # Ruckig 0.19.4 itself raises "error in step 1" here: the acceleration would peak at exactly
    # a_max (0.01 = 2 a^3 / j^2). The retry with limits lower by 1e-9 plans it.
    with pytest.raises(ruckig.RuckigError):
        reference_ruckig(
            JointLimits([0.0], [1.0], [1.0], [0.5], [5.0]), [0.5], [0.51], [0.0], [0.0], [0.0]
        )
    limits = JointLimits([0.0, 0.0], [1.0, 1.0], [1.0, 1.0], [0.5, 1.0], [5.0, 5.0])
    trajectory = plan_segment([0.5, 0.0], [0.51, 0.0], limits)
    assert check_limits(trajectory, limits) == []
    assert trajectory.q[-1, 0] == pytest.approx(0.51, abs=1e-12)
    # The solver's limits are restored for the next call.
    assert check_limits(plan_segment([0.0, 0.0], [1.0, 1.0], limits), limits) == []


def test_start_velocity_towards_a_close_limit_is_rejected_with_the_joint():
    limits = JointLimits([-1.0], [1.0], [2.0], [1.0], [10.0])
    with pytest.raises(TrajectoryError, match="joint 0 would leave its position limits"):
        plan_segment([0.9], [0.9], limits, v_start=[2.0])


# ---------------------------------------------------------------- chains


@st.composite
def chain_problem(draw):
    limits = draw(limits_strategy(nq=draw(st.integers(1, 7))))
    m = draw(st.integers(2, 6))
    span = limits.q_max - limits.q_min
    if draw(st.booleans()):
        points = [limits.q_min + fractions(draw, limits.nq) * span for _ in range(m)]
    else:  # monotone, the case non-zero pass-through velocities are for
        steps = np.sort(np.array([fractions(draw, limits.nq) for _ in range(m)]), axis=0)
        points = list(limits.q_min + steps * span)
    return limits, np.array(points)


@SETTINGS
@given(chain_problem(), st.sampled_from(["zero", "mean_velocity"]))
def test_chain_passes_every_waypoint_within_limits(problem, pass_through):
    limits, waypoints = problem
    trajectory = plan_chain(waypoints, limits, DT, pass_through=pass_through)
    assert check_limits(trajectory, limits) == []
    assert len(trajectory.knot_times) == len(waypoints)
    span = np.maximum(1.0, np.abs(waypoints))
    for knot, waypoint, scale in zip(trajectory.knot_times, waypoints, span, strict=True):
        index = round(knot / DT)
        assert trajectory.t[index] == pytest.approx(knot, abs=1e-9)
        assert_close(trajectory.q[index] / scale, waypoint / scale, 1e-7, "waypoint")
        assert_close(trajectory.sample(knot).q / scale, waypoint / scale, 1e-7, "waypoint")
    assert_close(trajectory.qd[-1], 0.0, 1e-7 * np.max(limits.v_max), "end velocity")
    if pass_through == "zero":
        for knot in trajectory.knot_times:
            assert_close(trajectory.sample(knot).qd, 0.0, 1e-7 * np.max(limits.v_max), "stop")
    else:  # never slower than stopping at every waypoint
        assert trajectory.duration <= plan_chain(waypoints, limits, DT, "zero").duration + 1e-9


def test_mean_velocity_chain_flows_through_collinear_waypoints_and_is_faster():
    limits = JointLimits([-3.0] * 2, [3.0] * 2, [1.0, 1.0], [2.0, 2.0], [20.0, 20.0])
    waypoints = np.array([[-2.0, -1.0], [-1.0, -0.5], [0.0, 0.0], [1.0, 0.5], [2.0, 1.0]])
    stop = plan_chain(waypoints, limits, pass_through="zero")
    flow = plan_chain(waypoints, limits, pass_through="mean_velocity")
    assert check_limits(flow, limits) == []
    assert flow.duration < 0.8 * stop.duration
    for knot in flow.knot_times[1:-1]:
        assert np.all(flow.sample(knot).qd > 0.1)  # passes without stopping


def test_chain_reverse_joint_passes_at_zero_velocity():
    limits = JointLimits([-3.0], [3.0], [1.0], [2.0], [20.0])
    trajectory = plan_chain([[0.0], [1.0], [0.0]], limits)
    assert abs(trajectory.sample(trajectory.knot_times[1]).qd[0]) < 1e-9


# ---------------------------------------------------------------- the checker can fail


def test_check_limits_reports_every_violating_sample():
    limits = JointLimits([-2.0, -2.0], [2.0, 2.0], [1.0, 1.5], [2.0, 2.0], [20.0, 20.0])
    ok = plan_segment([-1.5, 1.0], [1.5, -1.0], limits)
    assert check_limits(ok, limits) == []
    # Play it twice as fast: velocity x2, acceleration x4, jerk x8; and shift it out of range.
    fast = Trajectory(ok.t / 2, ok.q + 0.6, 2 * ok.qd, 4 * ok.qdd, 8 * ok.qddd)
    violations = check_limits(fast, limits)
    kinds = {v.kind for v in violations}
    assert kinds == {"position", "velocity", "acceleration", "jerk"}
    for kind, values, bound in (
        ("velocity", fast.qd, limits.v_max),
        ("acceleration", fast.qdd, limits.a_max),
        ("jerk", fast.qddd, limits.j_max),
    ):
        expected = {
            (int(r), int(c))
            for r, c in zip(*np.nonzero(np.abs(values) > bound * 1.000001), strict=True)
        }
        found = {(v.index, v.joint) for v in violations if v.kind == kind}
        assert expected <= found and len(found) == len(
            {
                (int(r), int(c))
                for r, c in zip(*np.nonzero(np.abs(values) > bound * (1 + 1e-9)), strict=True)
            }
        )
    over = [v for v in violations if v.kind == "position"]
    assert all(v.limit == 2.0 and v.value > 2.0 for v in over)
    assert all(v.excess == pytest.approx(v.value - v.limit) for v in over)
    worst = max(violations, key=lambda v: v.excess if v.kind == "velocity" else 0)
    assert worst.time == pytest.approx(fast.t[worst.index])


def test_check_limits_tolerance_is_tight():
    limits = JointLimits([-1.0], [1.0], [1.0], [1.0], [1.0])
    t = np.array([0.0, 1.0])
    at = np.array([[1.0], [1.0]])
    assert check_limits(Trajectory(t, at, at, at, at), limits) == []
    nudged = at * (1 + 1e-6)
    assert len(check_limits(Trajectory(t, nudged, nudged, nudged, nudged), limits)) == 8


# ---------------------------------------------------------------- bad input


LIMITS2 = JointLimits([-1.0, -1.0], [1.0, 1.0], [1.0, 1.0], [1.0, 1.0], [10.0, 10.0])


@pytest.mark.parametrize(
    ("call", "field"),
    [
        (lambda: plan_segment([0.0, np.nan], [0.0, 0.0], LIMITS2), "q_start"),
        (lambda: plan_segment([0.0, 0.0], [0.0, np.inf], LIMITS2), "q_goal"),
        (lambda: plan_segment([0.0], [0.0, 0.0], LIMITS2), "q_start"),
        (lambda: plan_segment([0.0, 0.0], [0.0, 0.0, 0.0], LIMITS2), "q_goal"),
        (lambda: plan_segment([0.0, 0.0], [0.0, 1.5], LIMITS2), "q_goal"),
        (lambda: plan_segment([0.0, 0.0], [0.0, 0.5], LIMITS2, v_start=[0.0, 2.0]), "v_start"),
        (lambda: plan_segment([0.0, 0.0], [0.0, 0.5], LIMITS2, a_start=[1.5, 0.0]), "a_start"),
        # |a| within limits but v + a|a|/(2j) = 0.98 + 1/20 > 1: must overshoot v_max.
        (
            lambda: plan_segment(
                [0.0, 0.0], [0.5, 0.5], LIMITS2, v_start=[0.98, 0.0], a_start=[1.0, 0.0]
            ),
            "a_start",
        ),
        (lambda: plan_segment([0.0, 0.0], [0.0, 0.5], LIMITS2, v_goal=[0.0, -1.1]), "v_goal"),
        (lambda: plan_segment([0.0, 0.0], [0.0, 0.5], LIMITS2, dt=0.0), "dt"),
        (lambda: plan_segment([0.0, 0.0], [0.0, 0.5], LIMITS2, dt=float("nan")), "dt"),
        (lambda: plan_segment([0.0, 0.0], [0.0, 0.5], {"v_max": 1}), "limits"),
        (lambda: plan_chain([[0.0, 0.0]], LIMITS2), "waypoints"),
        (lambda: plan_chain([[0.0, 0.0], [0.0, np.nan]], LIMITS2), "waypoints"),
        (lambda: plan_chain([[0.0, 0.0], [0.0, 3.0]], LIMITS2), "waypoints"),
        (
            lambda: plan_chain([[0.0, 0.0], [0.0, 0.5]], LIMITS2, pass_through="fast"),
            "pass_through",
        ),
        (lambda: JointLimits([0.0], [1.0], [0.0], [1.0], [1.0]), "limits.v_max"),
        (lambda: JointLimits([0.0], [1.0], [1.0], [-1.0], [1.0]), "limits.a_max"),
        (lambda: JointLimits([0.0], [1.0], [1.0], [1.0], [np.inf]), "limits.j_max"),
        (lambda: JointLimits([0.0], [1.0], [1.0], [1.0], [np.nan]), "limits.j_max"),
        (lambda: JointLimits([0.0], [0.0], [1.0], [1.0], [1.0]), "limits.q_max"),
        (lambda: JointLimits([0.0, 0.0], [1.0], [1.0], [1.0], [1.0]), "limits.q_max"),
        (lambda: JointLimits([], [], [], [], []), "limits.q_min"),
        (lambda: LIMITS2.scaled(velocity=1.5), "velocity"),
        (lambda: LIMITS2.scaled(jerk=0.0), "jerk"),
        (lambda: Trajectory(np.array([0.0, 0.0]), *[np.zeros((2, 1))] * 4), "t"),
        (lambda: Trajectory(np.array([0.0, 1.0]), *[np.zeros((3, 1))] * 4), "q"),
        (
            lambda: check_limits(Trajectory(np.array([0.0]), *[np.zeros((1, 3))] * 4), LIMITS2),
            "limits",
        ),
    ],
)
def test_bad_inputs_raise_trajectory_error_naming_the_field(call, field):
    with pytest.raises(TrajectoryError) as info:
        call()
    assert info.value.field == field
    assert isinstance(info.value, KinematicsError)
    assert field.split(".")[-1] in str(info.value)


def test_scalar_rates_apply_to_every_joint():
    a = plan_segment([0.0, 0.0], [0.5, -0.5], LIMITS2, v_start=0, a_start=0.0, v_goal=0)
    b = plan_segment([0.0, 0.0], [0.5, -0.5], LIMITS2)
    np.testing.assert_array_equal(a.q, b.q)
    c = plan_segment([0.0, 0.0], [0.5, 0.5], LIMITS2, v_start=0.2)
    np.testing.assert_allclose(c.qd[0], [0.2, 0.2])


def test_error_names_the_joint_and_the_value():
    with pytest.raises(TrajectoryError, match=r"joint 1 is outside its position limits") as info:
        plan_segment([0.0, 0.0], [0.0, 1.25], LIMITS2)
    assert info.value.value == 1.25
    with pytest.raises(TrajectoryError, match=r"joint 0 limit must be finite and > 0"):
        JointLimits([0.0], [1.0], [1.0], [0.0], [1.0])


# ---------------------------------------------------------------- the real arm


def test_limits_from_the_panda_model_plan_within_limits():
    from kinematics.model import RobotModel

    model = RobotModel.load("panda")
    limits = JointLimits.from_model(model)
    assert limits.nq == model.nq == 7
    np.testing.assert_array_equal(limits.v_max, model.v_max)
    rng = np.random.default_rng(7)
    waypoints = np.array([model.q_home] + [model.random_q(rng) for _ in range(4)])
    trajectory = plan_chain(waypoints, limits)
    assert check_limits(trajectory, limits) == []
    slow = limits.scaled(velocity=0.5, acceleration=0.5, jerk=0.5)
    assert check_limits(plan_chain(waypoints, slow), slow) == []
    segment = compute_segment(model.q_home, waypoints[1], limits)
    assert segment.duration > 0.0 and math.isfinite(segment.duration)


def test_bench_traj_command_prints_json_with_no_violations(capsys):
    import json

    from cell.cli import main

    assert main(["bench", "traj", "--arm", "panda", "--n", "4", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    for key in ("median_us", "p95_us", "max_violation", "chain_median_ms"):
        assert figures[key] >= 0.0
    assert figures["max_violation"] == 0.0 and figures["violations"] == 0
    assert figures["max_waypoint_error"] < 1e-6


def test_a_vanishing_duration_is_still_sampled():
    # Ruckig gives a 1e-244 s segment for a start acceleration of 3e-243: the grid must still
    # start at 0 and end at the duration (it used to be the single time 1e-244).
    limits = JointLimits(np.array([0.0]), np.array([1.0]), np.array([1.0]), np.array([1.0]),
                         np.array([5.0]))  # fmt: skip
    zero = np.array([0.0])
    trajectory = plan_segment(zero, zero, limits, DT, zero, np.array([2.94870321e-243]), zero)
    assert trajectory.t[0] == 0.0 and trajectory.t[-1] == pytest.approx(0.0, abs=1e-12)
    assert np.all(np.diff(trajectory.t) > 0.0)
    assert not check_limits(trajectory, limits)
