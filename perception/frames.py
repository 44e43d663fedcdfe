"""The image type that perception consumes: one RGB-D frame as a real camera delivers it."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class RGBDFrame(NamedTuple):
    """One RGB-D frame.

    Attributes:
        rgb: (H, W, 3) uint8 image.
        depth_m: (H, W) float32 metric depth along the optical axis [m].
        K: (3, 3) intrinsics [px]; pixel (u, v) has its centre at index coordinates (u, v).
        T_world_camera: (4, 4) camera pose in the world, OpenCV axes (x right, y down,
            z forward).
    """

    rgb: np.ndarray
    depth_m: np.ndarray
    K: np.ndarray
    T_world_camera: np.ndarray


def pixel_to_world(frame: RGBDFrame, u: float, v: float) -> np.ndarray:
    """Back-project pixel (u, v) with its depth to a world point [m]."""
    z = float(frame.depth_m[int(round(v)), int(round(u))])
    K = frame.K
    xyz_camera = np.array([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z])
    return frame.T_world_camera[:3, :3] @ xyz_camera + frame.T_world_camera[:3, 3]
