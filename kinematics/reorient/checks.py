"""Checks of the reorientation planner: its inputs, and its motions against the collision world.

Where it sits: the planner's public methods check their arguments here first
(:func:`check_q`, :func:`check_part`, :func:`check_rotations`); the leg search checks key
configurations and sampled trajectories with :class:`MotionChecks`: the arm through the injected
:class:`~kinematics.reorient.types.CollisionChecker`, the held part's box against the table and
the place site's top.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from kinematics.exceptions import InvalidGoalError, KinematicsError
from kinematics.model import RobotModel
from kinematics.reorient.goals import GOAL_KINDS
from kinematics.reorient.options import PlannerOptions
from kinematics.reorient.types import DEFAULT_SITE_SIZE, CollisionChecker, PartBox, PlacementSite
from kinematics.trajectory import Trajectory

__all__ = ["MotionChecks", "check_goal_kinds", "check_part", "check_q", "check_rotations"]


def check_q(model: RobotModel, q: np.ndarray) -> np.ndarray:
    """``q`` checked for size and finiteness, clipped into the position limits."""
    q = model.check_q(q).copy()
    return np.clip(q, model.q_min, model.q_max)


def check_part(part: object, support_z: float | None) -> PartBox:
    """The part's box, checked; with ``support_z`` [m], its bottom snapped onto that support
    (its measured top kept).

    Raises:
        KinematicsError: No ``T_world_part``/``extents_xyz``, not a rigid pose, sizes not
            positive, or a top not above the support.
    """
    try:
        T = np.array(part.T_world_part, dtype=float)
        e = np.array(part.extents_xyz, dtype=float)
    except AttributeError as error:
        raise KinematicsError(
            "part must have T_world_part (4x4) and extents_xyz (3,), like PartEstimate"
        ) from error
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise KinematicsError(f"part.T_world_part must be a finite 4x4, got {T.shape}")
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise KinematicsError("part.T_world_part has no rotation in its upper 3x3")
    if e.shape != (3,) or not np.all(np.isfinite(e)) or np.any(e <= 0):
        raise KinematicsError(f"part.extents_xyz must be 3 positive sizes, got {e.tolist()}")
    if support_z is not None:
        if not math.isfinite(support_z):
            raise KinematicsError(f"pick_support_z must be finite, got {support_z!r}")
        # Keep the measured top, put the bottom on the known support.
        world_h = np.abs(R @ e)[2]
        top = T[2, 3] + world_h / 2
        if top <= support_z:
            raise KinematicsError(
                f"the part's top ({top:.4f} m) is not above pick_support_z={support_z}"
            )
        down_axis = int(np.argmax(np.abs(R[2])))
        e = e.copy()
        e[down_axis] = top - support_z
        T = T.copy()
        T[2, 3] = 0.5 * (top + support_z)
    return PartBox(T, e)


def check_rotations(R_deltas: Sequence[np.ndarray]) -> list[np.ndarray]:
    """The candidate rotations as float arrays, each checked to be a rotation matrix."""
    rotations = []
    for i, R in enumerate(R_deltas):
        R = np.asarray(R, dtype=float)
        if (
            R.shape != (3, 3)
            or not np.all(np.isfinite(R))
            or np.abs(R.T @ R - np.eye(3)).max() > 1e-6
            or np.linalg.det(R) < 0
        ):
            raise KinematicsError(f"R_deltas[{i}] is not a 3x3 rotation matrix")
        rotations.append(R)
    if not rotations:
        raise KinematicsError("R_deltas is empty: give at least one candidate rotation")
    return rotations


def check_goal_kinds(
    goal_kinds: str | Sequence[str] | None, n: int, prism_sides: int | None
) -> list[str]:
    """One goal kind per candidate rotation (a single kind applies to all; default ``"box"``),
    checked against :data:`~kinematics.reorient.goals.GOAL_KINDS`, with ``prism_sides`` an
    int >= 3 when any kind is ``"prism-side"``.

    Raises:
        InvalidGoalError: An unknown kind, a list of the wrong length, or bad ``prism_sides``.
    """
    if goal_kinds is None:
        kinds = ["box"] * n
    elif isinstance(goal_kinds, str):
        kinds = [goal_kinds] * n
    else:
        kinds = list(goal_kinds)
        if len(kinds) != n:
            raise InvalidGoalError(
                f"needs one goal kind per R_delta ({n})", field="goal_kinds", value=kinds
            )
    for i, kind in enumerate(kinds):
        if kind not in GOAL_KINDS:
            raise InvalidGoalError(
                "unknown goal kind", field=f"goal_kinds[{i}]", value=kind, choices=GOAL_KINDS
            )
    wanted = prism_sides is not None or "prism-side" in kinds
    bad = isinstance(prism_sides, bool) or not isinstance(prism_sides, int) or prism_sides < 3
    if wanted and bad:
        raise InvalidGoalError(
            "a prism-side goal needs the prism's side count, an int >= 3",
            field="prism_sides",
            value=prism_sides,
        )
    return kinds


def check_flat_normal(normal: Sequence[float] | None) -> np.ndarray | None:
    """A measured prism flat side (``plan(..., prism_flat_normal=...)``) as a unit (3,) vector,
    or ``None``.

    Raises:
        KinematicsError: Not three finite numbers of non-zero length.
    """
    if normal is None:
        return None
    n = np.asarray(normal, float)
    if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) < 1e-6:
        raise KinematicsError(
            f"prism_flat_normal must be three finite numbers, not all 0, got {normal!r}"
        )
    return n / np.linalg.norm(n)


def checked_samples(q: np.ndarray, step: float) -> list[int]:
    """Indices of the samples checked along a joint path: one each time the joint travel (max
    over joints, summed along the samples, an upper bound of the distance moved) passes a
    multiple of ``step``, and the last."""
    travel = np.concatenate([[0.0], np.cumsum(np.max(np.abs(np.diff(q, axis=0)), axis=1))])
    bucket = np.floor(travel / step)
    return [*(np.flatnonzero(np.diff(bucket) > 0) + 1).tolist(), len(q) - 1]


class MotionChecks:
    """Collision checks of configurations and trajectories.

    Args:
        model: The arm (FK of the held part).
        site: The place site (its top is an obstacle of the held part).
        collision: The arm's collision checker; ``None`` checks nothing.
        options: The planner's settings (``collision_step``, ``held_clearance``).
    """

    def __init__(
        self,
        model: RobotModel,
        site: PlacementSite,
        collision: CollisionChecker | None,
        options: PlannerOptions,
    ) -> None:
        self.model = model
        self.site = site
        self.collision = collision
        self.options = options

    def free(self, q: np.ndarray) -> bool:
        """Whether configuration ``q`` is clear."""
        return self.collision is None or not self.collision.in_collision(q)

    def trajectory_collision(self, trajectory: Trajectory, leaving: bool = False) -> float | None:
        """Time [s] of the first colliding checked sample, or ``None`` when clear.

        With ``leaving``, a motion that starts in collision (the arm stopped against something
        after a tracking error) may leave it: colliding samples before the first clear one are
        allowed, any later one is not.
        """
        if self.collision is None:
            return None
        q = trajectory.q
        escaping = leaving and self.collision.in_collision(q[0])
        for i in checked_samples(q, self.options.collision_step):
            if self.collision.in_collision(q[i]):
                if not escaping:
                    return float(trajectory.t[i])
            else:
                escaping = False
        return None

    def held_clash(
        self,
        trajectory: Trajectory,
        T_tool_part: np.ndarray,
        points_part: np.ndarray,
        site_clearance: float | None = None,
    ) -> float | None:
        """Time [s] of the first checked sample where the held part comes within
        ``held_clearance`` of the table top, or within ``site_clearance`` (default
        ``held_clearance``) of the place site's top, or ``None``.

        The part is its hull points (``points_part``, part frame: box corners, or a prism's
        vertices). The site's top is the square ``size_xy`` (grown by ``held_clearance``) at
        ``top_z``: a part whose xy bounds overlap it must stay above ``top_z + site_clearance``.
        Samples as in :meth:`trajectory_collision`, and the first.
        """
        o, site = self.options, self.site
        clearance = o.held_clearance
        above_site = clearance if site_clearance is None else site_clearance
        size = site.size_xy if site.size_xy is not None else (DEFAULT_SITE_SIZE,) * 2
        lo_site = np.asarray(site.xy) - 0.5 * np.asarray(size) - clearance
        hi_site = np.asarray(site.xy) + 0.5 * np.asarray(size) + clearance
        points = np.asarray(points_part, float)
        q = trajectory.q
        for i in [0, *checked_samples(q, o.collision_step)]:
            T = self.model.fk(q[i]) @ T_tool_part
            world = points @ T[:3, :3].T + T[:3, 3]
            z_low = float(world[:, 2].min())
            lo, hi = world[:, :2].min(axis=0), world[:, :2].max(axis=0)
            over_site = bool(np.all(lo < hi_site) and np.all(hi > lo_site))
            if over_site:
                if z_low < site.top_z + above_site:
                    return float(trajectory.t[i])
            elif z_low < clearance:
                return float(trajectory.t[i])
        return None
