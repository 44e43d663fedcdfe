"""Part pose estimate from one overhead RGB-D frame: where the part is and how it is turned.

Data flow: camera 1 (or camera 2 after a placement) gives an :class:`~perception.frames.RGBDFrame`;
this module turns it, with a depth image of the empty scene, into a :class:`PartEstimate` (a box
pose and size in the world frame) that the reorientation planner (:mod:`kinematics.reorient`)
grasps from. It sees only the image, the intrinsics and the camera pose, never the simulator.

Method:

1. **Segment.** A pixel belongs to the part where the scene is closer to the camera than the empty
   scene by more than ``min_height`` (or a caller-given mask, e.g. from MOG2 background
   subtraction). The largest connected component is the part.
2. **Back-project** every part pixel to a world point with its depth, and every such pixel of the
   empty scene to the support surface under it.
3. **Top face.** The top-face pixels are those within ``top_band`` below a high percentile of the
   part's world z (side faces seen obliquely drop out); ``top_z`` is their median height.
4. **In-plane pose.** ``cv2.minAreaRect`` of the top-face world points (x, y) in millimetres gives
   the centre, the side lengths and the angle. Point samples under-cover the face by one pixel
   footprint, which is added back.
5. **Box.** ``x`` is the longer in-plane side, yaw is folded to ``(-pi/2, pi/2]``, ``z`` is up and
   the height is ``top_z`` minus the support height (the median empty-scene z under the part).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import cv2
import numpy as np

from perception.exceptions import InvalidInputError, PerceptionError
from perception.frames import RGBDFrame

__all__ = ["NoPartFoundError", "PartEstimate", "estimate_part_pose"]


class NoPartFoundError(PerceptionError):
    """No part-sized region stands out of the empty scene in the depth image."""


class PartEstimate(NamedTuple):
    """A part's estimated pose as an upright box.

    Attributes:
        T_world_part: (4, 4) pose of the box centre: z up, x along the longer in-plane side of the
            top face, yaw in ``(-pi/2, pi/2]``.
        extents_xyz: (3,) box size along the part frame's x, y, z axes [m].
        top_z: World height of the top face [m].
        pixel_centroid: ``(u, v)`` centroid of the part's pixels in the image [px].
        clipped: The part's region touches the image border, so part of it may be out of view
            and the box is then too small (an arrival frame, not the genuine one).
    """

    T_world_part: np.ndarray
    extents_xyz: np.ndarray
    top_z: float
    pixel_centroid: tuple[float, float]
    clipped: bool = False

    @property
    def support_z(self) -> float:
        """World height of the surface the part rests on [m]."""
        return float(self.top_z - self.extents_xyz[2])

    @property
    def yaw(self) -> float:
        """In-plane angle of the part's x axis about world z [rad]."""
        return math.atan2(self.T_world_part[1, 0], self.T_world_part[0, 0])


def _check_frame(frame: RGBDFrame, empty_depth_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    depth = np.asarray(frame.depth_m, dtype=np.float64)
    if depth.ndim != 2:
        raise InvalidInputError(f"depth_m must be a 2-D (H, W) array, got shape {depth.shape}")
    empty = np.asarray(empty_depth_m, dtype=np.float64)
    if empty.shape != depth.shape:
        raise InvalidInputError(
            f"empty_depth_m has shape {empty.shape} but the frame's depth has shape {depth.shape}"
        )
    K = np.asarray(frame.K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InvalidInputError(f"K must be a finite 3x3 intrinsics matrix, got {K.tolist()}")
    T = np.asarray(frame.T_world_camera, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InvalidInputError("T_world_camera must be a finite 4x4 transform")
    return depth, empty


def _back_project(
    u: np.ndarray, v: np.ndarray, z: np.ndarray, K: np.ndarray, T_world_camera: np.ndarray
) -> np.ndarray:
    """World points (N, 3) of pixels (u, v) at depth z along the optical axis."""
    xyz_camera = np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z], axis=1)
    return xyz_camera @ T_world_camera[:3, :3].T + T_world_camera[:3, 3]


def estimate_part_pose(
    frame: RGBDFrame,
    empty_depth_m: np.ndarray,
    *,
    mask: np.ndarray | None = None,
    min_height: float = 0.004,  # [m]
    top_band: float = 0.004,  # [m]
    min_pixels: int = 20,
) -> PartEstimate:
    """Estimate the pose and size of the one part in an overhead RGB-D frame.

    Args:
        frame: The frame; its depth must be metric depth along the optical axis.
        empty_depth_m: Depth image of the same camera over the empty scene (same shape).
        mask: Optional (H, W) bool foreground mask (e.g. MOG2); default: depth difference.
        min_height: How much closer than the empty scene a pixel must be to count as part [m].
        top_band: Thickness of the top-face band below ``top_z`` [m].
        min_pixels: Fewest pixels a part may cover.

    Returns:
        The :class:`PartEstimate`.

    Raises:
        InvalidInputError: Wrong shapes, bad intrinsics or pose, bad arguments, or no finite
            positive depth anywhere (isolated NaN pixels are holes and are skipped).
        NoPartFoundError: Nothing part-sized stands out of the empty scene.
    """
    if not (min_height > 0 and top_band > 0 and min_pixels >= 3):
        raise InvalidInputError(
            f"need min_height > 0, top_band > 0, min_pixels >= 3; got {min_height}, "
            f"{top_band}, {min_pixels}"
        )
    depth, empty = _check_frame(frame, empty_depth_m)
    valid = np.isfinite(depth) & np.isfinite(empty) & (depth > 0) & (empty > 0)
    if not valid.any():
        raise InvalidInputError("depth_m (or empty_depth_m) has no finite positive pixel")
    if mask is None:
        foreground = valid & (empty - depth > min_height)
    else:
        foreground = np.asarray(mask, dtype=bool)
        if foreground.shape != depth.shape:
            raise InvalidInputError(
                f"mask has shape {foreground.shape}, the depth image {depth.shape}"
            )
        foreground = foreground & valid
    count, labels, stats, _ = cv2.connectedComponentsWithStats(
        foreground.astype(np.uint8), connectivity=8
    )
    if count < 2:
        raise NoPartFoundError(f"no pixel stands more than {min_height} m out of the empty scene")
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    if stats[best, cv2.CC_STAT_AREA] < min_pixels:
        raise NoPartFoundError(
            f"the largest foreground region has {stats[best, cv2.CC_STAT_AREA]} pixels, "
            f"fewer than min_pixels={min_pixels}"
        )
    x0, y0, w_px, h_px = (int(stats[best, k]) for k in range(4))
    clipped = x0 == 0 or y0 == 0 or x0 + w_px == depth.shape[1] or y0 + h_px == depth.shape[0]
    v, u = np.nonzero(labels == best)
    K = np.asarray(frame.K, dtype=np.float64)
    T_world_camera = np.asarray(frame.T_world_camera, dtype=np.float64)
    uf, vf = u.astype(np.float64), v.astype(np.float64)
    points = _back_project(uf, vf, depth[v, u], K, T_world_camera)
    support = _back_project(uf, vf, empty[v, u], K, T_world_camera)
    support_z = float(np.median(support[:, 2]))
    # The top face: the pixels within top_band below a high percentile (not the max: single
    # noisy pixels must not set it). Its height is their median, which depth noise does not
    # bias (the percentile itself sits about 1.6 noise sigmas above the face).
    high = float(np.percentile(points[:, 2], 95))
    top = points[points[:, 2] > high - top_band]
    top_z = float(np.median(top[:, 2]))
    if len(top) < 3:
        raise NoPartFoundError("the part's top face covers fewer than 3 pixels")
    (cx_mm, cy_mm), (w_mm, h_mm), angle_deg = cv2.minAreaRect(
        (top[:, :2] * 1000.0).astype(np.float32)
    )
    # One pixel's footprint on the top face: the samples sit at pixel centres, so the rectangle
    # through them is one footprint short of the face.
    footprint = float(np.median(depth[v, u])) / math.sqrt(K[0, 0] * K[1, 1])
    w, h = w_mm / 1000.0 + footprint, h_mm / 1000.0 + footprint
    yaw = math.radians(angle_deg)
    if h > w:
        w, h = h, w
        yaw += math.pi / 2.0
    # Fold to (-pi/2, pi/2]: a box is symmetric under a half turn about z.
    yaw = math.atan2(math.sin(yaw), math.cos(yaw))
    if yaw <= -math.pi / 2.0:
        yaw += math.pi
    elif yaw > math.pi / 2.0:
        yaw -= math.pi
    height = top_z - support_z
    if height <= 0:
        raise NoPartFoundError(f"the region's top ({top_z:.4f} m) is not above its support")
    c, s = math.cos(yaw), math.sin(yaw)
    T_world_part = np.eye(4)
    T_world_part[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    T_world_part[:3, 3] = [cx_mm / 1000.0, cy_mm / 1000.0, 0.5 * (top_z + support_z)]
    return PartEstimate(
        T_world_part=T_world_part,
        extents_xyz=np.array([w, h, height]),
        top_z=top_z,
        pixel_centroid=(float(uf.mean()), float(vf.mean())),
        clipped=clipped,
    )
