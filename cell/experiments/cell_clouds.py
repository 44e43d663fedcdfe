"""The ``cell:parts`` dataset: point clouds of the 20 workpieces seen by the cell's camera 1.

Where it sits: ``cell experiment offline|open-ended --dataset cell:parts`` -> here, instead of
a folder of PCD files. Each view is one real render of camera 1 (``cell.camera.render``, with the
cell's lighting mode) of one part resting on the belt at the input station; the object is
segmented from the belt and table by depth alone: every pixel is back-projected to the world
(the same maths as :func:`perception.frames.pixel_to_world`, over the whole image at once), and
the points higher than the belt top (known from the layout, plus a margin over the depth noise)
are the object. The cloud carries world coordinates [m] and the pixels' colours.

Views differ by the part's resting face (one of its stable faces, drawn at random), its yaw
(uniform) and a small offset on the belt, all drawn from a seeded generator. The simulator pose
only places the part; the cloud comes from the image. Categories are the part ids. This is a
rendering bench, not the cell: each part is placed at rest with ``spawn_part`` and removed after
its render; no physics steps run.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

__all__ = ["PartClouds", "frame_to_cloud", "render_part_clouds"]

HEIGHT_MARGIN = 0.004  # [m] above the belt top: 4 sigma of the uncontrolled depth noise
OFFSET = 0.01  # [m] largest random offset of the part from the input station, per axis


class PartClouds(NamedTuple):
    """Rendered views of the workpieces.

    Attributes:
        categories: Part ids; ``y`` indexes into them.
        clouds: One PointCloud per view.
        y: ``(N,)`` category index of each view.
        names: ``"<part id>_<view>"`` per view.
    """

    categories: tuple[str, ...]
    clouds: list
    y: np.ndarray
    names: tuple[str, ...]


def frame_to_cloud(frame, min_z: float, max_depth: float | None = None):
    """The points of an RGB-D frame higher than ``min_z`` in the world, as a PointCloud.

    Args:
        frame: A :class:`perception.frames.RGBDFrame`.
        min_z: World height below which points are background (belt, table) [m].
        max_depth: Depths at or beyond this are empty pixels (the far plane) [m].
    """
    from perception.pointcloud import PointCloud

    depth = frame.depth_m.astype(np.float64)
    H, W = depth.shape
    v, u = np.mgrid[0:H, 0:W]
    K = frame.K
    xyz_camera = np.stack(
        [(u - K[0, 2]) * depth / K[0, 0], (v - K[1, 2]) * depth / K[1, 1], depth], axis=-1
    ).reshape(-1, 3)
    T = frame.T_world_camera
    xyz_world = xyz_camera @ T[:3, :3].T + T[:3, 3]
    keep = xyz_world[:, 2] > min_z
    if max_depth is not None:
        keep &= depth.reshape(-1) < max_depth
    return PointCloud(xyz_world[keep], frame.rgb.reshape(-1, 3)[keep].copy())


def render_part_clouds(
    *,
    views_per_part: int = 60,
    parts: int | None = None,
    seed: int = 0,
    min_points: int = 30,
) -> PartClouds:
    """Render ``views_per_part`` camera-1 views of each of the first ``parts`` workpieces.

    Raises:
        DatasetError: a view has fewer than ``min_points`` object points (the part is not in
            the camera's view, or the part library is missing).
    """
    from cell._pybullet import p
    from cell.camera import render
    from cell.layout import load_cell_config
    from cell.parts import PART_IDS, load_part_meta, orientation_with_face_down, spawn_part
    from learning.exceptions import DatasetError

    config = load_cell_config()
    camera = config.camera1
    belt = config.conveyor
    ids = list(PART_IDS)[:parts]
    rng = np.random.default_rng(seed)
    client = p.connect(p.DIRECT)
    try:
        _add_box(p, client, config.table.center_xyz, config.table.size_xyz, (0.55, 0.55, 0.5))
        (x0, y0), (x1, y1) = belt.start_xy, belt.end_xy
        length = math.hypot(x1 - x0, y1 - y0)
        _add_box(
            p,
            client,
            ((x0 + x1) / 2, (y0 + y1) / 2, belt.top_z / 2),
            (length, belt.width, belt.top_z),
            (0.15, 0.15, 0.17),
            yaw=math.atan2(y1 - y0, x1 - x0),
        )
        station = np.asarray(config.input_xy, float)
        clouds, y, names = [], [], []
        for index, part_id in enumerate(ids):
            meta = load_part_meta(part_id)
            for view in range(views_per_part):
                face = int(rng.choice(meta.stable_faces))
                yaw = float(rng.uniform(0.0, 2.0 * math.pi))
                x, y_ = station + rng.uniform(-OFFSET, OFFSET, 2)
                body = spawn_part(
                    client,
                    meta,
                    (x, y_, belt.top_z + meta.faces[face].distance_m),
                    orientation_with_face_down(meta, face, yaw),
                )
                frame = render(client, camera, config.lighting, rng)
                p.removeBody(body, physicsClientId=client)
                cloud = frame_to_cloud(
                    frame, belt.top_z + HEIGHT_MARGIN, max_depth=0.999 * camera.far
                )
                if len(cloud.xyz) < min_points:
                    raise DatasetError(
                        f"view {view} of {part_id} has {len(cloud.xyz)} object points "
                        f"(fewer than {min_points}); is the part in camera 1's view?",
                        meta.urdf_path,
                    )
                clouds.append(cloud)
                y.append(index)
                names.append(f"{part_id}_{view}")
    finally:
        p.disconnect(client)
    return PartClouds(tuple(ids), clouds, np.asarray(y, int), tuple(names))


def _add_box(p, client, center, size, rgb, yaw: float = 0.0) -> int:
    half = [s / 2 for s in size]
    visual = p.createVisualShape(
        p.GEOM_BOX, halfExtents=half, rgbaColor=[*rgb, 1.0], physicsClientId=client
    )
    collision = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client)
    return p.createMultiBody(
        baseMass=0.0,
        baseCollisionShapeIndex=collision,
        baseVisualShapeIndex=visual,
        basePosition=list(center),
        baseOrientation=p.getQuaternionFromEuler([0.0, 0.0, yaw]),
        physicsClientId=client,
    )
