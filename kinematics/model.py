"""The arm's kinematic model: Pinocchio built from an :class:`~kinematics.arm_config.ArmConfig`.

Second step of the kinematics data flow: the arm config gives the URDF, the locked joints, the
tool and the base pose; this module turns them into forward kinematics, frame Jacobians and
limits, which IK (:mod:`kinematics.ik`), trajectories and the cell use. Everything is expressed in
the cell's world frame and ``q`` is in the order of the reduced Pinocchio model
(:attr:`RobotModel.joint_names`).

Two things are folded into the Pinocchio model once, at construction, so the hot loops (IK) pay
nothing for them:

* the base pose ``T_world_base`` is pre-multiplied into every placement attached to the universe,
  so Pinocchio's "world" is the cell's world;
* the tool point ``T_world_tool = T_world_flange @ T_flange_tool`` is an extra operational frame
  named :data:`TOOL_FRAME`, so its Jacobian is Pinocchio's own.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from kinematics.arm_config import ArmConfig, load_arm_config, reduce_model
from kinematics.exceptions import InvalidConfigurationError, UnknownNameError

TOOL_FRAME = "cell_tool"  # the frame added at the tool point (tool frame + fixed offset)


class RobotModel:
    """Forward kinematics, frame Jacobians and limits of one arm.

    Args:
        config: A validated arm config.

    Attributes:
        config: The arm config it was built from.
        nq: Number of (actuated) joints.
        joint_names: Joint names, model order.
        q_min, q_max: Position limits [rad or m].
        v_max, a_max, j_max: Velocity [rad/s], acceleration [rad/s^2], jerk [rad/s^3] limits.
        q_home: Home configuration.
        tool_frame: The URDF frame carrying the tool (the flange).
        frame_names: Every frame name, including :data:`TOOL_FRAME`.
        T_world_base: Base pose in the cell (4x4).
        pin_model, pin_data: The Pinocchio model (base pose folded in) and its data, for callers
            that need raw speed (the IK backends).
        tool_frame_id: Pinocchio frame id of the tool point :data:`TOOL_FRAME`.
    """

    def __init__(self, config: ArmConfig) -> None:
        if not isinstance(config, ArmConfig):
            raise TypeError(f"RobotModel needs an ArmConfig, got {type(config).__name__}")
        self.config = config
        full = pin.buildModelFromUrdf(str(config.urdf_path))
        model = reduce_model(full, dict(config.locked_joints), config.file)
        T_world_base = pin.SE3(config.T_world_base)
        # Fold the base pose into everything hanging from the universe (joint 0).
        for joint_id in range(1, model.njoints):
            if model.parents[joint_id] == 0:
                model.jointPlacements[joint_id] = T_world_base * model.jointPlacements[joint_id]
        for frame_id in range(model.nframes):
            frame = model.frames[frame_id]
            if frame.parentJoint == 0:
                frame.placement = T_world_base * frame.placement
                model.frames[frame_id] = frame
        flange_id = _find_frame(model, config.tool_frame)
        flange = model.frames[flange_id]
        model.addFrame(
            pin.Frame(
                TOOL_FRAME,
                flange.parentJoint,
                flange_id,
                flange.placement * pin.SE3(config.T_flange_tool),
                pin.FrameType.OP_FRAME,
            )
        )
        self.pin_model = model
        self.pin_data = model.createData()
        self.tool_frame_id = model.getFrameId(TOOL_FRAME)
        self.flange_frame_id = flange_id

        self.nq = model.nq
        self.joint_names = tuple(model.names[j] for j in range(1, model.njoints))
        if self.joint_names != tuple(config.joint_names):
            raise InvalidConfigurationError("model joint order differs from the arm config")
        self.q_min = _readonly(model.lowerPositionLimit)
        self.q_max = _readonly(model.upperPositionLimit)
        self.v_max = config.max_velocity
        self.a_max = config.max_acceleration
        self.j_max = config.max_jerk
        self.q_home = config.q_home
        self.tool_frame = config.tool_frame
        self.T_world_base = config.T_world_base
        self.frame_names = tuple(f.name for f in model.frames)
        self._frame_ids: dict[str, int] = {}
        for name in self.frame_names:
            self._frame_ids.setdefault(name, _find_frame(model, name))

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_config(cls, config: ArmConfig) -> RobotModel:
        """The model of a loaded arm config."""
        return cls(config)

    @classmethod
    def load(cls, name_or_path: str | Path) -> RobotModel:
        """The model of an arm in ``urdf/arms/`` (by name) or of an arm TOML file (by path)."""
        return cls(load_arm_config(name_or_path))

    @property
    def name(self) -> str:
        return self.config.name

    def __repr__(self) -> str:
        return f"RobotModel({self.config.name!r}, nq={self.nq}, tool_frame={self.tool_frame!r})"

    # ------------------------------------------------------------------ kinematics
    def frame_id(self, frame: str | None) -> int:
        """Pinocchio id of a frame name; ``None`` is the tool point."""
        if frame is None:
            return self.tool_frame_id
        try:
            return self._frame_ids[frame]
        except KeyError:
            raise UnknownNameError("frame", frame, self.frame_names) from None

    def fk(self, q: np.ndarray, frame: str | None = None) -> np.ndarray:
        """Forward kinematics ``T_world_frame`` (4x4).

        Args:
            q: Joint configuration, model order.
            frame: A frame name; ``None`` is the tool point (tool frame with its fixed offset).
        """
        q = self.check_q(q)
        frame_id = self.frame_id(frame)
        pin.forwardKinematics(self.pin_model, self.pin_data, q)
        return pin.updateFramePlacement(self.pin_model, self.pin_data, frame_id).homogeneous

    def fk_all(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """``T_world_frame`` of every frame, by name (first frame of each name)."""
        q = self.check_q(q)
        pin.framesForwardKinematics(self.pin_model, self.pin_data, q)
        return {
            name: self.pin_data.oMf[frame_id].homogeneous
            for name, frame_id in self._frame_ids.items()
        }

    def jacobian(self, q: np.ndarray, frame: str | None = None) -> np.ndarray:
        """Frame Jacobian (6, nq), world-aligned at the frame origin, linear rows first.

        ``[v; w] = J(q) dq`` with ``v`` the velocity of the frame origin and ``w`` the angular
        velocity, both in world axes (Pinocchio's ``LOCAL_WORLD_ALIGNED``).
        """
        q = self.check_q(q)
        frame_id = self.frame_id(frame)
        # Pinocchio returns a fresh array: no copy needed.
        return pin.computeFrameJacobian(
            self.pin_model, self.pin_data, q, frame_id, pin.LOCAL_WORLD_ALIGNED
        )

    # ------------------------------------------------------------------ limits
    def within_limits(self, q: np.ndarray, tol: float = 0.0) -> bool:
        """Whether every joint is within ``[q_min - tol, q_max + tol]``."""
        q = self.check_q(q)
        return bool(np.all(q >= self.q_min - tol) and np.all(q <= self.q_max + tol))

    def random_q(self, rng: np.random.Generator) -> np.ndarray:
        """A configuration drawn uniformly within the position limits."""
        return rng.uniform(self.q_min, self.q_max)

    def mid_q(self) -> np.ndarray:
        """The middle of every joint range (the seed of the TRAC-IK benchmark protocol)."""
        return 0.5 * (self.q_min + self.q_max)

    def check_q(self, q: np.ndarray) -> np.ndarray:
        """``q`` as a float array of shape (nq,), or :class:`InvalidConfigurationError`."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nq,):
            raise InvalidConfigurationError(
                f"{self.config.name}: q must have shape ({self.nq},) for joints "
                f"{list(self.joint_names)}, got shape {q.shape}"
            )
        if not np.isfinite(q).all():
            raise InvalidConfigurationError(f"{self.config.name}: q has NaN/Inf: {q.tolist()}")
        return q


def _find_frame(model: pin.Model, name: str) -> int:
    """Frame id by name, preferring the link (BODY) frame when a joint shares the name."""
    if model.existFrame(name, pin.FrameType.BODY):
        return model.getFrameId(name, pin.FrameType.BODY)
    if not model.existFrame(name):
        raise UnknownNameError("frame", name, {f.name for f in model.frames})
    return model.getFrameId(name)


def _readonly(values) -> np.ndarray:
    array = np.array(values, dtype=float)
    array.flags.writeable = False
    return array
