"""A minimal scene for looking at parts: the table, the place pedestal and camera 2.

Where it sits: the generator renders each part's ``target.png`` here (the one prior image the cell
gets), the contact sheet renders every face here, and the tests render faces here to check the
target is unique. It is a self-contained PyBullet DIRECT world, never the running cell.

Scene colours: the table is dark grey and the pedestal mid grey (:data:`TABLE_RGBA`,
:data:`PEDESTAL_RGBA`); the cell world should use the same so that ``target.png`` matches what
camera 2 sees. Part textures avoid neutral greys for that reason.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from cell._pybullet import p
from cell.camera import Lighting, render
from cell.layout import CellConfig, load_cell_config
from cell.parts.meta import PartMeta
from cell.parts.pose import orientation_with_face_up
from cell.parts.spawn import load_part_urdf
from perception.frames import RGBDFrame

__all__ = ["PEDESTAL_RGBA", "PartStage", "TABLE_RGBA"]

TABLE_RGBA = (0.30, 0.30, 0.32, 1.0)
PEDESTAL_RGBA = (0.55, 0.55, 0.57, 1.0)


class PartStage:
    """Table + place pedestal + camera 2 in its own PyBullet DIRECT client.

    Args:
        config: The cell layout (default ``urdf/cell.toml``): pedestal and camera 2 come from it.
    """

    def __init__(self, config: CellConfig | None = None) -> None:
        self.config = config if config is not None else load_cell_config()
        self.client = p.connect(p.DIRECT)
        table = self.config.table
        self._box(table.center_xyz, table.size_xyz, TABLE_RGBA)
        place = self.config.place
        size = place.pedestal_size_xyz
        self._box((place.xy[0], place.xy[1], size[2] / 2.0), size, PEDESTAL_RGBA)
        self._bodies: dict[str, int] = {}

    def _box(self, center, size, rgba) -> int:
        half = [s / 2.0 for s in size]
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=self.client)
        vis = p.createVisualShape(
            p.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=self.client
        )
        return p.createMultiBody(0.0, col, vis, list(center), physicsClientId=self.client)

    def close(self) -> None:
        if self.client is not None and p.isConnected(self.client):
            p.disconnect(self.client)
        self.client = None

    def __enter__(self) -> PartStage:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def support_z(self) -> float:
        """Height of the pedestal top [m]."""
        return self.config.place.top_z

    def pose_face_up(self, meta: PartMeta, face: int, yaw_rad: float = 0.0):
        """Resting pose on the pedestal with ``face`` up: (position_xyz, orientation_xyzw)."""
        x, y = self.config.place.xy
        z = self.support_z + meta.faces[face].depth_m
        return (x, y, z), orientation_with_face_up(meta, face, yaw_rad)

    def show(self, meta: PartMeta, face: int, yaw_rad: float = 0.0) -> int:
        """Put the part on the pedestal with ``face`` up (kinematically, no physics step); any
        other part is removed first."""
        for part_id in [k for k in self._bodies if k != meta.part_id]:
            p.removeBody(self._bodies.pop(part_id), physicsClientId=self.client)
        position, orientation = self.pose_face_up(meta, face, yaw_rad)
        body = self._bodies.get(meta.part_id)
        if body is None:
            body = load_part_urdf(self.client, meta.urdf_path, position, orientation)
            self._bodies[meta.part_id] = body
        p.resetBasePositionAndOrientation(
            body, position, list(orientation), physicsClientId=self.client
        )
        return body

    def render_face(self, meta: PartMeta, face: int, yaw_rad: float = 0.0) -> RGBDFrame:
        """Camera 2, controlled light, with ``face`` up on the pedestal."""
        self.show(meta, face, yaw_rad)
        return render(self.client, self.config.camera2, Lighting("controlled"))

    def top_face_mask(self, meta: PartMeta, face: int, frame: RGBDFrame) -> NDArray[np.bool_]:
        """Pixels of ``frame`` that lie on the up face (scene ground truth: depth within 2 mm of
        the face's height). Test and contact-sheet use only."""
        top_z = self.support_z + meta.faces[face].depth_m + meta.faces[face].distance_m
        points_z = _pixel_heights(frame)
        return np.abs(points_z - top_z) < 0.002


def _pixel_heights(frame: RGBDFrame) -> NDArray[np.float64]:
    """World z of every pixel's back-projected depth [m]."""
    h, w = frame.depth_m.shape
    K, T = frame.K, frame.T_world_camera
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    z = frame.depth_m.astype(np.float64)
    rays = np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z], axis=-1)
    return (rays @ T[:3, :3].T + T[:3, 3])[..., 2]
