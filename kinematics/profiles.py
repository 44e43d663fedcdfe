"""Closed-form evaluation of Ruckig's time-optimal profiles: the state of a joint trajectory at
any times, and the exact position extremes of each joint's profile.

Where it sits: :class:`kinematics.trajectory.Segment` and :func:`kinematics.trajectory.plan_chain`
read their trajectories here, one vectorised table per segment (no Ruckig call per sample).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import ruckig
from numpy.typing import NDArray

__all__ = ["ChainEvaluator", "JointPhases", "PhaseTable", "TrajectoryState", "is_monotone"]


class TrajectoryState(NamedTuple):
    """Joint state at one instant: ``q`` [rad], ``qd`` [rad/s], ``qdd`` [rad/s^2],
    ``qddd`` [rad/s^3], each shape (nq,) (or (N, nq) for N instants)."""

    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    qdd: NDArray[np.float64]
    qddd: NDArray[np.float64]


_EPS_V = 1e-12  # [rad/s] velocity residue treated as zero by the extrema fast path
_EPS_A = 1e-9  # [rad/s^2] acceleration residue treated as zero by the extrema fast path


def is_monotone(v: list[float], a: list[float]) -> bool:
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


class JointPhases(NamedTuple):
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
    def from_profile(profile: ruckig.Profile, may_brake: bool) -> JointPhases:
        """Read one joint's Ruckig profile; ``may_brake=False`` (a start at rest, which never
        needs a brake pre-trajectory) skips reading the brake profile."""
        brake = profile.brake if may_brake else None
        if brake is not None and brake.duration > 0.0:  # the start state had to be braked
            p, v, a = brake.p, brake.v, brake.a
            return JointPhases(
                [*brake.t, *profile.t],
                [*brake.j, *profile.j],
                [p[0], p[1], *profile.p],
                [v[0], v[1], *profile.v],
                [a[0], a[1], *profile.a],
            )
        return JointPhases(profile.t, profile.j, profile.p, profile.v, profile.a)

    def position_range(self) -> tuple[float, float]:
        """Exact minimum and maximum position over the motion.

        Extremes lie at phase boundaries or where the velocity ``v + a tau + j tau^2 / 2``
        crosses zero inside a phase: either its sign differs at the two ends, or the
        acceleration (linear in the phase) crosses zero inside and the velocity extreme there
        has the other sign. (Ruckig 0.19.4's own ``position_extrema`` misses extremes inside
        constant-acceleration phases, so it is not used.)
        """
        if is_monotone(self.v, self.a):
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


class PhaseTable:
    """Piecewise-constant-jerk motion of every joint: phase start times and start states.

    For joint ``i`` and phase ``k`` starting at ``start[i, k]`` with state ``(p, v, a)`` and jerk
    ``j``, the motion at ``tau = t - start`` is ``p + v tau + a tau^2/2 + j tau^3/6`` (Ruckig's
    ``integrate``). Start times are absolute (the segment's offset within its chain added).
    """

    def __init__(self, start, p, v, a, j) -> None:
        self.start, self.p, self.v, self.a, self.j = start, p, v, a, j

    @classmethod
    def from_phases(cls, phases: Sequence[JointPhases], t_offset: float) -> PhaseTable:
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
    def at_rest(cls, q: NDArray[np.float64], t_offset: float) -> PhaseTable:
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


class ChainEvaluator:
    """Exact evaluation of consecutive segments: each time goes to the segment it falls in."""

    def __init__(self, tables: Sequence[PhaseTable], knot_times: NDArray[np.float64]) -> None:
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
