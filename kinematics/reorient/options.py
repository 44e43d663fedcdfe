"""Settings of the reorientation planner (:class:`PlannerOptions`), validated on construction."""

from __future__ import annotations

import math
from dataclasses import dataclass

from kinematics.exceptions import ConfigError, KinematicsError
from kinematics.trajectory import DEFAULT_DT

__all__ = ["TOOLS", "PlannerOptions"]

TOOLS = ("suction", "gripper")  # PlannerOptions.tool: the grasp models of grasp_models.py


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
        stability_margin: A regrasp's intermediate rest on the site is used only when the
            part's centre of mass projects at least this far inside its support polygon (the
            face it rests on, clipped to the site's top) [m].
        min_tip_angle_deg: ... and its tip angle ``atan(d_edge / h_com)`` is at least this
            [deg] (25: the rule urdf/parts' generator uses for a part's stable faces; a long
            part standing on its end, WP3.2 or WP3.5, falls off the site).
        max_com_offset: Gripper: in a leg that tilts the part (its up direction turns by more
            than 30°), the pads' centre may be at most this far from the part's centre of mass
            along the approach [m]; farther, the part pivots in the pads and slides out.
        return_home: A pick-place plan ends with the motion back to the model's home (kind
            ``"return"``), where the next cycle starts and no camera sees the arm: the plan is
            then the whole cycle's motion (its duration is what will be executed), and the
            search ranks its candidates by it. ``False``: the plan ends at the retreat (the
            caller brings the arm back).
        blend: Join a straight move and the joint motion beside it without a stop where the
            tool does nothing there (lift into transfer, transfer into place, retreat into
            return; :mod:`kinematics.reorient.blend`); ``False``: every motion from rest to
            rest.
        prism_side_grasps: Suction: a cup may also seal on a lying prism's sides that are no
            box faces (a triangle's slanted sides: its box's top is its ridge), given the
            prism's side count (``plan(..., prism_sides=...)``); ``False``: box faces only.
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
    stability_margin: float = 0.005  # [m]
    min_tip_angle_deg: float = 25.0  # [deg]
    max_com_offset: float = 0.003  # [m]
    return_home: bool = True
    blend: bool = True
    prism_side_grasps: bool = True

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
            "stability_margin",
            "max_com_offset",
        ):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise KinematicsError(f"PlannerOptions.{name} must be >= 0, got {value!r}")
        step = self.roll_step_deg
        if not (isinstance(step, int | float) and 0 < step <= 360 and (360 / step) % 1 < 1e-9):
            raise KinematicsError(
                f"PlannerOptions.roll_step_deg must divide 360 (90, 180, 360, ...), got {step!r}"
            )
        tip = self.min_tip_angle_deg
        if not (isinstance(tip, int | float) and 0 <= tip < 90):
            raise KinematicsError(
                f"PlannerOptions.min_tip_angle_deg must be in [0, 90) [deg], got {tip!r}"
            )
        if not isinstance(self.ik_restarts, int) or self.ik_restarts < 0:
            raise KinematicsError(
                f"PlannerOptions.ik_restarts must be an int >= 0, got {self.ik_restarts!r}"
            )
        for name in ("return_home", "blend", "prism_side_grasps"):
            if getattr(self, name) not in (True, False):
                raise KinematicsError(
                    f"PlannerOptions.{name} must be True or False, got {getattr(self, name)!r}"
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
