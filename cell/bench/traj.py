"""Trajectory benchmark behind ``cell bench traj``: Ruckig segment timing and limit audits.

It draws, from a fixed seed, random state-to-state problems and random 5-waypoint chains within
an arm's limits, plans them with :mod:`kinematics.trajectory`, and audits every sample with
:func:`~kinematics.trajectory.check_limits`. Figures are printed, never asserted in tests.

Timed quantities:

* ``median_us`` / ``p95_us``: one state-to-state segment *calculation*, i.e.
  :func:`~kinematics.trajectory.compute_segment`: our input validation, Ruckig's offline
  ``calculate``, reading the profiles back and the exact position-extrema check. Each problem
  is solved once untimed (to sort out the infeasible ones), then timed :data:`REPEATS` times,
  and its fastest time counts (the machine is shared; scheduler preemption would otherwise
  dominate); ``single_shot_median_us`` is the first of those timings alone.
  Half the problems start at rest (``rest_start_median_us``), half in motion
  (``moving_start_median_us``). Sampling at the control period is not included (it scales with
  the motion's duration); ``plan_median_us`` times a whole calculation plus sampling.
* ``ruckig_median_us``: Ruckig's ``calculate`` alone on the same problems, for reference.
* ``chain_median_ms`` / ``chain_p95_ms``: a whole 5-waypoint :func:`plan_chain` with the default
  ``mean_velocity`` pass-through, sampling included.

Chain quality: ``chain_duration_ratio_*`` is the duration with the default pass-through over the
duration stopping at every waypoint, on the random chains (joints mostly reverse, so little is
gained) and, as ``steady_chain_duration_ratio_median``, on chains whose joints keep their
direction (n / 10 of them).
"""

from __future__ import annotations

import time

import numpy as np

from kinematics.exceptions import TrajectoryError
from kinematics.trajectory import (
    DEFAULT_DT,
    JointLimits,
    Trajectory,
    check_limits,
    compute_segment,
    plan_chain,
)

CHAIN_WAYPOINTS = 5
REPEATS = 5  # timings per state-to-state problem; the fastest counts


def _random_moving_start(rng: np.random.Generator, limits: JointLimits):
    """Start velocity and acceleration up to half the limits that the jerk can keep within
    the velocity limit (redrawn otherwise)."""
    while True:
        v = rng.uniform(-0.5, 0.5, limits.nq) * limits.v_max
        a = rng.uniform(-0.5, 0.5, limits.nq) * limits.a_max
        if np.all(np.abs(v + a * np.abs(a) / (2 * limits.j_max)) <= limits.v_max):
            return v, a


def _ruckig_only_us(limits: JointLimits, problems, dt: float) -> list[float]:
    import ruckig

    otg = ruckig.Ruckig(limits.nq, dt)
    inp = ruckig.InputParameter(limits.nq)
    inp.duration_discretization = ruckig.DurationDiscretization.Discrete
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = limits.v_max, limits.a_max, limits.j_max
    trajectory = ruckig.Trajectory(limits.nq)
    times = []
    for q_start, q_goal, v_start, a_start in problems:
        inp.current_position, inp.target_position = q_start, q_goal
        inp.current_velocity, inp.current_acceleration = v_start, a_start
        start = time.perf_counter()
        otg.calculate(inp, trajectory)
        times.append((time.perf_counter() - start) * 1e6)
    return times


def run_traj_benchmark(arm: str, n: int, seed: int = 0, dt: float = DEFAULT_DT) -> dict:
    """Run the benchmark on one arm and return the JSON-ready figures.

    Args:
        arm: Arm name in ``urdf/arms/`` (or a TOML path).
        n: Number of state-to-state problems, and of chains.
        seed: Seed of the random problems.
        dt: Control period [s].
    """
    from kinematics.model import RobotModel

    model = RobotModel.load(arm)
    limits = JointLimits.from_model(model)
    rng = np.random.default_rng(seed)

    problems = []
    for k in range(n):
        q_start, q_goal = model.random_q(rng), model.random_q(rng)
        if k % 2:  # every other problem starts in motion
            v_start, a_start = _random_moving_start(rng, limits)
        else:
            v_start, a_start = np.zeros(model.nq), np.zeros(model.nq)
        problems.append((q_start, q_goal, v_start, a_start))

    for q_start, q_goal, _, _ in problems[:20]:  # warm-up: imports, caches
        compute_segment(q_start, q_goal, limits, dt)

    calc_us, single_us, plan_us, worst, n_violations, infeasible = [], [], [], 0.0, 0, 0
    rest_us, moving_us = [], []
    end_error = 0.0
    for k, (q_start, q_goal, v_start, a_start) in enumerate(problems):
        moving = bool(k % 2)
        args = (
            (q_start, q_goal, limits, dt, v_start, a_start)
            if moving
            else (q_start, q_goal, limits, dt)
        )
        try:
            compute_segment(*args)
        except TrajectoryError:
            infeasible += 1  # a start velocity that must carry a joint past its limit
            continue
        # The fastest of REPEATS timings of the same problem: on a shared machine, scheduler
        # preemption otherwise dominates a tens-of-microseconds measurement.
        times = []
        for _ in range(REPEATS):
            start = time.perf_counter()
            segment = compute_segment(*args)
            times.append((time.perf_counter() - start) * 1e6)
        single_us.append(times[0])
        calc_us.append(min(times))
        (moving_us if moving else rest_us).append(calc_us[-1])
        start = time.perf_counter()
        segment = compute_segment(*args)
        trajectory = Trajectory.from_evaluator(segment.table, segment.duration, dt)
        plan_us.append((time.perf_counter() - start) * 1e6)
        violations = check_limits(trajectory, limits)
        n_violations += len(violations)
        worst = max([worst, *(v.excess for v in violations)])
        end_error = max(end_error, float(np.max(np.abs(trajectory.q[-1] - q_goal))))
    ruckig_us = _ruckig_only_us(limits, problems, dt)

    chain_ms, ratios, waypoint_error = [], [], 0.0
    for _ in range(n):
        waypoints = np.array([model.random_q(rng) for _ in range(CHAIN_WAYPOINTS)])
        start = time.perf_counter()
        chain = plan_chain(waypoints, limits, dt, pass_through="mean_velocity")
        chain_ms.append((time.perf_counter() - start) * 1e3)
        stop = plan_chain(waypoints, limits, dt, pass_through="zero")
        ratios.append(chain.duration / stop.duration)
        for trajectory in (chain, stop):
            violations = check_limits(trajectory, limits)
            n_violations += len(violations)
            worst = max([worst, *(v.excess for v in violations)])
            indices = [round(knot / dt) for knot in trajectory.knot_times]
            waypoint_error = max(
                waypoint_error, float(np.max(np.abs(trajectory.q[indices] - waypoints)))
            )

    # Steady chains: every joint keeps its direction (what the pass-through rule is for).
    steady_ratios = []
    for _ in range(max(1, n // 10)):
        step = rng.uniform(-0.3, 0.3, model.nq)
        lengths = np.cumsum(rng.uniform(0.5, 1.5, CHAIN_WAYPOINTS - 1))
        waypoints = model.mid_q() + np.vstack([np.zeros(model.nq), lengths[:, None] * step])
        waypoints = np.clip(waypoints, model.q_min, model.q_max)
        chain = plan_chain(waypoints, limits, dt, pass_through="mean_velocity")
        stop = plan_chain(waypoints, limits, dt, pass_through="zero")
        steady_ratios.append(chain.duration / stop.duration)
        violations = check_limits(chain, limits)
        n_violations += len(violations)
        worst = max([worst, *(v.excess for v in violations)])

    return {
        "arm": model.name,
        "nq": model.nq,
        "n": n,
        "seed": seed,
        "dt": dt,
        "median_us": float(np.median(calc_us)),
        "p95_us": float(np.percentile(calc_us, 95)),
        "mean_us": float(np.mean(calc_us)),
        "single_shot_median_us": float(np.median(single_us)),
        "rest_start_median_us": float(np.median(rest_us)),
        "moving_start_median_us": float(np.median(moving_us)),
        "plan_median_us": float(np.median(plan_us)),
        "ruckig_median_us": float(np.median(ruckig_us)),
        "segments_infeasible": infeasible,
        "max_segment_end_error": end_error,
        "chains": n,
        "chain_waypoints": CHAIN_WAYPOINTS,
        "chain_median_ms": float(np.median(chain_ms)),
        "chain_p95_ms": float(np.percentile(chain_ms, 95)),
        "chain_duration_ratio_median": float(np.median(ratios)),
        "chain_duration_ratio_min": float(np.min(ratios)),
        "chain_duration_ratio_max": float(np.max(ratios)),
        "max_waypoint_error": waypoint_error,
        "steady_chains": len(steady_ratios),
        "steady_chain_duration_ratio_median": float(np.median(steady_ratios)),
        "violations": n_violations,
        "max_violation": worst,
    }
