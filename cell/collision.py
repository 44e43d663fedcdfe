"""Collision checking of arm configurations against the cell's fixed geometry, with PyBullet.

Data flow: the reorientation planner (:mod:`kinematics.reorient`) asks "is configuration ``q``
clear?" through its :class:`~kinematics.reorient.CollisionChecker` protocol; kinematics may not
import PyBullet, so the cell injects this implementation. It holds a *private* PyBullet DIRECT
client with the arm URDF at the cell's base pose and the table, conveyor, pedestal and reject bin
as one static compound body. Parts are not in it: the tool touching the part it carries, and the
carried part touching its support, are wanted contacts.

What is checked, with ``getClosestPoints`` (about 0.1 ms for all links against all boxes):

* every arm link except those rigidly fixed to the base (the base stands on the table) against
  the obstacle boxes, with a clearance ``margin``;
* pairs of arm links that are neither in one rigid group nor in neighbouring groups and that are
  clear at the home configuration (mesh overlap between touching links is not a collision);
* an optional tool proxy: a cylinder from the flange to ``tip_clearance`` short of the tool point,
  for arms whose tool frame has a long offset (a suction tool on a bare flange).
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from cell._pybullet import p
from cell.exceptions import CellError
from cell.layout import CellConfig
from kinematics.arm_config import ArmConfig
from kinematics.rotations import matrix_to_quat_xyzw

__all__ = ["ObstacleBox", "PyBulletCollisionChecker", "obstacles_from_layout"]


class ObstacleBox(NamedTuple):
    """An axis-aligned box of the cell's fixed geometry.

    Attributes:
        name: Readable name ("table", "conveyor", ...).
        center_xyz: Box centre in the world [m].
        size_xyz: Full side lengths [m].
    """

    name: str
    center_xyz: tuple[float, float, float]
    size_xyz: tuple[float, float, float]


def obstacles_from_layout(cell: CellConfig) -> list[ObstacleBox]:
    """The fixed boxes of a cell layout: table, conveyor belt, place pedestal, reject bin.

    The conveyor is a box of height ``top_z`` on the table, spanning ``start_xy`` to ``end_xy``
    along its length plus the belt slab's margin at both ends (:data:`cell.world.BELT_MARGIN`,
    the slab at its home position) and ``width`` across.
    The reject bin is taken as a solid box of its size, which is conservative for its walls.
    """
    from cell.world import BELT_MARGIN

    table = ObstacleBox("table", tuple(cell.table.center_xyz), tuple(cell.table.size_xyz))
    top = cell.table.center_xyz[2] + cell.table.size_xyz[2] / 2.0
    start = np.asarray(cell.conveyor.start_xy, float)
    end = np.asarray(cell.conveyor.end_xy, float)
    along = end - start
    length = float(np.linalg.norm(along))
    w = cell.conveyor.width
    if abs(along[1]) > 1e-9 and abs(along[0]) > 1e-9:
        raise CellError("obstacles_from_layout: the conveyor must run along x or y")
    centre = 0.5 * (start + end)
    # The belt slab at its home position (cell.world): BELT_MARGIN beyond both ends.
    slab = length + 2 * BELT_MARGIN
    size_xy = (slab, w) if abs(along[0]) > abs(along[1]) else (w, slab)
    belt_h = cell.conveyor.top_z - top
    boxes = [table]
    if belt_h > 0:
        boxes.append(
            ObstacleBox(
                "conveyor",
                (float(centre[0]), float(centre[1]), top + belt_h / 2.0),
                (size_xy[0], size_xy[1], belt_h),
            )
        )
    ped = cell.place.pedestal_size_xyz
    boxes.append(
        ObstacleBox("pedestal", (cell.place.xy[0], cell.place.xy[1], top + ped[2] / 2.0), ped)
    )
    b = cell.reject_bin.size_xyz
    boxes.append(
        ObstacleBox("reject_bin", (cell.reject_bin.xy[0], cell.reject_bin.xy[1], top + b[2] / 2), b)
    )
    return boxes


class PyBulletCollisionChecker:
    """Arm-vs-cell and arm-vs-arm collision checks on a private PyBullet DIRECT client.

    Implements :class:`kinematics.reorient.CollisionChecker`.

    Args:
        arm: The arm config; its ``T_world_base`` is the base pose used (apply the cell layout's
            base pose with :meth:`ArmConfig.with_base_pose` first).
        obstacles: The fixed boxes (see :func:`obstacles_from_layout`).
        margin: Clearance an arm link must keep from the boxes [m].
        self_margin: Clearance between non-neighbouring arm links [m].
        tool_radius: Radius of the tool proxy cylinder [m].
        tip_clearance: How far short of the tool point the proxy ends [m]; the cup's tip touches
            parts and supports on purpose.

    Raises:
        CellError: Negative margins or radius, a box with a non-positive side, or a URDF that
            PyBullet cannot load.
    """

    def __init__(
        self,
        arm: ArmConfig,
        obstacles: Sequence[ObstacleBox],
        *,
        margin: float = 0.003,  # [m]
        self_margin: float = 0.0,  # [m]
        tool_radius: float = 0.012,  # [m]
        tip_clearance: float = 0.01,  # [m]
    ) -> None:
        if margin < 0 or self_margin < 0 or tool_radius <= 0 or tip_clearance < 0:
            raise CellError(
                "PyBulletCollisionChecker: need margin >= 0, self_margin >= 0, tool_radius > 0, "
                f"tip_clearance >= 0; got {margin}, {self_margin}, {tool_radius}, {tip_clearance}"
            )
        obstacles = list(obstacles)
        for box in obstacles:
            if len(box.size_xyz) != 3 or min(box.size_xyz) <= 0:
                raise CellError(f"obstacle {box.name!r} needs 3 positive sides, got {box.size_xyz}")
        self.arm = arm
        self.obstacles = tuple(obstacles)
        self.margin = float(margin)
        self.self_margin = float(self_margin)
        self._extra: list[int] = []  # bodies added by extra_box
        self._client = p.connect(p.DIRECT)
        try:
            self._build(tool_radius, tip_clearance)
        except Exception:
            p.disconnect(self._client)
            raise

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_layout(cls, cell: CellConfig, arm: ArmConfig, **kwargs) -> PyBulletCollisionChecker:
        """A checker for ``arm`` in the layout ``cell``: the layout's base pose and boxes, and the
        suction cup's radius for the tool proxy (unless ``tool_radius`` is given).

        Pass the same arm config the planner's ``RobotModel`` is built from (with the cup's
        length in ``T_flange_tool`` when the tool point is the cup's lip).
        """
        from kinematics.rotations import make_T, rpy_to_matrix

        T_world_base = make_T(rpy_to_matrix(cell.arm.base_rpy), cell.arm.base_xyz)
        suction = getattr(cell, "suction", None)
        if suction is not None:
            kwargs.setdefault("tool_radius", suction.radius)
        return cls(arm.with_base_pose(T_world_base), obstacles_from_layout(cell), **kwargs)

    def _build(self, tool_radius: float, tip_clearance: float) -> None:
        c = self._client
        for d in self.arm.package_dirs:
            p.setAdditionalSearchPath(str(d), physicsClientId=c)
        T = np.asarray(self.arm.T_world_base, float)
        try:
            self._robot = p.loadURDF(
                str(self.arm.urdf_path),
                basePosition=T[:3, 3].tolist(),
                baseOrientation=matrix_to_quat_xyzw(T[:3, :3]).tolist(),
                useFixedBase=True,
                # Self contacts then come from one broad-phase pass (performCollisionDetection),
                # far cheaper than a closest-point query per link pair.
                flags=p.URDF_USE_SELF_COLLISION,
                physicsClientId=c,
            )
        except p.error as error:
            raise CellError(f"PyBullet cannot load {self.arm.urdf_path}: {error}") from error
        n = p.getNumJoints(self._robot, physicsClientId=c)
        names = {}
        parent = {}
        movable = {}
        link_names = {-1: "base"}
        for j in range(n):
            info = p.getJointInfo(self._robot, j, physicsClientId=c)
            names[info[1].decode()] = j
            parent[j] = info[16]
            link_names[j] = info[12].decode()
            movable[j] = info[2] != p.JOINT_FIXED
        missing = [jn for jn in self.arm.joint_names if jn not in names]
        if missing:
            raise CellError(f"PyBullet's model of {self.arm.urdf_path} lacks joints {missing}")
        self._joint_ids = [names[jn] for jn in self.arm.joint_names]
        for jn, value in self.arm.locked_joints.items():
            if jn in names:
                p.resetJointState(self._robot, names[jn], value, physicsClientId=c)
                movable[names[jn]] = False
        # Rigid groups: links joined by fixed (or locked) joints move as one.
        group = {-1: -1}
        for j in range(n):
            group[j] = group[parent[j]] if not movable[j] else j
        has_shape = {
            j: bool(p.getCollisionShapeData(self._robot, j, physicsClientId=c))
            for j in range(-1, n)
        }
        self._link_names = link_names
        self._env_links = {j for j in range(n) if group[j] != -1 and has_shape[j]}
        group_parent = {g: group[parent[g]] for g in set(group.values()) if g != -1}

        def neighbours(a: int, b: int) -> bool:
            ga, gb = group[a], group[b]
            return ga == gb or group_parent.get(ga) == gb or group_parent.get(gb) == ga

        shaped = [j for j in range(-1, n) if has_shape[j]]
        candidate_pairs = [
            (a, b) for i, a in enumerate(shaped) for b in shaped[i + 1 :] if not neighbours(a, b)
        ]
        # The obstacle boxes: one static compound body, so one query covers every box.
        if self.obstacles:
            shape = p.createCollisionShapeArray(
                [p.GEOM_BOX] * len(self.obstacles),
                halfExtents=[[s / 2.0 for s in b.size_xyz] for b in self.obstacles],
                collisionFramePositions=[list(b.center_xyz) for b in self.obstacles],
                physicsClientId=c,
            )
            self._env = p.createMultiBody(0, shape, physicsClientId=c)
        else:
            self._env = None
        # Tool proxy for long tool offsets (the flange alone carries no geometry there).
        self._tool = None
        T_flange_tool = np.asarray(self.arm.T_flange_tool, float)
        length = float(np.linalg.norm(T_flange_tool[:3, 3])) - tip_clearance
        if length > 0.01:
            if self.arm.tool_frame not in link_names.values():
                raise CellError(f"tool frame {self.arm.tool_frame!r} is not a PyBullet link")
            self._flange_link = next(j for j, nm in link_names.items() if nm == self.arm.tool_frame)
            axis = T_flange_tool[:3, 3] / np.linalg.norm(T_flange_tool[:3, 3])
            # Cylinder along its own z, centred halfway along the flange -> tip axis.
            z = np.array([0.0, 0.0, 1.0])
            v = np.cross(z, axis)
            if np.linalg.norm(v) < 1e-9:
                R = np.eye(3) if axis[2] > 0 else np.diag([1.0, -1.0, -1.0])
            else:
                from kinematics.rotations import exp3

                R = exp3(v / np.linalg.norm(v) * np.arccos(np.clip(axis @ z, -1, 1)))
            self._T_flange_proxy = np.eye(4)
            self._T_flange_proxy[:3, :3] = R
            self._T_flange_proxy[:3, 3] = axis * length / 2.0
            self._flange_proxy = (
                self._T_flange_proxy[:3, 3].tolist(),
                matrix_to_quat_xyzw(self._T_flange_proxy[:3, :3]).tolist(),
            )
            tool_shape = p.createCollisionShape(
                p.GEOM_CYLINDER, radius=tool_radius, height=length, physicsClientId=c
            )
            self._tool = p.createMultiBody(0, tool_shape, physicsClientId=c)
        self._set_q(np.asarray(self.arm.q_home, float))
        # Pairs already touching at home are mounting overlaps of the meshes, not collisions.
        self._self_pairs = [
            (a, b)
            for a, b in candidate_pairs
            if not p.getClosestPoints(
                self._robot, self._robot, 0.0, linkIndexA=a, linkIndexB=b, physicsClientId=c
            )
        ]
        self._self_pair_set = {frozenset(pair) for pair in self._self_pairs}

    # ------------------------------------------------------------------ queries
    def _set_q(self, q: np.ndarray) -> None:
        q = np.asarray(q, dtype=float)
        if q.shape != (len(self._joint_ids),) or not np.all(np.isfinite(q)):
            raise CellError(
                f"collision check: q must be {len(self._joint_ids)} finite numbers for "
                f"{list(self.arm.joint_names)}, got {q.tolist()}"
            )
        c = self._client
        p.resetJointStatesMultiDof(
            self._robot, self._joint_ids, [[float(v)] for v in q], physicsClientId=c
        )
        if self._tool is not None:
            state = p.getLinkState(
                self._robot, self._flange_link, computeForwardKinematics=True, physicsClientId=c
            )
            pos, orn = p.multiplyTransforms(
                state[4], state[5], *self._flange_proxy, physicsClientId=c
            )
            p.resetBasePositionAndOrientation(self._tool, pos, orn, physicsClientId=c)

    def contacts(self, q: np.ndarray, margin: float | None = None) -> list[tuple[str, str, float]]:
        """Every pair closer than its clearance at ``q``: ``(link, other, distance [m])``.

        ``other`` is an obstacle name, another link name, or ``"tool"`` for the tool proxy.
        """
        env_margin = self.margin if margin is None else float(margin)
        self._set_q(q)
        c = self._client
        hits: list[tuple[str, str, float]] = []
        if self._env is not None:
            for point in p.getClosestPoints(self._robot, self._env, env_margin, physicsClientId=c):
                if point[3] in self._env_links and point[8] < env_margin:
                    hits.append((self._link_names[point[3]], self._box_name(point), point[8]))
            if self._tool is not None:
                for point in p.getClosestPoints(
                    self._tool, self._env, env_margin, physicsClientId=c
                ):
                    if point[8] < env_margin:
                        hits.append(("tool", self._box_name(point), point[8]))
        for a, b in self._self_pairs:
            for point in p.getClosestPoints(
                self._robot,
                self._robot,
                self.self_margin,
                linkIndexA=a,
                linkIndexB=b,
                physicsClientId=c,
            ):
                if point[8] < self.self_margin or (self.self_margin == 0 and point[8] <= 0):
                    hits.append((self._link_names[a], self._link_names[b], point[8]))
                    break
        return hits

    def _box_name(self, point) -> str:
        # Compound shapes report the base as link -1; the nearest box is found geometrically.
        xyz = np.asarray(point[6], float)
        best, best_d = "obstacle", np.inf
        for box in self.obstacles:
            lo = np.asarray(box.center_xyz) - np.asarray(box.size_xyz) / 2
            hi = np.asarray(box.center_xyz) + np.asarray(box.size_xyz) / 2
            d = float(np.linalg.norm(xyz - np.clip(xyz, lo, hi)))
            if d < best_d:
                best, best_d = box.name, d
        return best

    @contextlib.contextmanager
    def extra_box(self, box: ObstacleBox):
        """While the context lasts, :meth:`in_collision` also checks ``box`` (a part lying in
        the cell, say): a body in this checker's own client, removed on exit. Far cheaper than
        a second checker (which loads the arm's URDF again)."""
        if len(box.size_xyz) != 3 or min(box.size_xyz) <= 0:
            raise CellError(f"obstacle {box.name!r} needs 3 positive sides, got {box.size_xyz}")
        c = self._client
        half = [float(v) / 2.0 for v in box.size_xyz]
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=c)
        body = p.createMultiBody(0, shape, basePosition=list(box.center_xyz), physicsClientId=c)
        self._extra.append(body)
        try:
            yield self
        finally:
            self._extra.remove(body)
            p.removeBody(body, physicsClientId=c)

    def _extra_hit(self) -> bool:
        c = self._client
        for body in self._extra:
            for point in p.getClosestPoints(self._robot, body, self.margin, physicsClientId=c):
                if point[3] in self._env_links and point[8] < self.margin:
                    return True
            if self._tool is not None and any(
                point[8] < self.margin
                for point in p.getClosestPoints(self._tool, body, self.margin, physicsClientId=c)
            ):
                return True
        return False

    def in_collision(self, q: np.ndarray) -> bool:
        """Whether ``q`` brings the arm (or tool proxy) within ``margin`` of a box (the layout's,
        or one added by :meth:`extra_box`), or a link into another."""
        self._set_q(q)
        c = self._client
        if self._extra and self._extra_hit():
            return True
        if self._env is not None:
            for point in p.getClosestPoints(self._robot, self._env, self.margin, physicsClientId=c):
                if point[3] in self._env_links and point[8] < self.margin:
                    return True
            if self._tool is not None and any(
                point[8] < self.margin
                for point in p.getClosestPoints(
                    self._tool, self._env, self.margin, physicsClientId=c
                )
            ):
                return True
        return self._self_collision()

    def _self_collision(self) -> bool:
        c = self._client
        if self.self_margin > 0:  # a clearance needs closest points: slower, exact
            return any(
                point[8] < self.self_margin
                for a, b in self._self_pairs
                for point in p.getClosestPoints(
                    self._robot, self._robot, self.self_margin, linkIndexA=a, linkIndexB=b,
                    physicsClientId=c,
                )
            )  # fmt: skip
        # One broad-phase pass gives every touching pair (penetration: distance < 0).
        p.performCollisionDetection(physicsClientId=c)
        return any(
            point[8] < 0.0 and frozenset((point[3], point[4])) in self._self_pair_set
            for point in p.getContactPoints(self._robot, self._robot, physicsClientId=c)
        )

    def min_distance(self, q: np.ndarray, horizon: float = 0.2) -> float:
        """Smallest distance [m] from a checked link (or the tool proxy) to a box, up to
        ``horizon`` (returned when nothing is nearer); negative is penetration."""
        self._set_q(q)
        c = self._client
        best = float(horizon)
        if self._env is None:
            return best
        for point in p.getClosestPoints(self._robot, self._env, horizon, physicsClientId=c):
            if point[3] in self._env_links:
                best = min(best, point[8])
        if self._tool is not None:
            for point in p.getClosestPoints(self._tool, self._env, horizon, physicsClientId=c):
                best = min(best, point[8])
        return best

    def close(self) -> None:
        """Disconnect the private client (idempotent)."""
        if self._client is not None:
            with contextlib.suppress(p.error):
                p.disconnect(self._client)
            self._client = None

    def __del__(self) -> None:  # a checker that goes out of scope frees its client
        with contextlib.suppress(Exception):
            self.close()
