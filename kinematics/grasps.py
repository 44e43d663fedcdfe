"""Antipodal grasps of a parallel gripper on a part box (Panda's own fingers).

Where it sits: :class:`kinematics.reorient.ReorientationPlanner` with
``PlannerOptions(tool="gripper")`` enumerates grasps here. A grasp is named like a suction grasp,
by the *approach face* (the face the fingers enter past, tool z = minus its outward normal) and a
roll about that face's normal; the fingers close along the tool's y axis (the Panda hand's
finger axis), so the roll chooses which pair of opposite faces the fingers press on:

* roll 0° or 180°: the fingers press on the faces normal to part axis ``(a + 2) % 3``;
* roll 90° or 270°: on the faces normal to part axis ``(a + 1) % 3``,

where ``a`` is the approach face's axis (see :func:`closing_axis`). The tool point is the TCP
between the fingertips (``panda_hand_tcp``), ``depth`` past the approach face on its centre line,
so it is centred between the two gripped faces.

The hand's geometry comes from the arm itself (:func:`gripper_from_model`): the opening from the
URDF limits of the two prismatic finger joints, the closing axis and the fingertips' offset from
the model's frames. An arm without two finger joints has no such gripper and is refused.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from kinematics.exceptions import ConfigError, KinematicsError

__all__ = ["ParallelGripperSpec", "closing_axis", "gripper_from_model"]

# Panda's rubber fingertip (URDF collision box "rubber tip"): centred 45.25 mm down each finger's
# frame, 18.5 mm long along the hand's z axis and 17.5 mm wide along its x axis.
_PANDA_TIP_CENTRE = 0.04525  # [m] along the hand z from the finger frame
_PANDA_TIP_HALF_LENGTH = 0.00925  # [m]
_PANDA_TIP_HALF_WIDTH = 0.00875  # [m]


@dataclass(frozen=True)
class ParallelGripperSpec:
    """The geometry of a parallel gripper, in its tool (TCP) frame.

    Attributes:
        opening: Largest distance between the finger pads, fully open [m].
        tip_below_tcp: How far the fingertips reach beyond the TCP along tool z [m]: the part of
            the fingers that goes past the grasp point towards the support.
        tip_above_tcp: How far the pads reach back from the TCP along tool -z [m].
        pad_half_width: Half the pads' width along tool x [m].
        finger_joints: The URDF's two finger joints.
    """

    opening: float
    tip_below_tcp: float
    tip_above_tcp: float
    pad_half_width: float
    finger_joints: tuple[str, str]

    def __post_init__(self) -> None:
        for name in ("opening", "tip_above_tcp", "pad_half_width"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise KinematicsError(f"ParallelGripperSpec.{name} must be > 0, got {value!r}")
        if not math.isfinite(self.tip_below_tcp):
            raise KinematicsError(
                f"ParallelGripperSpec.tip_below_tcp must be finite, got {self.tip_below_tcp!r}"
            )


def closing_axis(face_axis: int, roll_deg: float) -> int:
    """The part axis the fingers close along, for a grasp on a face of ``face_axis``.

    The tool frame on a face of axis ``a`` at roll 0 has x along part axis ``a + 1`` and y along
    ``a + 2`` (mod 3); a roll of 90° swaps them. Rolls must be multiples of 90°.

    Raises:
        KinematicsError: ``roll_deg`` is not a multiple of 90°.
    """
    quarter = roll_deg / 90.0
    if abs(quarter - round(quarter)) > 1e-6:
        raise KinematicsError(f"gripper rolls are multiples of 90 deg, got {roll_deg!r}")
    return (face_axis + (2 if round(quarter) % 2 == 0 else 1)) % 3


def _finger_joints(urdf_path) -> list[tuple[str, str, float, float]]:
    """(joint, child link, lower, upper) of every prismatic joint named like a finger."""
    try:
        root = ET.parse(str(urdf_path)).getroot()
    except (OSError, ET.ParseError) as error:
        raise ConfigError(
            f"cannot read the arm's URDF: {error}", field="urdf", value=str(urdf_path)
        ) from None
    out = []
    for joint in root.findall("joint"):
        name = joint.get("name", "")
        if joint.get("type") != "prismatic" or "finger" not in name:
            continue
        limit = joint.find("limit")
        child = joint.find("child")
        if limit is None or child is None:
            continue
        out.append(
            (name, child.get("link"), float(limit.get("lower", 0.0)), float(limit.get("upper")))
        )
    return out


def gripper_from_model(model) -> ParallelGripperSpec:
    """The parallel gripper of ``model``'s arm, or a clear error when it has none.

    The opening is the sum of the two finger joints' upper limits (URDF), the gap between the
    pads of Panda's fingers being twice the joint value. The model's tool point must be the TCP
    between the fingers: on the line through the midpoint of the two finger frames along tool z,
    with the fingers closing along tool y.

    Args:
        model: A :class:`kinematics.model.RobotModel`.

    Raises:
        ConfigError: The arm has no two prismatic finger joints (``field="arm.tool"``, choices
            name the tools this arm has), or the model's tool point is not between the fingers.
    """
    config = model.config
    fingers = _finger_joints(config.urdf_path)
    if len(fingers) != 2:
        raise ConfigError(
            f"arm {model.name!r} has no parallel gripper (tool='gripper' is Panda's own two "
            f"finger joints; its URDF has {len(fingers)} prismatic finger joints)",
            field="arm.tool",
            value="gripper",
            choices=["suction"],
        )
    names = tuple(f[0] for f in fingers)
    links = [f[1] for f in fingers]
    missing = [link for link in links if link not in model.frame_names]
    if missing:
        raise ConfigError(
            "the arm model lacks the finger links (lock the finger joints in the arm config)",
            field="locked_joints",
            value=missing,
            choices=list(names),
        )
    opening = float(sum(f[3] for f in fingers))
    q = np.asarray(model.q_home, float)
    T_tool = model.fk(q)
    p_a, p_b = (model.fk(q, link)[:3, 3] for link in links)
    # The finger frames in the tool frame: their midpoint must lie on the tool z axis and the
    # line between them along tool y.
    R = T_tool[:3, :3]
    mid = R.T @ (0.5 * (p_a + p_b) - T_tool[:3, 3])
    along = R.T @ (p_b - p_a)
    along /= max(float(np.linalg.norm(along)), 1e-12)
    if float(np.hypot(mid[0], mid[1])) > 2e-3 or abs(abs(along[1]) - 1.0) > 1e-3:
        raise ConfigError(
            "for tool='gripper' the arm's tool point must be the TCP between the fingertips "
            "(Panda's panda_hand_tcp, no extra offset), closing along tool y",
            field="tool.frame",
            value=config.tool_frame,
            choices=["panda_hand_tcp"],
        )
    # mid[2] < 0: the finger frames sit behind the TCP; the tips are measured from there.
    tip_centre = mid[2] + _PANDA_TIP_CENTRE
    if abs(tip_centre) >= _PANDA_TIP_HALF_LENGTH:
        raise ConfigError(
            f"for tool='gripper' the arm's tool point must lie between the fingertip pads; it "
            f"is {-tip_centre:+.4f} m from their centre along tool z (an extra tool offset?)",
            field="tool.offset_xyz",
            value=[float(v) for v in config.T_flange_tool[:3, 3]],
        )
    return ParallelGripperSpec(
        opening=opening,
        tip_below_tcp=float(tip_centre + _PANDA_TIP_HALF_LENGTH),
        tip_above_tcp=float(_PANDA_TIP_HALF_LENGTH - tip_centre),
        pad_half_width=_PANDA_TIP_HALF_WIDTH,
        finger_joints=names,  # type: ignore[arg-type]
    )
