"""The PyBullet world of the cell, built from the layout (``urdf/cell.toml``) and an arm config.

Where it sits: :mod:`cell.run` builds one :class:`CellWorld` per run; the controller
(:mod:`cell.controller`) drives the arm's motors in it, the tool (:mod:`cell.tool`) grips parts
in it, the cameras (:mod:`cell.camera`) render it. It is the only place that creates bodies.

What is in it:

* the table (a static box, top at ``z = 0``);
* the conveyor: a **kinematic belt**, a slab on a prismatic joint driven by a velocity motor.
  Parts ride on it by friction only; nothing ever sets a part's pose after it is spawned. When
  the belt has run one conveyor length it wraps: the *slab* (never a part) is reset upstream
  with its velocity kept, which is what the surface of a real looped belt does;
* the place/regrasp station's pedestal and the reject bin (floor and four walls);
* the arm (its URDF at the layout's base pose, with the suction cup added as a link on its tool
  link) with its locked joints held by their motors.

Ground truth (part poses) is read here only by :meth:`CellWorld.part_pose`, which
:mod:`cell.scoring`, the spawn logic and the bin clean-up use; the decision path never calls
it. Frames are rendered only on request (:meth:`CellWorld.render`), never while stepping.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from cell._pybullet import p, pybullet_data
from cell.camera import CameraSpec, Frame, render
from cell.exceptions import CellConfigError, CellError
from cell.layout import ArrivalView, CellConfig
from kinematics.arm_config import ArmConfig
from kinematics.rotations import matrix_to_quat_xyzw, rpy_to_matrix

__all__ = ["BELT_THICKNESS", "CUP_LINK", "CellWorld", "JointState", "render_arrival_views"]

CUP_LINK = "cell_suction_cup"  # the cup's link, added to the arm's URDF (lip at its origin)

BELT_THICKNESS = 0.012  # [m] the slab; its top is the conveyor's top_z
BELT_MARGIN = 0.06  # [m] slab beyond the conveyor's start
# [m] slab beyond its end: its edge must stay out of camera 1's view at every belt position, or
# the edge moving through the image would look like an object.
BELT_RUNOUT = 0.15
BELT_FORCE = 500.0  # [N] the belt drive: far stronger than any part's inertia
WALL = 0.01  # [m] reject bin wall thickness
PART_FRICTION = 0.9
SOLVER_ITERATIONS = 10


def _absolute_mesh(name: str, arm: ArmConfig) -> str:
    """A URDF mesh path as an absolute file path (``package://`` and relative paths resolved)."""
    if name.startswith("package://"):
        rest = name[len("package://") :]
        for directory in arm.package_dirs:
            if (Path(directory) / rest).is_file():
                return str((Path(directory) / rest).resolve())
        return name
    if name and "://" not in name and not name.startswith("/"):
        return str((Path(arm.urdf_path).parent / name).resolve())
    return name


class JointState(NamedTuple):
    """Measured arm state: ``q`` [rad], ``qd`` [rad/s], model joint order."""

    q: np.ndarray
    qd: np.ndarray


def _box(client, half, xyz, rgba, mass=0.0, quat=(0.0, 0.0, 0.0, 1.0)) -> int:
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client)
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=client)
    return p.createMultiBody(mass, col, vis, xyz, quat, physicsClientId=client)


class CellWorld:
    """One PyBullet physics client holding the cell.

    Args:
        config: The cell layout.
        arm: The arm config; its base pose is replaced by the layout's.
        gui: Open a PyBullet GUI window instead of DIRECT mode.
        rng: Random generator for rendering noise (uncontrolled lighting).

    Raises:
        CellConfigError: The arm's URDF does not load in PyBullet, or its joint names or tool
            frame are missing from it.
    """

    def __init__(
        self,
        config: CellConfig,
        arm: ArmConfig,
        gui: bool = False,
        rng: np.random.Generator | None = None,
        suction=None,
    ) -> None:
        self.config = config
        self.arm = arm
        self.suction = suction  # a cell.tool.SuctionSpec: the cup becomes a link of the arm
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.client = p.connect(p.GUI if gui else p.DIRECT)
        if self.client < 0:
            raise CellError("cannot open the PyBullet GUI (is there a display?); drop --gui")
        c = self.client
        self.dt = float(config.timestep)  # [s]
        self.steps = 0
        p.setTimeStep(self.dt, physicsClientId=c)
        # Ten solver iterations hold every contact and constraint of the cell (the arm is
        # motor-driven, parts rest or are held rigidly) at a fifth less time per step.
        p.setPhysicsEngineParameter(numSolverIterations=SOLVER_ITERATIONS, physicsClientId=c)
        p.setGravity(0.0, 0.0, -9.81, physicsClientId=c)
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=c)
        self._pre_step = []  # callbacks run before every physics step (the tool, the belt)

        from cell.parts.stage import PEDESTAL_RGBA, TABLE_RGBA

        t = config.table
        self.table_id = _box(c, [s / 2 for s in t.size_xyz], t.center_xyz, list(TABLE_RGBA))
        self._build_conveyor()
        pl = config.place
        half = [s / 2 for s in pl.pedestal_size_xyz]
        self.pedestal_id = _box(c, half, [pl.xy[0], pl.xy[1], half[2]], list(PEDESTAL_RGBA))
        self._build_bin()
        self._load_arm()
        self.parts: list[int] = []

    # ------------------------------------------------------------------ construction

    def _build_conveyor(self) -> None:
        c, conv = self.client, self.config.conveyor
        start, end = np.asarray(conv.start_xy, float), np.asarray(conv.end_xy, float)
        length = float(np.linalg.norm(end - start))
        if length <= 0.0:
            raise CellConfigError(
                "the conveyor's start and end must differ",
                file=self.config.file,
                field="conveyor.end_xy",
                value=list(conv.end_xy),
            )
        self.belt_axis = np.array([*(end - start) / length, 0.0])
        self.belt_length = length  # [m] one transport
        yaw = math.atan2(self.belt_axis[1], self.belt_axis[0])
        quat = matrix_to_quat_xyzw(rpy_to_matrix([0.0, 0.0, yaw]))
        # At joint value 0 the slab spans [-margin, length + runout] along the axis from start.
        slab_len = length + BELT_MARGIN + BELT_RUNOUT
        half = [slab_len / 2, conv.width / 2, BELT_THICKNESS / 2]
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=c)
        vis = p.createVisualShape(
            p.GEOM_BOX, halfExtents=half, rgbaColor=[0.12, 0.12, 0.14, 1.0], physicsClientId=c
        )
        centre = start + ((length + BELT_RUNOUT - BELT_MARGIN) / 2) * self.belt_axis[:2]
        self.belt_id = p.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=-1,
            baseVisualShapeIndex=-1,
            basePosition=[centre[0], centre[1], conv.top_z - BELT_THICKNESS / 2],
            baseOrientation=quat,
            linkMasses=[2.0],
            linkCollisionShapeIndices=[col],
            linkVisualShapeIndices=[vis],
            linkPositions=[[0.0, 0.0, 0.0]],
            linkOrientations=[[0.0, 0.0, 0.0, 1.0]],
            linkInertialFramePositions=[[0.0, 0.0, 0.0]],
            linkInertialFrameOrientations=[[0.0, 0.0, 0.0, 1.0]],
            linkParentIndices=[0],
            linkJointTypes=[p.JOINT_PRISMATIC],
            linkJointAxis=[[1.0, 0.0, 0.0]],
            physicsClientId=c,
        )
        p.setCollisionFilterPair(self.belt_id, self.table_id, 0, -1, 0, physicsClientId=c)
        p.changeDynamics(self.belt_id, 0, lateralFriction=1.0, physicsClientId=c)
        self.belt_speed = 0.0
        self._drive_belt(0.0)

    def _drive_belt(self, speed: float) -> None:
        self.belt_speed = float(speed)
        p.setJointMotorControl2(
            self.belt_id,
            0,
            p.VELOCITY_CONTROL,
            targetVelocity=self.belt_speed,
            force=BELT_FORCE,
            physicsClientId=self.client,
        )

    def _build_bin(self) -> None:
        c, b = self.client, self.config.reject_bin
        sx, sy, sz = b.size_xyz
        x, y = b.xy
        grey = [0.35, 0.3, 0.25, 1.0]
        self.bin_ids = [
            _box(c, [sx / 2, sy / 2, WALL / 2], [x, y, WALL / 2], grey),
            _box(c, [WALL / 2, sy / 2, sz / 2], [x - sx / 2, y, sz / 2], grey),
            _box(c, [WALL / 2, sy / 2, sz / 2], [x + sx / 2, y, sz / 2], grey),
            _box(c, [sx / 2, WALL / 2, sz / 2], [x, y - sy / 2, sz / 2], grey),
            _box(c, [sx / 2, WALL / 2, sz / 2], [x, y + sy / 2, sz / 2], grey),
        ]

    def _load_arm(self) -> None:
        c, arm = self.client, self.arm
        for directory in arm.package_dirs:
            p.setAdditionalSearchPath(str(directory), physicsClientId=c)
        T = arm.T_world_base
        urdf_path = arm.urdf_path
        self._urdf_dir = None
        if self.suction is not None:
            urdf_path = self._urdf_with_cup(arm, self.suction)
        try:
            self.robot_id = p.loadURDF(
                str(urdf_path),
                T[:3, 3].tolist(),
                matrix_to_quat_xyzw(T[:3, :3]).tolist(),
                useFixedBase=True,
                flags=p.URDF_USE_INERTIA_FROM_FILE,
                physicsClientId=c,
            )
        except p.error as error:
            raise CellConfigError(
                f"PyBullet cannot load the arm's URDF: {error}",
                file=arm.file,
                field="urdf",
                value=str(arm.urdf_path),
            ) from None
        joints, links = {}, {}
        for j in range(p.getNumJoints(self.robot_id, physicsClientId=c)):
            info = p.getJointInfo(self.robot_id, j, physicsClientId=c)
            joints[info[1].decode()] = j
            links[info[12].decode()] = j
        missing = [n for n in arm.joint_names if n not in joints]
        if missing:
            raise CellConfigError(
                "the arm's joints are missing from the URDF that PyBullet loaded",
                file=arm.file,
                field="urdf",
                value=missing,
                choices=sorted(joints),
            )
        self.joint_ids = [joints[n] for n in arm.joint_names]
        self.locked_ids = {joints[n]: v for n, v in arm.locked_joints.items() if n in joints}
        if arm.tool_frame in links:
            self.tool_link = links[arm.tool_frame]
        elif arm.tool_frame in joints:
            self.tool_link = joints[arm.tool_frame]
        else:
            raise CellConfigError(
                "the tool frame is neither a link nor a joint of the URDF",
                file=arm.file,
                field="tool.frame",
                value=arm.tool_frame,
                choices=sorted(links),
            )
        self.T_link_tool = np.asarray(arm.T_flange_tool, dtype=float)
        self.cup_link = links.get(CUP_LINK, -1)
        self._arm_colours = {
            d[1]: tuple(d[7]) for d in p.getVisualShapeData(self.robot_id, physicsClientId=c)
        }
        # Initial state of the arm (before any physics): home, locked joints at their values.
        for j, q in zip(self.joint_ids, arm.q_home, strict=True):
            p.resetJointState(self.robot_id, j, float(q), physicsClientId=c)
        for j, value in self.locked_ids.items():
            p.resetJointState(self.robot_id, j, value, physicsClientId=c)
            p.setJointMotorControl2(
                self.robot_id, j, p.POSITION_CONTROL, targetPosition=value, force=200.0,
                physicsClientId=c,
            )  # fmt: skip
        # Joints that are neither actuated nor locked (none on the shipped arms) are left free.
        self.max_force = []
        for j in self.joint_ids:
            effort = p.getJointInfo(self.robot_id, j, physicsClientId=c)[10]
            self.max_force.append(float(effort) if effort > 0 else 200.0)
        for link in range(-1, p.getNumJoints(self.robot_id, physicsClientId=c)):
            p.changeDynamics(
                self.robot_id, link, linearDamping=0.0, angularDamping=0.0, physicsClientId=c
            )

    def _urdf_with_cup(self, arm: ArmConfig, spec) -> str:
        """The arm's URDF with the suction cup as one more fixed link on the tool link.

        A link of the arm's own multibody is rigid and costs the solver nothing, unlike a
        separate body held by a constraint. Mesh paths still resolve: the copy is read with the
        arm's package directories on PyBullet's search path, and relative mesh paths are made
        absolute.
        """
        import tempfile
        import xml.etree.ElementTree as ET

        from cell.tool import CUP_STUB, tool_point_offset
        from kinematics.rotations import matrix_to_rpy

        tree = ET.parse(arm.urdf_path)
        root = tree.getroot()
        links = {e.get("name") for e in root.findall("link")}
        parent = arm.tool_frame
        if parent not in links:
            for joint in root.findall("joint"):
                if joint.get("name") == parent:
                    parent = joint.find("child").get("link")
                    break
        if parent not in links:
            raise CellConfigError(
                "the tool frame is neither a link nor a joint of the URDF",
                file=arm.file,
                field="tool.frame",
                value=arm.tool_frame,
                choices=sorted(links),
            )
        for mesh in root.iter("mesh"):
            mesh.set("filename", _absolute_mesh(mesh.get("filename", ""), arm))
        T_link_lip = np.asarray(arm.T_flange_tool, float) @ tool_point_offset(spec)
        height = spec.length + CUP_STUB
        link = ET.SubElement(root, "link", name=CUP_LINK)
        for tag in ("visual", "collision"):
            element = ET.SubElement(link, tag)
            ET.SubElement(element, "origin", xyz=f"0 0 {-height / 2}", rpy="0 0 0")
            geometry = ET.SubElement(element, "geometry")
            ET.SubElement(geometry, "cylinder", radius=str(spec.radius), length=str(height))
            if tag == "visual":
                material = ET.SubElement(element, "material", name="cup_blue")
                ET.SubElement(material, "color", rgba="0.15 0.45 0.85 1")
        inertial = ET.SubElement(link, "inertial")
        ET.SubElement(inertial, "origin", xyz=f"0 0 {-height / 2}", rpy="0 0 0")
        ET.SubElement(inertial, "mass", value="0.02")
        ET.SubElement(inertial, "inertia", ixx="1e-6", ixy="0", ixz="0", iyy="1e-6", iyz="0",
                      izz="1e-6")  # fmt: skip
        joint = ET.SubElement(root, "joint", name=CUP_LINK + "_joint", type="fixed")
        ET.SubElement(joint, "parent", link=parent)
        ET.SubElement(joint, "child", link=CUP_LINK)
        rpy = matrix_to_rpy(T_link_lip[:3, :3])
        ET.SubElement(
            joint,
            "origin",
            xyz=" ".join(f"{v:.9g}" for v in T_link_lip[:3, 3]),
            rpy=" ".join(f"{v:.9g}" for v in rpy),
        )
        self._urdf_dir = tempfile.TemporaryDirectory(prefix="cell_arm_")
        path = Path(self._urdf_dir.name) / Path(arm.urdf_path).name
        tree.write(path)
        return str(path)

    # ------------------------------------------------------------------ time

    @property
    def sim_time(self) -> float:
        """Simulated time since the world was built [s]."""
        return self.steps * self.dt

    def add_pre_step(self, callback) -> None:
        """Run ``callback()`` before every physics step (the tool's contact checks)."""
        self._pre_step.append(callback)

    def step(self, n: int = 1) -> None:
        """Advance physics by ``n`` control periods."""
        c = self.client
        for _ in range(int(n)):
            for callback in self._pre_step:
                callback()
            if self.belt_speed != 0.0:
                self._wrap_belt()
            p.stepSimulation(physicsClientId=c)
            self.steps += 1

    def wait(self, seconds: float) -> None:
        """Let physics run for ``seconds`` with the arm holding its last command."""
        self.step(max(0, int(round(seconds / self.dt))))

    # ------------------------------------------------------------------ the belt

    @property
    def belt_position(self) -> float:
        """How far the slab has moved from its home along the conveyor [m]."""
        return float(p.getJointState(self.belt_id, 0, physicsClientId=self.client)[0])

    def _wrap_belt(self) -> None:
        s = self.belt_position
        if s >= self.belt_length:
            velocity = p.getJointState(self.belt_id, 0, physicsClientId=self.client)[1]
            p.resetJointState(
                self.belt_id, 0, s - self.belt_length, velocity, physicsClientId=self.client
            )

    def wrap_belt_home(self) -> None:
        """Return the (empty) slab to its home so the next part rides the whole conveyor.

        Only the slab moves; a part that still lies on it keeps its pose (the belt surface slides
        under it, as a looped belt's does).
        """
        velocity = p.getJointState(self.belt_id, 0, physicsClientId=self.client)[1]
        p.resetJointState(self.belt_id, 0, 0.0, velocity, physicsClientId=self.client)

    def run_belt(self, speed: float | None = None) -> None:
        """Start the belt at ``speed`` [m/s] (default the layout's)."""
        self._drive_belt(self.config.conveyor.speed if speed is None else speed)

    def stop_belt(self) -> None:
        self._drive_belt(0.0)

    # ------------------------------------------------------------------ the arm

    def joint_state(self) -> JointState:
        states = p.getJointStates(self.robot_id, self.joint_ids, physicsClientId=self.client)
        return JointState(np.array([s[0] for s in states]), np.array([s[1] for s in states]))

    def command(self, q: np.ndarray, qd: np.ndarray | None = None, gains=(0.3, 1.0)) -> None:
        """Send one position-control set point to the arm's motors."""
        n = len(self.joint_ids)
        p.setJointMotorControlArray(
            self.robot_id,
            self.joint_ids,
            p.POSITION_CONTROL,
            targetPositions=list(map(float, q)),
            targetVelocities=list(map(float, qd)) if qd is not None else [0.0] * n,
            forces=self.max_force,
            positionGains=[gains[0]] * n,
            velocityGains=[gains[1]] * n,
            physicsClientId=self.client,
        )

    def T_world_tool(self) -> np.ndarray:
        """Measured pose of the tool point (the tool link's frame times the tool offset)."""
        state = p.getLinkState(
            self.robot_id, self.tool_link, computeForwardKinematics=True,
            physicsClientId=self.client,
        )  # fmt: skip
        T = np.eye(4)
        T[:3, :3] = np.array(p.getMatrixFromQuaternion(state[5])).reshape(3, 3)
        T[:3, 3] = state[4]
        return T @ self.T_link_tool

    def arm_contacts(self, exclude: tuple[int, ...] = ()) -> list[tuple[int, int]]:
        """(other body, arm link) pairs in contact now, ignoring ``exclude`` bodies."""
        points = p.getContactPoints(bodyA=self.robot_id, physicsClientId=self.client)
        return sorted({(pt[2], pt[3]) for pt in points if pt[2] not in exclude})

    # ------------------------------------------------------------------ parts

    def spawn_part(self, part_id: str, xyz, quat_xyzw) -> int:
        """Create a workpiece (the only time its pose is set; physics moves it afterwards)."""
        from cell.parts import spawn_part

        body = spawn_part(self.client, part_id, tuple(xyz), tuple(quat_xyzw))
        p.changeDynamics(body, -1, lateralFriction=PART_FRICTION, physicsClientId=self.client)
        self.parts.append(body)
        return body

    def part_pose(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        """Ground truth (position, quaternion xyzw) of a part: for spawning checks and scoring."""
        xyz, quat = p.getBasePositionAndOrientation(body, physicsClientId=self.client)
        return np.array(xyz), np.array(quat)

    def remove_part(self, body: int) -> None:
        """Remove a part that has left the cell (fallen into the bin or off the table)."""
        p.removeBody(body, physicsClientId=self.client)
        self.parts.remove(body)

    # ------------------------------------------------------------------ cameras

    def render(self, spec: CameraSpec) -> Frame:
        """One RGB-D frame of ``spec`` under the layout's lighting (about 37 ms).

        TinyRenderer rasterises every visual mesh, in view or not, and the arm's meshes cost
        more than the rest of the scene together. So the arm is culled: when no link's bounding
        box reaches into the camera's view frustum, its visuals are switched off for this frame
        (the image is the same pixel for pixel: shadows are off) and restored right after.
        """
        if self._arm_in_view(spec):
            return render(self.client, spec, self.config.lighting, self.rng)
        c = self.client
        for link, rgba in self._arm_colours.items():
            p.changeVisualShape(self.robot_id, link, rgbaColor=[*rgba[:3], 0.0], physicsClientId=c)
        try:
            return render(self.client, spec, self.config.lighting, self.rng)
        finally:
            for link, rgba in self._arm_colours.items():
                p.changeVisualShape(self.robot_id, link, rgbaColor=list(rgba), physicsClientId=c)

    def render_view(self, view: ArrivalView) -> Frame:
        """One frame of an arrival view (``[arrival_views.NAME]`` of the layout).

        A camera below the belt looks up through a window in the belt and the table at the
        input station. TinyRenderer has no transparency, so the window is modelled by hiding
        the belt slab and the table for that camera's frame only (restored right after); the
        part rests on the belt as before, by physics.
        """
        if not view.below_belt:
            return self.render(view.spec)
        c = self.client
        hidden = [(self.belt_id, 0), (self.table_id, -1)]
        colours = {}
        for body, link in hidden:
            for d in p.getVisualShapeData(body, physicsClientId=c):
                if d[1] == link:
                    colours[(body, link)] = tuple(d[7])
            rgba = colours.get((body, link), (0.0, 0.0, 0.0, 1.0))
            p.changeVisualShape(body, link, rgbaColor=[*rgba[:3], 0.0], physicsClientId=c)
        try:
            return self.render(view.spec)
        finally:
            for (body, link), rgba in colours.items():
                p.changeVisualShape(body, link, rgbaColor=list(rgba), physicsClientId=c)

    def _arm_in_view(self, spec: CameraSpec) -> bool:
        """Conservative frustum test of the arm links' axis-aligned bounding boxes."""
        T = spec.T_world_camera
        K = spec.K
        signs = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float)
        for link in self._arm_colours:
            lo, hi = (np.asarray(v) for v in p.getAABB(self.robot_id, link, self.client))
            corners = lo + signs * (hi - lo)
            cam = (corners - T[:3, 3]) @ T[:3, :3]
            x, y, z = cam[:, 0], cam[:, 1], cam[:, 2]
            fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
            # The frustum as half-spaces through the eye (u, v within the image, one pixel of
            # margin) plus the near and far planes; a box outside any one of them is unseen.
            inside = (
                fx * x + (cx + 1.0) * z,
                (spec.width - cx) * z - fx * x,
                fy * y + (cy + 1.0) * z,
                (spec.height - cy) * z - fy * y,
                z - spec.near,
                spec.far - z,
            )
            if any(np.all(h < 0.0) for h in inside):
                continue
            return True
        return False

    def close(self) -> None:
        if self.client is not None and p.isConnected(self.client):
            p.disconnect(self.client)
        self.client = None
        if self._urdf_dir is not None:
            self._urdf_dir.cleanup()
            self._urdf_dir = None

    def __enter__(self) -> CellWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def render_arrival_views(
    world: CellWorld,
    config: CellConfig,
    mark: int,
    into: dict[str, list[Frame]] | None = None,
) -> dict[str, Frame]:
    """The arrival views' frames at mark ``mark`` of camera 1's series (0 .. frames - 1).

    Camera 1 itself is rendered by the caller; every ``[arrival_views.NAME]`` camera takes the
    last ``frames`` marks of the series (where the part is in its field of view).

    Args:
        world: The cell's world, the part at this mark.
        config: The layout (its ``arrival_views``).
        mark: Index of the mark in camera 1's series.
        into: When given, each frame is also appended to ``into[name]`` (the series per view).

    Returns:
        ``{view name: frame}`` in the layout's order, for the views that take this mark.
    """
    n = config.camera1_frames
    frames = {
        v.spec.name: world.render_view(v) for v in config.arrival_views if mark >= n - v.frames
    }
    if into is not None:
        for name, frame in frames.items():
            into.setdefault(name, []).append(frame)
    return frames
