"""Cameras of the cell: specs, lighting modes and rendering of RGB-D frames with PyBullet.

This is where simulated images are born. The rest of the system sees only what a real camera
gives: an RGB image, a metric depth map, the intrinsics ``K`` and the camera pose
``T_world_camera``. No segmentation mask leaves this module: perception segments for itself.

Camera frame convention (OpenCV): x right, y down, z forward along the optical axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cell._pybullet import p
from perception.frames import RGBDFrame, pixel_to_world

__all__ = ["CameraSpec", "Frame", "Lighting", "LIGHTING_MODES", "pixel_to_world", "render"]

LIGHTING_MODES = ("controlled", "uncontrolled")


@dataclass(frozen=True)
class CameraSpec:
    """A pinhole camera looking from ``eye_xyz`` at ``target_xyz``.

    Attributes:
        name: Readable name ("camera1").
        eye_xyz: Optical centre in the world frame [m].
        target_xyz: A point on the optical axis [m].
        up_xyz: World direction that appears as image up.
        fov_deg: Vertical field of view [deg].
        width: Image width [px].
        height: Image height [px].
        near: Near clip plane [m].
        far: Far clip plane [m].
    """

    name: str
    eye_xyz: tuple[float, float, float]
    target_xyz: tuple[float, float, float]
    up_xyz: tuple[float, float, float]
    fov_deg: float
    width: int
    height: int
    near: float
    far: float

    @property
    def K(self) -> np.ndarray:
        """Intrinsics matrix [px]; pixel (u, v) has its centre at (u, v) in index coordinates."""
        f = 0.5 * self.height / math.tan(math.radians(self.fov_deg) / 2.0)
        return np.array(
            [[f, 0.0, self.width / 2.0 - 0.5], [0.0, f, self.height / 2.0 - 0.5], [0.0, 0.0, 1.0]]
        )

    @property
    def T_world_camera(self) -> np.ndarray:
        """Camera pose in the world, OpenCV axes (x right, y down, z forward)."""
        eye = np.asarray(self.eye_xyz, float)
        forward = np.asarray(self.target_xyz, float) - eye
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, np.asarray(self.up_xyz, float))
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = right, down, forward, eye
        return T


@dataclass(frozen=True)
class Lighting:
    """How a frame is lit.

    Attributes:
        mode: "controlled" (fixed on-axis light, no noise) or "uncontrolled" (random light
            direction and intensity per frame, plus sensor noise).
        rgb_noise_std: Gaussian RGB noise, uncontrolled only [8-bit levels].
        depth_noise_std: Gaussian depth noise, uncontrolled only [m].
        min_elevation_deg: Lowest random light elevation above the horizon [deg].
        diffuse_range: Range of the random diffuse coefficient.
    """

    mode: str = "controlled"
    rgb_noise_std: float = 4.0
    depth_noise_std: float = 0.001
    min_elevation_deg: float = 35.0
    diffuse_range: tuple[float, float] = (0.5, 0.9)


Frame = RGBDFrame  # what the cell's cameras deliver is perception's input type


def render(
    client: int,
    spec: CameraSpec,
    lighting: Lighting,
    rng: np.random.Generator | None = None,
) -> Frame:
    """Render one RGB-D frame with PyBullet's TinyRenderer (about 30-60 ms a frame).

    Args:
        client: PyBullet physics client id.
        spec: The camera.
        lighting: The lighting mode; "uncontrolled" needs ``rng``.
        rng: Random generator for the light and the sensor noise.
    """
    view = p.computeViewMatrix(spec.eye_xyz, spec.target_xyz, spec.up_xyz)
    proj = p.computeProjectionMatrixFOV(spec.fov_deg, spec.width / spec.height, spec.near, spec.far)
    if lighting.mode == "uncontrolled":
        if rng is None:
            raise ValueError("uncontrolled lighting needs a random generator (rng)")
        azimuth = rng.uniform(0.0, 2.0 * math.pi)
        elevation = math.radians(rng.uniform(lighting.min_elevation_deg, 90.0))
        light_dir = [
            math.cos(elevation) * math.cos(azimuth),
            math.cos(elevation) * math.sin(azimuth),
            math.sin(elevation),
        ]
        diffuse = float(rng.uniform(*lighting.diffuse_range))
        ambient = float(rng.uniform(0.4, 0.7))
    else:
        # On-axis: the light sits at the camera.
        eye = np.asarray(spec.eye_xyz) - np.asarray(spec.target_xyz)
        light_dir = list(eye / np.linalg.norm(eye))
        diffuse, ambient = 0.6, 0.6
    _, _, rgba, depth_buffer, _ = p.getCameraImage(
        spec.width,
        spec.height,
        viewMatrix=view,
        projectionMatrix=proj,
        renderer=p.ER_TINY_RENDERER,
        lightDirection=light_dir,
        lightAmbientCoeff=ambient,
        lightDiffuseCoeff=diffuse,
        lightSpecularCoeff=0.05,
        shadow=0,
        flags=p.ER_NO_SEGMENTATION_MASK,
        physicsClientId=client,
    )
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(spec.height, spec.width, 4)[:, :, :3]
    zbuf = np.asarray(depth_buffer, dtype=np.float64).reshape(spec.height, spec.width)
    # OpenGL depth buffer -> metric depth along the optical axis.
    depth = spec.far * spec.near / (spec.far - (spec.far - spec.near) * zbuf)
    if lighting.mode == "uncontrolled":
        noisy = rgb.astype(np.float64) + rng.normal(0.0, lighting.rgb_noise_std, rgb.shape)
        rgb = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
        depth = depth + rng.normal(0.0, lighting.depth_noise_std, depth.shape)
    return Frame(rgb.copy(), depth.astype(np.float32), spec.K, spec.T_world_camera)
