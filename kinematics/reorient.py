"""Reorientation planning: from a part's box pose and a goal rotation to pick-place trajectories.

Where it sits: perception estimates the part's box (pose and size) from camera 1, the learning
service gives a rotation Θ and the cell turns it into world-frame candidate rotations ``R_delta``
(``R_world_part_goal = R_delta @ R_world_part_pick``). This module chooses a grasp and builds the
motion: approach, grasp, lift, transfer/rotate, place, retreat, each a jerk-limited
:class:`~kinematics.trajectory.Trajectory` that :mod:`cell` executes with the PyBullet motors.

Model of the tool (``PlannerOptions.tool``):

* ``"suction"`` (default): a suction cup at the model's tool point (``RobotModel.fk(q)``, the arm
  config's tool frame with its fixed offset). The tool's +z points out of the cup, so a cup on a
  face has tool z = minus the face's outward normal. Rolls about the face normal come in steps
  of ``roll_step_deg``.
* ``"gripper"``: the arm's own parallel gripper (Panda), tool point ``panda_hand_tcp`` between
  the fingertips. A grasp is named by the face the fingers enter past (tool z = minus its
  normal, from above, or from the side at the place site) and a roll in 90° steps that picks the
  pair of opposite faces the fingers close on (:mod:`kinematics.grasps`). The width between
  them must fit the opening (URDF finger limits) with ``gripper_clearance`` each side, the
  closing axis must be horizontal at pick and place (no finger under the part), and the TCP
  goes to the part's centre along the approach, with the fingertips short of the support.
  The tool actions are the suction's: ``"attach"`` closes the fingers (``Tool.grip``),
  ``"detach"`` opens them (``Tool.release``). Along the transfer the held part's box is checked
  against the table and the place site's top (``check_held_part``), and an approach that sweeps
  the open fingers through the pedestal goes over it.

Search, cheapest test first (planning target: 50 ms a cycle):

1. For every candidate rotation the goal pose on the place site follows: the face that ends
   lowest rests on the site's top, centred on its xy. A rotation that leaves no face down is
   rejected.
2. Grasps: every face but the one on the support at pick and the one on the support at the goal,
   not facing down at either end (the tool would point up), and no side grasp on a face lower
   than ``side_grasp_min_height`` (the reach maps: a horizontal hand near the table hits it).
   For each face, IK of the two key poses (grasp at pick, place at the goal), seeded from the
   neighbouring pose, then from fixed station seeds (home, and the tool down or horizontal in 8
   directions at the place site); the pick IK is shared by all candidates. When the last joint's
   axis is the tool z axis (Panda, UR), each roll is the roll-0 solution with the last joint
   turned, so rolls cost no IK (a roll that leaves the last joint's range is solved itself).
3. Key configurations are checked against the injected :class:`CollisionChecker` and ranked by
   the Ruckig time of approach + transfer.
4. The best ``max_detailed`` get all six waypoints (pre-grasp, grasp, lift, pre-place, place,
   retreat) by IK, collision checks, and Ruckig durations of the whole chain; the shortest wins.
5. Only the winner gets sampled trajectories, collision-checked densely (every
   ``collision_step`` of joint travel); a transfer that collides is retried through a raised
   via point. The straight moves (grasp, lift, place, retreat) are in-phase joint lines
   (:func:`joint_line`) when FK shows them within ``straight_tolerance`` of the tool's line,
   else parabolas through the IK solution of the line's midpoint, else tracked by IK
   (:func:`kinematics.cartesian.cartesian_segment`).

Plans are deterministic: they depend on their inputs only (no cache of earlier solutions).

Regrasp: when no candidate can be done in one pick-place (a 180° flip with a top grasp), the
rotation is split into a 90° tilt about a horizontal axis of the part onto the place site
(``R_first``) and the rest (``R_rest = R_delta @ R_first^T``). Both legs' waypoints are checked
(IK and collisions); the plan returned is the *first leg* with trajectories, with
``needs_regrasp=True`` and a :class:`RegraspInfo`. The cell re-measures the part with camera 2
and calls :meth:`ReorientationPlanner.plan_second_leg`, which maps the measured box frame onto
the predicted one (the nearest box symmetry) and plans the remaining rotation from where the part
really lies, to the same final orientation.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np
import pinocchio as pin
import ruckig

from kinematics.exceptions import (
    ConfigError,
    KinematicsError,
    NoFeasiblePlanError,
    TrajectoryError,
)
from kinematics.grasps import ParallelGripperSpec, closing_axis, gripper_from_model
from kinematics.ik.base import IKOptions, IKSolver
from kinematics.model import RobotModel
from kinematics.rotations import make_T, rotation_distance
from kinematics.trajectory import (
    DEFAULT_DT,
    JointLimits,
    Trajectory,
    TrajectoryState,
    compute_segment,
    plan_chain,
    plan_segment,
)

__all__ = [
    "APPROACH",
    "DEFAULT_SITE_SIZE",
    "GRASP",
    "HOME",
    "LIFT",
    "MOTION_KINDS",
    "PLACE",
    "RETREAT",
    "TOOLS",
    "TRANSFER",
    "CollisionChecker",
    "Grasp",
    "Motion",
    "PartBox",
    "PickPlacePlan",
    "PlacementSite",
    "PlannerOptions",
    "RegraspInfo",
    "ReorientationPlanner",
    "joint_line",
]

APPROACH, GRASP, LIFT, TRANSFER, PLACE, RETREAT, HOME = (
    "approach",
    "grasp",
    "lift",
    "transfer",
    "place",
    "retreat",
    "home",
)
MOTION_KINDS = (APPROACH, GRASP, LIFT, TRANSFER, PLACE, RETREAT, HOME)
ATTACH, DETACH = "attach", "detach"
TOOLS = ("suction", "gripper")  # PlannerOptions.tool
DEFAULT_SITE_SIZE = 0.10  # [m] side of the place site's top when PlacementSite.size_xy is None

# Faces of a box in its own frame: name -> (axis, sign of the outward normal).
FACES: dict[str, tuple[int, int]] = {
    "+x": (0, 1),
    "-x": (0, -1),
    "+y": (1, 1),
    "-y": (1, -1),
    "+z": (2, 1),
    "-z": (2, -1),
}
# A straight move whose joint line is not straight enough takes about this much longer (measured
# on the Panda and UR5 approach/lift/place moves: 1.2-1.35).
BENT_TIME_FACTOR = 1.3
_DOWN_COS = math.cos(math.radians(10.0))  # a face rests on a support within 10° of straight down


@runtime_checkable
class CollisionChecker(Protocol):
    """What the planner needs from a collision checker (the cell injects a PyBullet one).

    ``in_collision(q)`` is True when configuration ``q`` (model order) brings the arm into the
    table, a station or itself. Parts are not modelled: the cup touching its part is wanted.
    """

    def in_collision(self, q: np.ndarray) -> bool: ...


class PartBox(NamedTuple):
    """The part as a box: pose of its centre and its size along its own axes.

    ``perception.pose.PartEstimate`` has these two fields and is accepted as is.

    Attributes:
        T_world_part: (4, 4) pose of the box centre.
        extents_xyz: (3,) side lengths along the part frame's x, y, z [m].
    """

    T_world_part: np.ndarray
    extents_xyz: np.ndarray


@dataclass(frozen=True)
class PlacementSite:
    """Where parts are placed: the top of the place/regrasp pedestal.

    Attributes:
        xy: Centre of the top face in the world [m].
        top_z: World height of the top face [m].
        size_xy: Side lengths of the top face along world x and y [m], for the held-part check
            (``PlannerOptions.check_held_part``); ``None``: unknown, taken as
            :data:`DEFAULT_SITE_SIZE` square.
    """

    xy: tuple[float, float]
    top_z: float
    size_xy: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        xy = tuple(float(v) for v in self.xy)
        if len(xy) != 2 or not all(math.isfinite(v) for v in xy) or not math.isfinite(self.top_z):
            raise KinematicsError(f"PlacementSite needs finite xy (2) and top_z, got {self}")
        object.__setattr__(self, "xy", xy)
        object.__setattr__(self, "top_z", float(self.top_z))
        if self.size_xy is not None:
            size = tuple(float(v) for v in self.size_xy)
            if len(size) != 2 or not all(math.isfinite(v) and v > 0 for v in size):
                raise KinematicsError(
                    f"PlacementSite.size_xy must be two sizes > 0 [m], got {self.size_xy!r}"
                )
            object.__setattr__(self, "size_xy", size)


@dataclass(frozen=True)
class PlannerOptions:
    """Geometry and search settings of the planner.

    Attributes:
        approach_offset: Pre-grasp stand-off along the face normal [m].
        retreat_offset: Retreat after release, back along the tool axis [m].
        lift_height: Straight lift after the grasp, and the pre-place height above the place
            pose, in world +z [m].
        place_clearance: The part is released this high above the support [m].
        press_depth: For grasps from above, the cup's tip is aimed this far inside the grasped
            face [m], so it really touches (it presses the part onto its support).
        side_standoff: For side grasps, the tip stops this far short of the face [m]: pressing
            sideways would push the part along its support. It must stay below the cup's attach
            distance (``cell.tool.SuctionSpec.attach_distance``, 6 mm by default).
        roll_step_deg: Tool rolls about the face normal: 0, step, 2 step, ... < 360 [deg].
        side_grasp_min_height: Side grasps (tool more than 45° from vertical) are tried only on
            faces whose centre is at least this high above world z = 0 (the table top) [m], at
            pick and at place. The reach maps (SPEC "Near the table") show the wrist and hand
            hit the table with a horizontal tool a few centimetres above it, so these IK solves
            would only fail; 0 tries every side grasp.
        max_detailed: Grasp candidates (best by the cheap estimate) that get all waypoints.
        collision_step: Largest joint travel between two collision-checked samples [rad].
        straight_tolerance: Largest distance of a straight move's tool point from its line [m].
        transfer_via_height: When the direct joint-space transfer collides, it is retried through
            a via point this high above the higher of its ends [m].
        dt: Control period of the trajectories [s].
        ik_tolerance: IK position tolerance [m] (rotation: ``ik_tolerance * 10`` rad).
        ik_restarts: Random restarts of an IK solve from the seed cache (a local solve from a
            neighbouring waypoint has none). Iteration counts, not time, bound the solves, so a
            plan does not depend on the machine's load.
        ik_time_budget: Safety cap on one IK solve [s].
        tool: ``"suction"`` (a cup at the model's tool point) or ``"gripper"`` (the arm's own
            parallel gripper, Panda only; the model's tool point must be the TCP between the
            fingertips, ``panda_hand_tcp``). See :mod:`kinematics.grasps`.
        grasp_depth: Gripper: the most the TCP goes past the approach face [m]; it goes to the
            part's centre (half its extent along the approach) when that is less, and less
            still on a part too thin for the fingertips: they keep ``finger_support_clearance``
            from the far face (the support). The pads reach about a centimetre either side of
            the TCP; Panda's palm is 34 mm behind it, so 25 mm keeps it clear of the part.
        gripper_clearance: Gripper: the open fingers clear each gripped face by at least this
            [m] (perception error of the width), so ``width + 2 clearance <= opening``.
        finger_support_clearance: Gripper: fingertips stop this far short of the face opposite
            the approach face [m] (on a grasp from above, the support under the part).
        check_held_part: Check the held part's box along the transfer: its corners stay
            ``held_clearance`` above the table top (world z = 0) and, where it overlaps the
            place site's top (grown by the clearance), above that top; a transfer that fails
            is retried through the raised via point. ``None``: on for the gripper (a part
            held by friction is knocked out of the fingers by a scrape), off for suction.
        held_clearance: Clearance of the held part's box in that check [m].
    """

    approach_offset: float = 0.06  # [m]
    retreat_offset: float = 0.06  # [m]
    lift_height: float = 0.08  # [m]
    place_clearance: float = 0.003  # [m]
    press_depth: float = 0.002  # [m]
    side_standoff: float = 0.002  # [m]
    roll_step_deg: float = 90.0  # [deg]
    side_grasp_min_height: float = 0.08  # [m]
    max_detailed: int = 4
    collision_step: float = 0.05  # [rad]
    straight_tolerance: float = 0.003  # [m]
    transfer_via_height: float = 0.12  # [m]
    dt: float = DEFAULT_DT  # [s]
    ik_tolerance: float = 1e-4  # [m]
    ik_restarts: int = 1
    ik_time_budget: float = 0.05  # [s]
    tool: str = "suction"
    grasp_depth: float = 0.025  # [m]
    gripper_clearance: float = 0.008  # [m]
    finger_support_clearance: float = 0.004  # [m]
    check_held_part: bool | None = None
    held_clearance: float = 0.02  # [m]

    def __post_init__(self) -> None:
        if self.tool not in TOOLS:
            raise ConfigError(
                "unknown tool", field="PlannerOptions.tool", value=self.tool, choices=TOOLS
            )
        positive = (
            "approach_offset",
            "retreat_offset",
            "lift_height",
            "collision_step",
            "straight_tolerance",
            "transfer_via_height",
            "dt",
            "ik_tolerance",
            "ik_time_budget",
        )
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise KinematicsError(f"PlannerOptions.{name} must be > 0, got {value!r}")
        for name in (
            "place_clearance",
            "press_depth",
            "side_standoff",
            "side_grasp_min_height",
            "grasp_depth",
            "gripper_clearance",
            "finger_support_clearance",
            "held_clearance",
        ):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise KinematicsError(f"PlannerOptions.{name} must be >= 0, got {value!r}")
        step = self.roll_step_deg
        if not (isinstance(step, int | float) and 0 < step <= 360 and (360 / step) % 1 < 1e-9):
            raise KinematicsError(
                f"PlannerOptions.roll_step_deg must divide 360 (90, 180, 360, ...), got {step!r}"
            )
        if not isinstance(self.ik_restarts, int) or self.ik_restarts < 0:
            raise KinematicsError(
                f"PlannerOptions.ik_restarts must be an int >= 0, got {self.ik_restarts!r}"
            )
        if self.check_held_part not in (None, True, False):
            raise KinematicsError(
                "PlannerOptions.check_held_part must be None, True or False, got "
                f"{self.check_held_part!r}"
            )
        if not isinstance(self.max_detailed, int) or self.max_detailed < 1:
            raise KinematicsError(
                f"PlannerOptions.max_detailed must be an int >= 1, got {self.max_detailed!r}"
            )


class Grasp(NamedTuple):
    """A grasp on the part box: the suction cup on a face, or the gripper's fingers entering
    past a face (the approach face) and closing on the pair of faces the roll chooses
    (:func:`kinematics.grasps.closing_axis`).

    Attributes:
        face: Face of the part frame: ``"+x"``, ``"-x"``, ``"+y"``, ``"-y"``, ``"+z"``, ``"-z"``.
        roll_deg: Roll of the tool about the face normal [deg].
        T_part_tool: (4, 4) tool pose in the part frame (fixed while the part is held).
        width: Gripper: the part's extent between the fingers [m]; ``None`` for suction.
    """

    face: str
    roll_deg: float
    T_part_tool: np.ndarray
    width: float | None = None


class Motion(NamedTuple):
    """One motion of a plan.

    Attributes:
        kind: One of :data:`MOTION_KINDS`.
        trajectory: The joint trajectory, from rest to rest.
        tool_action: What the tool does when the motion ends: ``None``, ``"attach"`` (switch the
            suction on: the cup touches the face; gripper: close the fingers, ``Tool.grip``) or
            ``"detach"`` (release; gripper: open the fingers, ``Tool.release``).
        T_world_tool_goal: The tool pose the motion ends at, or ``None`` for a joint goal.
    """

    kind: str
    trajectory: Trajectory
    tool_action: str | None
    T_world_tool_goal: np.ndarray | None


class RegraspInfo(NamedTuple):
    """The rest of a rotation that needs a regrasp through the place site.

    Attributes:
        R_first: The world rotation the first leg applies (a 90° tilt).
        R_remaining: The world rotation still to apply from the intermediate pose.
        T_world_part_intermediate: (4, 4) predicted part pose after the first leg (at rest).
        R_world_part_final: (3, 3) final orientation of the *original* part frame.
        extents_xyz: The part's box size, original frame.
        second_leg_estimate: Ruckig time [s] of the second leg's waypoint chain as checked from
            the predicted intermediate pose (IK and collisions of every waypoint pass).
    """

    R_first: np.ndarray
    R_remaining: np.ndarray
    T_world_part_intermediate: np.ndarray
    R_world_part_final: np.ndarray
    extents_xyz: np.ndarray
    second_leg_estimate: float


class PickPlacePlan(NamedTuple):
    """A planned pick-place (one leg of a reorientation, or a reject drop).

    Attributes:
        motions: The motions in order; execute each trajectory, then its tool action.
        T_world_part_goal: (4, 4) where the part is released (drop: above the bin).
        grasp: The chosen grasp.
        R_delta: (3, 3) the world rotation this leg applies to the part.
        candidate_index: Index of the chosen rotation in the caller's candidate list.
        duration: Total trajectory time [s].
        planning_time: Wall-clock planning time [s], a regrasp's second leg included.
        regrasps: Regrasps in the whole reorientation (0 or 1).
        needs_regrasp: Whether a second leg must follow (see ``regrasp``).
        regrasp: The second leg's data, when ``needs_regrasp``.
        rejections: Per candidate, why grasps were rejected (the search's diagnostics).
        q_end: Configuration at the end of the last motion.
    """

    motions: tuple[Motion, ...]
    T_world_part_goal: np.ndarray
    grasp: Grasp
    R_delta: np.ndarray
    candidate_index: int
    duration: float
    planning_time: float
    regrasps: int
    needs_regrasp: bool
    regrasp: RegraspInfo | None
    rejections: dict[str, list[str]]
    q_end: np.ndarray


class _Candidate(NamedTuple):
    index: int  # candidate rotation
    face: str
    roll: float  # [rad]
    R_delta: np.ndarray
    T_goal: np.ndarray  # part pose at release
    T_part_tool: np.ndarray
    q_grasp: np.ndarray  # roll 0 at the pick
    q_place: np.ndarray | None  # roll 0 at the place pose (None: only this roll solved there)
    q_grasp_r: np.ndarray  # this roll at the pick
    q_place_r: np.ndarray  # this roll at the place pose
    estimate: float  # [s] cheap time estimate
    width: float | None = None  # [m] gripper: the part's extent between the fingers
    extents: np.ndarray | None = None  # [m] the part's box (held-part check)


def _translate(T: np.ndarray, d: np.ndarray) -> np.ndarray:
    out = T.copy()
    out[:3, 3] = T[:3, 3] + d
    return out


def _roll_T(angle: float) -> np.ndarray:
    """4x4 rotation about the tool's own z axis."""
    T = np.eye(4)
    T[:3, :3] = _rot_z(angle)
    return T


def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _axis_angle(axis: Sequence[float], angle: float) -> np.ndarray:
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def _tilts(R_world_part: np.ndarray) -> dict[str, np.ndarray]:
    """World rotations of 90° about the part's horizontal axes: a regrasp's first steps.

    Tilting about a horizontal box axis keeps a face down, so the intermediate pose rests.
    """
    tilts = {}
    names = "xyz"
    for axis in range(3):
        direction = R_world_part[:, axis]
        if abs(direction[2]) < 0.1:
            for sign, label in ((1.0, "+"), (-1.0, "-")):
                tilts[f"tilt {label}90 about part {names[axis]}"] = _axis_angle(
                    direction, sign * math.pi / 2
                )
    return tilts


def _signed_permutations() -> list[np.ndarray]:
    """The 24 rotations that map the axes of a box onto its axes."""
    out = []
    for perm in ((0, 1, 2), (1, 2, 0), (2, 0, 1), (0, 2, 1), (2, 1, 0), (1, 0, 2)):
        for signs in np.ndindex(2, 2, 2):
            M = np.zeros((3, 3))
            for row, col in enumerate(perm):
                M[row, col] = 1.0 if signs[row] == 0 else -1.0
            if np.linalg.det(M) > 0:
                out.append(M)
    return out


_BOX_SYMMETRIES = _signed_permutations()


def joint_line(
    q0: np.ndarray,
    q1: np.ndarray,
    limits: JointLimits,
    dt: float,
    q_mid: np.ndarray | None = None,
) -> Trajectory:
    """Rest-to-rest motion along a joint path: the line ``q0 -> q1``, or the parabola through
    ``q_mid`` at its half.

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
        TrajectoryError: No joint moves, or the path leaves the position limits.
    """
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
    profile = plan_segment([0.0], [1.0], JointLimits([0.0], [1.0], [sd], [sdd], [sddd]), dt)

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


class ReorientationPlanner:
    """Plans pick-rotate-place motions of one arm between the pick pose and the place site.

    Args:
        model: The arm.
        ik: An IK solver of that model (``make_ik(model, "qp")``).
        limits: Joint limits for every trajectory (``JointLimits.from_model(model)``, or scaled).
        place_site: The place/regrasp pedestal top.
        collision: Collision checker; ``None`` checks nothing (kinematic tests only).
        options: Geometry and search settings; ``options.tool`` picks the suction cup or the
            arm's parallel gripper.

    Raises:
        KinematicsError: Mismatched model, IK solver or limits.
        ConfigError: ``tool="gripper"`` on an arm without a parallel gripper, or a model whose
            tool point is not the TCP between the fingers.
    """

    def __init__(
        self,
        model: RobotModel,
        ik: IKSolver,
        limits: JointLimits,
        place_site: PlacementSite,
        collision: CollisionChecker | None = None,
        options: PlannerOptions | None = None,
    ) -> None:
        if not isinstance(model, RobotModel):
            raise KinematicsError(f"model must be a RobotModel, got {type(model).__name__}")
        if getattr(ik, "model", None) is not model:
            raise KinematicsError("the IK solver must be built on the same RobotModel")
        if not isinstance(limits, JointLimits) or limits.nq != model.nq:
            raise KinematicsError(f"limits must be JointLimits for {model.nq} joints")
        if not isinstance(place_site, PlacementSite):
            raise KinematicsError(f"place_site must be a PlacementSite, got {place_site!r}")
        if collision is not None and not isinstance(collision, CollisionChecker):
            raise KinematicsError("collision must have an in_collision(q) -> bool method")
        self.model = model
        self.ik = ik
        self.limits = limits
        self.place_site = place_site
        self.collision = collision
        self.options = options or PlannerOptions()
        if not isinstance(self.options, PlannerOptions):
            raise KinematicsError(f"options must be PlannerOptions, got {self.options!r}")
        o = self.options
        # The gripper's geometry (opening, fingertips) from the arm itself; None for suction.
        self.gripper: ParallelGripperSpec | None = (
            gripper_from_model(model) if o.tool == "gripper" else None
        )
        self._check_held = (
            self.gripper is not None if o.check_held_part is None else o.check_held_part
        )
        self._ik_options = IKOptions(
            position_tolerance=o.ik_tolerance,
            rotation_tolerance=10 * o.ik_tolerance,
            time_budget=o.ik_time_budget,
            budget_clock="cpu",  # CPU time: plans do not change with the machine's load
            max_restarts=o.ik_restarts,
        )
        self._ik_local = IKOptions(
            position_tolerance=o.ik_tolerance,
            rotation_tolerance=10 * o.ik_tolerance,
            time_budget=o.ik_time_budget,
            budget_clock="cpu",  # CPU time: plans do not change with the machine's load
            max_restarts=0,
        )
        q_home = np.asarray(model.q_home, float)
        self._seeds: list[tuple[np.ndarray, np.ndarray]] = [(model.fk(q_home), q_home)]
        # Reach bound: distance from the first joint to the tool point never exceeds the sum of
        # the (constant) distances between consecutive joint origins and the tool point.
        pm, pd = model.pin_model, model.pin_data
        pin.forwardKinematics(pm, pd, q_home)
        pin.updateFramePlacements(pm, pd)
        origins = [pd.oMi[j].translation.copy() for j in range(1, pm.njoints)]
        origins.append(pd.oMf[model.tool_frame_id].translation.copy())
        self._shoulder = origins[0]
        self._reach = float(
            sum(np.linalg.norm(b - a) for a, b in zip(origins, origins[1:], strict=False))
        )
        # Ruckig for duration estimates (validated limits; zero boundary velocities).
        self._ruckig = ruckig.Ruckig(model.nq, o.dt)
        self._ruckig_input = ruckig.InputParameter(model.nq)
        self._ruckig_input.max_velocity = limits.v_max
        self._ruckig_input.max_acceleration = limits.a_max
        self._ruckig_input.max_jerk = limits.j_max
        self._ruckig_trajectory = ruckig.Trajectory(model.nq)
        self._ruckig_1 = ruckig.Ruckig(1, o.dt)
        self._ruckig_1_input = ruckig.InputParameter(1)
        self._ruckig_1_input.current_position = [0.0]
        self._ruckig_1_input.target_position = [1.0]
        self._ruckig_1_trajectory = ruckig.Trajectory(1)
        # Roll shortcut: the last joint turns the tool about its own z axis.
        J = model.jacobian(q_home)
        T_home = model.fk(q_home)
        col = J[:, -1]
        dot = float(col[3:] @ T_home[:3, 2])
        self._roll_sign = (
            math.copysign(1.0, dot)
            if abs(abs(dot) - 1.0) < 1e-6 and np.linalg.norm(col[:3]) < 1e-6
            else 0.0
        )
        self._station_seeds()

    # ------------------------------------------------------------------ public API
    def plan(
        self,
        part: PartBox,
        R_deltas: Sequence[np.ndarray],
        q_start: np.ndarray,
        *,
        pick_support_z: float | None = None,
        allow_regrasp: bool = True,
    ) -> PickPlacePlan:
        """Plan the reorientation ``R_world_part_goal = R_delta @ R_world_part_pick``.

        Args:
            part: The part's box at pick (a ``PartEstimate`` or :class:`PartBox`).
            R_deltas: Candidate world rotations (3x3), best first; equivalent goals (symmetry
                variants) are extra candidates. The fastest feasible one is chosen.
            q_start: The arm's configuration now.
            pick_support_z: Height of the surface the part rests on (belt top 0.02 m, pedestal
                top); when given, the box's bottom is snapped onto it (its top stays measured).
            allow_regrasp: Whether to fall back to a regrasp through the place site.

        Returns:
            The plan of the fastest feasible candidate; a regrasp's first leg when no single
            pick-place can do any candidate (``needs_regrasp=True``).

        Raises:
            NoFeasiblePlanError: No candidate, nor a regrasp, is feasible; ``reasons`` says why.
            KinematicsError: Malformed arguments.
        """
        t0 = time.perf_counter()
        box = self._check_part(part, pick_support_z)
        q_start = self._check_q(q_start)
        rotations = self._check_rotations(R_deltas)
        rejections: dict[str, list[str]] = {}
        # The pick IK per face depends only on the box and q_start: shared by every leg-1 search.
        pick_cache: dict = {}
        plan = self._plan_leg(box, rotations, q_start, rejections, pick_cache=pick_cache)
        if plan is not None:
            return plan._replace(planning_time=time.perf_counter() - t0, rejections=rejections)
        if allow_regrasp:
            plan = self._plan_regrasp(box, rotations, q_start, rejections, pick_cache)
            if plan is not None:
                return plan._replace(planning_time=time.perf_counter() - t0, rejections=rejections)
        raise NoFeasiblePlanError("no feasible pick-place plan for any candidate", rejections)

    def plan_second_leg(
        self, part: PartBox, first_leg: PickPlacePlan, q_start: np.ndarray
    ) -> PickPlacePlan:
        """Plan the second leg of a regrasp from the part as re-measured on the place site.

        The measured box frame (z up, x along the longer side) is mapped onto the predicted
        intermediate frame by the box symmetry nearest to the prediction, so the remaining
        rotation reaches the same final orientation of the original part frame.

        Args:
            part: The part's box as measured now (camera 2), resting on the place site.
            first_leg: The plan whose ``regrasp`` this completes.
            q_start: The arm's configuration now.

        Raises:
            KinematicsError: ``first_leg`` needs no regrasp.
            NoFeasiblePlanError: The second leg is not feasible from the measured pose.
        """
        info = first_leg.regrasp
        if not first_leg.needs_regrasp or info is None:
            raise KinematicsError("plan_second_leg: the first leg needs no regrasp")
        t0 = time.perf_counter()
        box = self._check_part(part, self.place_site.top_z)
        R_meas = box.T_world_part[:3, :3]
        R_pred = info.T_world_part_intermediate[:3, :3]
        # R_meas = R_now @ S for an unknown box symmetry S: take the one closest to prediction.
        S = min(_BOX_SYMMETRIES, key=lambda M: rotation_distance(R_meas @ M.T, R_pred))
        R_now = R_meas @ S.T
        extents = np.abs(S @ np.asarray(box.extents_xyz, float))
        T_now = make_T(R_now, box.T_world_part[:3, 3])
        R_rest = info.R_world_part_final @ R_now.T
        rejections: dict[str, list[str]] = {}
        plan = self._plan_leg(PartBox(T_now, extents), [R_rest], self._check_q(q_start), rejections)
        if plan is None:
            raise NoFeasiblePlanError("the regrasp's second leg is not feasible", rejections)
        return plan._replace(
            planning_time=time.perf_counter() - t0, regrasps=1, rejections=rejections
        )

    def plan_reject(
        self,
        part: PartBox,
        q_start: np.ndarray,
        bin_xy: Sequence[float],
        drop_height: float,
        *,
        pick_support_z: float | None = None,
    ) -> PickPlacePlan:
        """Pick the part and drop it into the reject bin.

        Motions: approach, grasp (attach), lift, transfer (detach); the part keeps its
        orientation and is released with its lowest point ``drop_height`` above world z = 0.

        Raises:
            NoFeasiblePlanError: No grasp reaches both the part and the drop pose.
        """
        t0 = time.perf_counter()
        box = self._check_part(part, pick_support_z)
        q_start = self._check_q(q_start)
        xy = np.asarray(bin_xy, float)
        if xy.shape != (2,) or not np.all(np.isfinite(xy)):
            raise KinematicsError(f"bin_xy must be two finite numbers, got {bin_xy!r}")
        if not (math.isfinite(drop_height) and drop_height > 0):
            raise KinematicsError(f"drop_height must be > 0, got {drop_height!r}")
        R = box.T_world_part[:3, :3]
        half_z = 0.5 * float(np.abs(R @ box.extents_xyz)[2])
        T_drop = make_T(R, [xy[0], xy[1], drop_height + half_z])
        rejections: dict[str, list[str]] = {}
        plan = self._plan_leg(box, [np.eye(3)], q_start, rejections, T_goal_override=T_drop)
        if plan is None:
            raise NoFeasiblePlanError("no feasible reject plan", rejections)
        return plan._replace(planning_time=time.perf_counter() - t0, rejections=rejections)

    def plan_to_home(self, q_start: np.ndarray, q_goal: np.ndarray | None = None) -> Motion:
        """A joint-space motion to ``q_goal`` (default: the model's home), collision-checked.

        When the direct motion collides (a retreat beside the pedestal, say), the tool first
        rises ``transfer_via_height`` straight up, and the motion goes on from there.

        Raises:
            NoFeasiblePlanError: Both the direct and the raised motion collide.
        """
        q_start = self._check_q(q_start)
        q_goal = self._check_q(self.model.q_home if q_goal is None else q_goal)
        trajectory = plan_segment(q_start, q_goal, self.limits, self.options.dt)
        where = self._trajectory_collision(trajectory, leaving=True)
        if where is None:
            return Motion(HOME, trajectory, None, None)
        reasons = [f"the direct motion collides at t={where:.3f} s"]
        T_start = self.model.fk(q_start)
        T_up = _translate(T_start, np.array([0.0, 0.0, self.options.transfer_via_height]))
        q_up = self._solve(T_up, q_start)
        if q_up is None or not self._free(q_up):
            reasons.append("no clear configuration straight above the start")
        else:
            try:
                trajectory = plan_chain(
                    np.array([q_start, q_up, q_goal]), self.limits, self.options.dt
                )
                where = self._trajectory_collision(trajectory, leaving=True)
                if where is None:
                    return Motion(HOME, trajectory, None, None)
                reasons.append(f"the raised motion collides at t={where:.3f} s")
            except TrajectoryError as error:
                reasons.append(f"the raised motion has no trajectory: {error}")
        raise NoFeasiblePlanError("the motion home collides", {"home": reasons})

    # ------------------------------------------------------------------ checks
    def _check_q(self, q: np.ndarray) -> np.ndarray:
        q = self.model.check_q(q).copy()
        return np.clip(q, self.model.q_min, self.model.q_max)

    def _check_part(self, part: object, support_z: float | None) -> PartBox:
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

    def _check_rotations(self, R_deltas: Sequence[np.ndarray]) -> list[np.ndarray]:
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

    # ------------------------------------------------------------------ IK with seeds
    def _station_seeds(self) -> None:
        """Fixed IK seeds: home, and the tool at the place site pointing down and horizontally
        in 8 directions (two rolls each), so a solve for any place pose starts near its branch.

        The seeds are fixed (solutions of earlier plans are not added), so a plan depends only
        on its inputs, not on the planner's history.
        """
        site = self.place_site
        options = IKOptions(
            position_tolerance=self.options.ik_tolerance,
            rotation_tolerance=10 * self.options.ik_tolerance,
            time_budget=0.5,  # a cap only: the restarts bound it, so seeds do not vary with load
            budget_clock="cpu",
            max_restarts=8,
        )
        up = np.array([0.0, 0.0, 1.0])
        targets = [make_T(np.diag([1.0, -1.0, -1.0]), [*site.xy, site.top_z + 0.04])]
        for k in range(8):
            d = np.array([math.cos(k * math.pi / 4), math.sin(k * math.pi / 4), 0.0])
            for x in (up, -up):
                R = np.column_stack([x, np.cross(d, x), d])
                targets.append(make_T(R, [*(np.array(site.xy) - 0.02 * d[:2]), site.top_z + 0.02]))
        for T in targets:
            result = self.ik.solve(T, self.model.q_home, options)
            if result.success and self._free(result.q):
                self._seeds.append((T, result.q))

    def _seed_for(self, T: np.ndarray) -> np.ndarray:
        best, best_cost = self._seeds[0][1], math.inf
        for T_s, q_s in self._seeds:
            cost = float(np.linalg.norm(T_s[:3, 3] - T[:3, 3])) + 0.3 * float(
                np.linalg.norm(T_s[:3, :3] - T[:3, :3])
            )
            if cost < best_cost:
                best, best_cost = q_s, cost
        return best

    def _solve(self, T: np.ndarray, seed: np.ndarray | None = None) -> np.ndarray | None:
        """IK of ``T``: from ``seed`` without restarts first, then from the seed cache."""
        if float(np.linalg.norm(T[:3, 3] - self._shoulder)) > self._reach:
            return None
        if seed is not None:
            result = self.ik.solve(T, seed, self._ik_local)
            if result.success:
                return result.q
        result = self.ik.solve(T, self._seed_for(T), self._ik_options)
        return result.q if result.success else None

    def _rolled(self, q: np.ndarray, roll: float, T_target: np.ndarray) -> np.ndarray | None:
        """``q`` with the tool turned by ``roll`` about its z axis, within the joint limits."""
        if roll == 0.0:
            return q
        if self._roll_sign != 0.0:
            for turn in (roll, roll - 2 * math.pi, roll + 2 * math.pi):
                q_new = q.copy()
                q_new[-1] += self._roll_sign * turn
                if self.model.q_min[-1] <= q_new[-1] <= self.model.q_max[-1]:
                    return q_new
            return None
        return self._solve(T_target, q)

    def _free(self, q: np.ndarray) -> bool:
        return self.collision is None or not self.collision.in_collision(q)

    # ------------------------------------------------------------------ geometry
    def _T_part_tool(
        self, face: str, roll: float, extents: np.ndarray, inset: float | None = None
    ) -> np.ndarray:
        """The cup on ``face``: tool z = -normal, the lip ``inset`` inside the face (negative:
        short of it; default ``press_depth``)."""
        axis, sign = FACES[face]
        n = np.zeros(3)
        n[axis] = sign
        z = -n
        x = np.zeros(3)
        x[(axis + 1) % 3] = 1.0
        y = np.cross(z, x)
        R = np.column_stack([x, y, z]) @ _rot_z(roll)
        inset = self.options.press_depth if inset is None else inset
        p = n * extents[axis] / 2.0 + z * inset
        return make_T(R, p)

    def _gripper_rolls(
        self,
        axis: int,
        R_pick: np.ndarray,
        extents: np.ndarray,
        reasons: list[str],
        face: str,
    ) -> list[float]:
        """The rolls [rad] (multiples of 90°: antipodal on box faces) whose gripped faces fit
        the open fingers and are not on the support at the pick.

        The width between the fingers must satisfy ``width + 2 gripper_clearance <= opening``;
        the closing axis must be within 60° of horizontal, or a finger would go under the part.
        """
        o, spec = self.options, self.gripper
        out = []
        for k in range(4):
            closing = closing_axis(axis, 90.0 * k)
            width = float(extents[closing])
            label = f"grasp {face}/{90 * k}"
            if width + 2 * o.gripper_clearance > spec.opening:
                reasons.append(
                    f"{label}: width {width:.3f} m + 2 x {o.gripper_clearance} m clearance "
                    f"exceeds the fingers' opening {spec.opening:.3f} m"
                )
            elif abs(R_pick[2, closing]) > 0.5:
                reasons.append(f"{label}: a finger would go under the part at the pick")
            else:
                out.append(math.radians(90.0 * k))
        return out

    def _low_side_grasp(self, T_world_part: np.ndarray, face: str, extents: np.ndarray) -> bool:
        axis, sign = FACES[face]
        normal_z = sign * T_world_part[2, axis]
        centre_z = T_world_part[2, 3] + normal_z * extents[axis] / 2.0
        return abs(normal_z) < math.sqrt(0.5) and centre_z < self.options.side_grasp_min_height

    @staticmethod
    def _down_face(R_world_part: np.ndarray) -> str | None:
        for face, (axis, sign) in FACES.items():
            if sign * R_world_part[2, axis] < -_DOWN_COS:
                return face
        return None

    def _duration(self, q0: np.ndarray, q1: np.ndarray) -> float:
        """Ruckig's rest-to-rest time [s] (the calculation only: no profile is read out)."""
        if float(np.max(np.abs(np.asarray(q1) - np.asarray(q0)))) <= 1e-12:
            return 0.0
        inp = self._ruckig_input
        inp.current_position = q0
        inp.target_position = q1
        try:
            result = self._ruckig.calculate(inp, self._ruckig_trajectory)
        except ruckig.RuckigError:
            # Ruckig 0.19.4 throws "error in step 1" on some valid boundary cases;
            # compute_segment retries those with limits shaved by 1e-9 (see trajectory.py).
            return compute_segment(q0, q1, self.limits, self.options.dt).duration
        if result not in (ruckig.Result.Working, ruckig.Result.Finished):
            raise TrajectoryError(f"Ruckig found no trajectory: {result.name}", field="q_goal")
        return float(self._ruckig_trajectory.duration)

    def _straight_estimate(self, q0: np.ndarray, q1: np.ndarray) -> float:
        """Expected duration [s] of a straight move: the joint line's when FK shows the line
        straight, else that times :data:`BENT_TIME_FACTOR` (a bent or tracked path must go
        slower: its joint speed along the path varies)."""
        p0, p1 = self.model.fk(q0)[:3, 3], self.model.fk(q1)[:3, 3]
        duration = self._line_duration(q0, q1)
        # The bow of a near-straight line is largest about its middle: one FK is enough here.
        line = lambda s: q0 + s * (q1 - q0)  # noqa: E731
        if self._deviation(line, p0, p1, at=(0.5,)) > self.options.straight_tolerance:
            duration *= BENT_TIME_FACTOR
        return duration

    def _line_duration(self, q0: np.ndarray, q1: np.ndarray) -> float:
        """Duration [s] of :func:`joint_line` from ``q0`` to ``q1`` (the straight moves)."""
        dq = np.abs(np.asarray(q1) - np.asarray(q0))
        moving = dq > 1e-12
        if not moving.any():
            return 0.0
        lim = self.limits
        inp = self._ruckig_1_input
        inp.max_velocity = [float(np.min(lim.v_max[moving] / dq[moving]))]
        inp.max_acceleration = [float(np.min(lim.a_max[moving] / dq[moving]))]
        inp.max_jerk = [float(np.min(lim.j_max[moving] / dq[moving]))]
        try:
            self._ruckig_1.calculate(inp, self._ruckig_1_trajectory)
        except ruckig.RuckigError:
            # Same Ruckig boundary-case failure as in _duration: retry on the path parameter.
            one = JointLimits(
                np.array([-1.0]),
                np.array([2.0]),
                np.asarray(inp.max_velocity),
                np.asarray(inp.max_acceleration),
                np.asarray(inp.max_jerk),
            )
            return compute_segment([0.0], [1.0], one, self.options.dt).duration
        return float(self._ruckig_1_trajectory.duration)

    # ------------------------------------------------------------------ one leg
    def _plan_leg(
        self,
        box: PartBox,
        rotations: list[np.ndarray],
        q_start: np.ndarray,
        rejections: dict[str, list[str]],
        T_goal_override: np.ndarray | None = None,
        *,
        build: bool = True,
        pick_cache: dict | None = None,
    ) -> PickPlacePlan | list[_LegCheck] | None:
        """The fastest feasible pick-place of ``box`` for any of ``rotations``, or ``None``.

        ``build=False`` stops before the trajectories: it returns the detailed candidates, fastest
        first (:class:`_LegCheck`: every waypoint solved and collision-free), for
        :meth:`_build_best`.
        ``pick_cache`` shares the pick IK between calls with the same box and ``q_start``.
        """
        o = self.options
        T_pick = box.T_world_part
        R_pick = T_pick[:3, :3]
        extents = np.asarray(box.extents_xyz, float)
        drop = T_goal_override is not None
        pick_down = self._down_face(R_pick)
        rolls = [math.radians(k * o.roll_step_deg) for k in range(round(360 / o.roll_step_deg))]
        # Per face, shared by every candidate rotation: the pick IK and its collision-free rolls.
        pick_ik = {} if pick_cache is None else pick_cache
        candidates: list[_Candidate] = []
        for index, R_delta in enumerate(rotations):
            reasons = rejections.setdefault(f"R_delta[{index}]", [])
            R_goal = R_delta @ R_pick
            if drop:
                T_goal = T_goal_override
                goal_down = None
            else:
                goal_down = self._down_face(R_goal)
                if goal_down is None:
                    reasons.append("the goal rests on no face (not a multiple of 90° tilts)")
                    continue
                axis = FACES[goal_down][0]
                z = self.place_site.top_z + extents[axis] / 2.0 + o.place_clearance
                T_goal = make_T(R_goal, [*self.place_site.xy, z])
            for face, (axis, sign) in FACES.items():
                if face in (pick_down, goal_down):
                    continue
                if sign * R_pick[2, axis] < -0.2 or sign * R_goal[2, axis] < -0.2:
                    reasons.append(f"grasp {face}: the face looks down (tool would point up)")
                    continue
                low = self._low_side_grasp(T_pick, face, extents) or (
                    not drop and self._low_side_grasp(T_goal, face, extents)
                )
                if low:
                    reasons.append(
                        f"grasp {face}: side grasp below side_grasp_min_height "
                        f"({o.side_grasp_min_height} m): the hand would hit the table"
                    )
                    continue
                if self.gripper is not None:
                    # The pads close through the part's centre when they can: a grasp off the
                    # centre of mass lets the part pivot and slide out of the pads once the
                    # hand tilts (measured in PyBullet: 15 mm deep on a 40 mm part drops it in
                    # a 90° tilt, the centre holds). The tips stay short of the far face.
                    inset = min(
                        o.grasp_depth,
                        extents[axis] / 2.0,
                        extents[axis] - self.gripper.tip_below_tcp - o.finger_support_clearance,
                    )
                    if inset < 0.0:
                        reasons.append(
                            f"grasp {face}: the part is too thin along the approach "
                            f"({extents[axis]:.3f} m) for the fingertips"
                        )
                        continue
                    face_rolls = self._gripper_rolls(axis, R_pick, extents, reasons, face)
                else:
                    # A cup pressed sideways into a resting part pushes it along its support:
                    # side grasps stop short of the face (the cup seals within its attach
                    # distance).
                    from_above = sign * R_pick[2, axis] > math.sqrt(0.5)
                    inset = o.press_depth if from_above else -o.side_standoff
                    face_rolls = rolls
                T_part_tool = self._T_part_tool(face, 0.0, extents, inset)
                if face not in pick_ik:
                    pick_ik[face] = (
                        self._pick_rolls(T_pick @ T_part_tool, q_start, face_rolls)
                        if face_rolls
                        else "no grasp width fits the fingers"
                    )
                if isinstance(pick_ik[face], str):
                    reasons.append(f"grasp {face}: {pick_ik[face]}")
                    continue
                q_grasp0, free_rolls = pick_ik[face]
                T_place = T_goal @ T_part_tool
                q_place0 = self._solve(T_place, q_grasp0)
                for roll, qg in free_rolls:
                    label = f"grasp {face}/{math.degrees(roll):.0f}"
                    width = None
                    if self.gripper is not None:
                        closing = closing_axis(axis, math.degrees(roll))
                        if abs(R_goal[2, closing]) > 0.5:
                            reasons.append(f"{label}: a finger would go under the part at the goal")
                            continue
                        width = float(extents[closing])
                    T_place_r = T_place @ _roll_T(roll)
                    qp = None if q_place0 is None else self._rolled(q_place0, roll, T_place_r)
                    if qp is None:  # roll 0 failed or left a limit: solve this roll itself
                        qp = self._solve(T_place_r, qg)
                    if qp is None:
                        reasons.append(f"{label}: no IK at the place pose")
                        continue
                    if not self._free(qp):
                        qp = self._other_branch(T_place_r, qp)
                    if qp is None:
                        reasons.append(f"{label}: collision at the place pose")
                        continue
                    estimate = self._duration(q_start, qg) + self._duration(qg, qp)
                    candidates.append(
                        _Candidate(
                            index, face, roll, R_delta, T_goal, T_part_tool, q_grasp0, q_place0,
                            qg, qp, estimate, width, extents,
                        )
                    )  # fmt: skip
        candidates.sort(key=lambda c: c.estimate)
        detailed = []
        unrolled: dict[tuple[int, str], list | str] = {}
        for cand in candidates[: o.max_detailed]:
            result = self._waypoints(cand, T_pick, q_start, drop, unrolled)
            if isinstance(result, str):
                rejections[f"R_delta[{cand.index}]"].append(
                    f"grasp {cand.face}/{math.degrees(cand.roll):.0f}: {result}"
                )
            else:
                detailed.append(result)
        detailed.sort(key=lambda item: item[0])
        checks = [_LegCheck(*item) for item in detailed]
        if not build:
            return checks
        return self._build_best(checks, q_start, drop, rejections)

    def _build_best(
        self,
        checks: list[_LegCheck],
        q_start: np.ndarray,
        drop: bool,
        rejections: dict[str, list[str]],
    ) -> PickPlacePlan | None:
        """Trajectories for the fastest candidate whose motions pass the dense checks."""
        for check in checks:
            cand = check.candidate
            try:
                return self._build(cand, check.waypoints, check.targets, q_start, drop)
            except (TrajectoryError, _InfeasibleError) as error:
                rejections[f"R_delta[{cand.index}]"].append(
                    f"grasp {cand.face}/{math.degrees(cand.roll):.0f}: {error}"
                )
        return None

    def _pick_rolls(
        self, T_grasp0: np.ndarray, q_start: np.ndarray, rolls: list[float]
    ) -> tuple[np.ndarray, list[tuple[float, np.ndarray]]] | str:
        """IK of a face's grasp (roll 0) and its rolls that are within limits and clear."""
        q0 = self._solve(T_grasp0, q_start)
        if q0 is None:
            return "no IK at the pick"
        for attempt in range(2):
            free = []
            for roll in rolls:
                q = self._rolled(q0, roll, T_grasp0 @ _roll_T(roll))
                if q is not None and self._free(q):
                    free.append((roll, q))
            if free:
                return q0, free
            q0 = self._other_branch(T_grasp0, q0) if attempt == 0 else None
            if q0 is None:
                break
        return "every roll collides (or leaves the limits) at the pick"

    def _other_branch(self, T: np.ndarray, q: np.ndarray) -> np.ndarray | None:
        """Gripper only: ``q`` (an IK solution of ``T``) collides; one more solve from the seed
        cache, which may land on another branch. ``None`` when that fails, collides or is the
        same. (The open fingers reach wider than a cup, so the branch the neighbouring pose
        seeds is in collision more often, beside the pedestal above all.) Suction: ``None``."""
        if self.gripper is None:
            return None
        result = self.ik.solve(T, self._seed_for(T), self._ik_options)
        if not result.success or float(np.max(np.abs(result.q - q))) < 1e-3:
            return None
        return result.q if self._free(result.q) else None

    def _waypoints(
        self,
        cand: _Candidate,
        T_pick: np.ndarray,
        q_start: np.ndarray,
        drop: bool,
        unrolled: dict[tuple[int, str], list | str],
    ) -> str | tuple:
        """All waypoint configurations of a candidate and its exact Ruckig time, or a reason.

        The waypoints are solved once per (rotation, face) at roll 0 and rolled per candidate.
        """
        o = self.options
        up = np.array([0.0, 0.0, 1.0])
        T_grasp = T_pick @ cand.T_part_tool
        T_place = cand.T_goal @ cand.T_part_tool
        T_pre = _translate(T_grasp, -o.approach_offset * T_grasp[:3, 2])
        T_lift = _translate(T_grasp, o.lift_height * up)
        if drop:
            targets0 = [T_pre, T_grasp, T_lift, T_place]
            seeds = [cand.q_grasp, cand.q_grasp, cand.q_grasp, cand.q_place]
            names = ["pre-grasp", "grasp", "lift", "drop"]
        else:
            T_pre_place = _translate(T_place, o.lift_height * up)
            T_retreat = _translate(T_place, -o.retreat_offset * T_place[:3, 2])
            targets0 = [T_pre, T_grasp, T_lift, T_pre_place, T_place, T_retreat]
            seeds = [cand.q_grasp] * 3 + [cand.q_place] * 3
            names = ["pre-grasp", "grasp", "lift", "pre-place", "place", "retreat"]
        key = (cand.index, cand.face)
        if key not in unrolled:
            # Roll 0, shared by the rolls of this face; None where it is not solved.
            unrolled[key] = [
                None if seed is None or T is T_grasp or T is T_place else self._solve(T, seed)
                for T, seed in zip(targets0, seeds, strict=True)
            ]
        R = _roll_T(cand.roll)
        targets = [T @ R for T in targets0]
        n_pick = 3  # pre-grasp, grasp, lift; the rest are on the place side
        qs = []
        for i, (name, q0, T) in enumerate(zip(names, unrolled[key], targets, strict=True)):
            seed_r = cand.q_grasp_r if i < n_pick else cand.q_place_r
            if name in ("grasp", "place", "drop"):
                qs.append(seed_r)  # the key poses, solved and checked in the search
                continue
            q = None if q0 is None else self._rolled(q0, cand.roll, T)
            if q is None:  # roll 0 failed here, or this roll leaves a limit: solve it itself
                q = self._solve(T, seed_r)
            if q is None:
                return f"no IK at the {name}"
            if not self._free(q):
                q = self._other_branch(T, q)
            if q is None:
                return f"collision at the {name}"
            qs.append(q)
        chain = [q_start, *qs]
        straight = [False, True, True, False] if drop else [False, True, True, False, True, True]
        try:
            total = sum(
                self._straight_estimate(a, b) if line else self._duration(a, b)
                for a, b, line in zip(chain[:-1], chain[1:], straight, strict=True)
            )
        except TrajectoryError as error:
            return f"no trajectory: {error}"
        return (total, cand._replace(T_part_tool=cand.T_part_tool @ R), qs, targets)

    # ------------------------------------------------------------------ trajectories
    def _straight(self, q0: np.ndarray, q1: np.ndarray, T0: np.ndarray, T1: np.ndarray):
        """A straight-line tool motion from ``q0`` to (about) ``T1``.

        The short moves here are nearly straight in joint space too, so the joint line
        ``q0 -> q1`` (:func:`joint_line`) is tried first and kept when FK shows it within
        ``straight_tolerance`` of the tool line; otherwise the line is tracked by IK
        (:func:`kinematics.cartesian.cartesian_segment`), which ends within the IK tolerance.
        """
        if float(np.max(np.abs(np.asarray(q1) - np.asarray(q0)))) <= 1e-12:
            return plan_segment(q0, q1, self.limits, self.options.dt)
        p0, p1 = T0[:3, 3], T1[:3, 3]
        tol = self.options.straight_tolerance
        if self._deviation(lambda s: q0 + s * (q1 - q0), p0, p1) <= tol:
            return joint_line(q0, q1, self.limits, self.options.dt)
        from kinematics.cartesian import cartesian_segment

        # Bend the joint line through the IK solution of the line's midpoint: a parabola in
        # joint space, usually well within the tolerance.
        T_mid = T1.copy()
        T_mid[:3, 3] = 0.5 * (p0 + p1)
        result = self.ik.solve(T_mid, 0.5 * (q0 + q1), self._ik_local)
        if result.success:
            qm = result.q
            b, c = 4 * qm - 3 * q0 - q1, 2 * q0 + 2 * q1 - 4 * qm
            if self._deviation(lambda s: q0 + s * b + s * s * c, p0, p1) <= tol:
                try:
                    return joint_line(q0, q1, self.limits, self.options.dt, q_mid=qm)
                except TrajectoryError:
                    pass  # the bend leaves a limit: track the line in full below
        length = float(np.linalg.norm(p1 - p0))
        try:
            return cartesian_segment(
                self.model, self.ik, self.model.fk(q0), T1, q0, self.limits, self.options.dt,
                max_step=max(length / 4.0, 1e-3), ik_options=self._ik_local,
            )  # fmt: skip
        except TrajectoryError as error:
            raise _InfeasibleError(f"the straight move cannot be tracked: {error}") from error

    def _deviation(self, path, p0: np.ndarray, p1: np.ndarray, at=(0.25, 0.5, 0.75)) -> float:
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

    def _trajectory_collision(self, trajectory: Trajectory, leaving: bool = False) -> float | None:
        """Time [s] of the first colliding checked sample, or ``None`` when clear.

        With ``leaving``, a motion that starts in collision (the arm stopped against something
        after a tracking error) may leave it: colliding samples before the first clear one are
        allowed, any later one is not.
        """
        if self.collision is None:
            return None
        q = trajectory.q
        # Checked samples: one each time the joint travel (max over joints, summed along the
        # samples, an upper bound of the distance moved) passes a multiple of collision_step.
        travel = np.concatenate([[0.0], np.cumsum(np.max(np.abs(np.diff(q, axis=0)), axis=1))])
        bucket = np.floor(travel / self.options.collision_step)
        picks = np.flatnonzero(np.diff(bucket) > 0) + 1
        escaping = leaving and self.collision.in_collision(q[0])
        for i in [*picks.tolist(), len(q) - 1]:
            if self.collision.in_collision(q[i]):
                if not escaping:
                    return float(trajectory.t[i])
            else:
                escaping = False
        return None

    def _held_clash(
        self, trajectory: Trajectory, T_tool_part: np.ndarray, extents: np.ndarray
    ) -> float | None:
        """Time [s] of the first checked sample where the held part's box comes within
        ``held_clearance`` of the table top or of the place site's top, or ``None``.

        The site's top is the square ``size_xy`` (grown by the clearance) at ``top_z``: a box
        whose xy bounds overlap it must stay above ``top_z + held_clearance``. Samples as in
        :meth:`_trajectory_collision`.
        """
        o, site = self.options, self.place_site
        clearance = o.held_clearance
        size = site.size_xy if site.size_xy is not None else (DEFAULT_SITE_SIZE,) * 2
        lo_site = np.asarray(site.xy) - 0.5 * np.asarray(size) - clearance
        hi_site = np.asarray(site.xy) + 0.5 * np.asarray(size) + clearance
        signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
        corners = 0.5 * signs * np.asarray(extents, float)  # (8, 3) in the part frame
        q = trajectory.q
        travel = np.concatenate([[0.0], np.cumsum(np.max(np.abs(np.diff(q, axis=0)), axis=1))])
        bucket = np.floor(travel / o.collision_step)
        for i in [0, *(np.flatnonzero(np.diff(bucket) > 0) + 1).tolist(), len(q) - 1]:
            T = self.model.fk(q[i]) @ T_tool_part
            world = corners @ T[:3, :3].T + T[:3, 3]
            z_low = float(world[:, 2].min())
            if z_low < clearance:
                return float(trajectory.t[i])
            lo, hi = world[:, :2].min(axis=0), world[:, :2].max(axis=0)
            over_site = bool(np.all(lo < hi_site) and np.all(hi > lo_site))
            if over_site and z_low < site.top_z + clearance:
                return float(trajectory.t[i])
        return None

    def _transfer_via(
        self,
        q0: np.ndarray,
        T0: np.ndarray,
        q1: np.ndarray,
        T1: np.ndarray,
        held: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> Trajectory | None:
        """A transfer that collided, retried through a via point ``transfer_via_height`` above
        the higher end (same tool orientation as the start), or ``None`` if that collides too
        (the arm, or with ``held`` = (``T_tool_part``, extents) the held part's box)."""
        o = self.options
        T_via = T0.copy()
        T_via[:3, 3] = 0.5 * (T0[:3, 3] + T1[:3, 3])
        T_via[2, 3] = max(T0[2, 3], T1[2, 3]) + o.transfer_via_height
        q_via = self._solve(T_via, 0.5 * (q0 + q1))
        if q_via is None or not self._free(q_via):
            return None
        try:
            trajectory = plan_chain(np.array([q0, q_via, q1]), self.limits, o.dt)
        except TrajectoryError:
            return None
        if self._trajectory_collision(trajectory) is not None:
            return None
        if held is not None and self._held_clash(trajectory, *held) is not None:
            return None
        return trajectory

    def _build(
        self,
        cand: _Candidate,
        qs: list[np.ndarray],
        targets: list[np.ndarray],
        q_start: np.ndarray,
        drop: bool,
    ) -> PickPlacePlan:
        o = self.options
        if drop:
            steps = [(APPROACH, False, None), (GRASP, True, ATTACH), (LIFT, True, None),
                     (TRANSFER, False, DETACH)]  # fmt: skip
        else:
            steps = [(APPROACH, False, None), (GRASP, True, ATTACH), (LIFT, True, None),
                     (TRANSFER, False, None), (PLACE, True, DETACH),
                     (RETREAT, True, None)]  # fmt: skip
        motions = []
        q_now, T_now = q_start, None
        held = None
        if self._check_held and cand.extents is not None:
            held = (np.linalg.inv(cand.T_part_tool), cand.extents)
        for (kind, straight, action), q_goal, T_goal in zip(steps, qs, targets, strict=True):
            if straight:
                trajectory = self._straight(q_now, q_goal, T_now, T_goal)
            else:
                trajectory = plan_segment(q_now, q_goal, self.limits, o.dt)
            where = self._trajectory_collision(trajectory, leaving=kind == APPROACH)
            if where is None and kind == TRANSFER and held is not None:
                where = self._held_clash(trajectory, *held)
            if where is not None and kind == TRANSFER:
                trajectory = self._transfer_via(q_now, T_now, q_goal, T_goal, held)
                where = None if trajectory is not None else where
            elif where is not None and kind == APPROACH and self.gripper is not None:
                # The open fingers reach wider than a cup: from beside the pedestal (a regrasp's
                # second leg) the direct approach can sweep them through it; go over the top.
                trajectory = self._transfer_via(q_now, self.model.fk(q_now), q_goal, T_goal)
                where = None if trajectory is not None else where
            if where is not None:
                raise _InfeasibleError(f"the {kind} motion collides at t={where:.3f} s")
            motions.append(Motion(kind, trajectory, action, T_goal))
            # A tracked straight move ends within the IK tolerance of its goal: go on from there.
            q_now, T_now = np.array(trajectory.q[-1]), T_goal
        return PickPlacePlan(
            motions=tuple(motions),
            T_world_part_goal=cand.T_goal,
            grasp=Grasp(cand.face, math.degrees(cand.roll), cand.T_part_tool, cand.width),
            R_delta=cand.R_delta,
            candidate_index=cand.index,
            duration=float(sum(m.trajectory.duration for m in motions)),
            planning_time=0.0,
            regrasps=0,
            needs_regrasp=False,
            regrasp=None,
            rejections={},
            q_end=np.array(motions[-1].trajectory.q[-1]),
        )

    # ------------------------------------------------------------------ regrasp
    def _plan_regrasp(
        self,
        box: PartBox,
        rotations: list[np.ndarray],
        q_start: np.ndarray,
        rejections: dict[str, list[str]],
        pick_cache: dict,
    ) -> PickPlacePlan | None:
        """First leg of a two-step reorientation through a 90° tilt onto the place site.

        Cheap checks first: both legs' waypoints (IK, collisions) before the first leg's
        trajectories; the second leg is only checked, since the cell re-measures the part on
        the site and plans it then (:meth:`plan_second_leg`).
        """
        R_pick = box.T_world_part[:3, :3]
        extents = np.asarray(box.extents_xyz, float)
        for index, R_delta in enumerate(rotations):
            # Both steps near 90° first: the tilt whose remainder is the smallest rotation.
            # A tilt equal to R_delta is the one-leg problem that just failed.
            tilts = sorted(
                (
                    item
                    for item in _tilts(R_pick).items()
                    if rotation_distance(R_delta @ item[1].T, np.eye(3)) > 1e-6
                ),
                key=lambda item: rotation_distance(R_delta @ item[1].T, np.eye(3)),
            )
            for name, R_first in tilts:
                key = f"regrasp R_delta[{index}] via {name}"
                first_rej: dict[str, list[str]] = {}
                checks = self._plan_leg(
                    box, [R_first], q_start, first_rej, build=False, pick_cache=pick_cache
                )
                if not checks:
                    rejections[key] = ["first leg: " + r for r in first_rej["R_delta[0]"]]
                    continue
                # The part at rest on the site after the first leg (no release clearance).
                T_mid = checks[0].candidate.T_goal.copy()
                T_mid[2, 3] -= self.options.place_clearance
                R_rest = R_delta @ R_first.T
                second_rej: dict[str, list[str]] = {}
                second = self._plan_leg(
                    PartBox(T_mid, extents), [R_rest], checks[0].waypoints[-1], second_rej,
                    build=False,
                )  # fmt: skip
                if not second:
                    rejections[key] = ["second leg: " + r for r in second_rej["R_delta[0]"]]
                    continue
                first = self._build_best(checks, q_start, False, first_rej)
                if first is None:
                    rejections[key] = ["first leg: " + r for r in first_rej["R_delta[0]"]]
                    continue
                info = RegraspInfo(
                    R_first=R_first,
                    R_remaining=R_rest,
                    T_world_part_intermediate=T_mid,
                    R_world_part_final=R_delta @ R_pick,
                    extents_xyz=extents,
                    second_leg_estimate=second[0].duration_estimate,
                )
                return first._replace(
                    candidate_index=index, regrasps=1, needs_regrasp=True, regrasp=info
                )
        return None


class _LegCheck(NamedTuple):
    """A leg's best candidate with every waypoint solved, before trajectories."""

    duration_estimate: float  # [s] Ruckig time of the chain of waypoints
    candidate: _Candidate
    waypoints: list[np.ndarray]
    targets: list[np.ndarray]


class _InfeasibleError(Exception):
    """A candidate's trajectory fails a check (internal: it becomes a rejection reason)."""
