"""Synthetic overhead RGB-D frames of flat painted faces, for fast perception tests (no simulator).

A pinhole camera looks straight down (image up = world +x, as camera 1); a face is a painted
rectangle at ``top_z`` over a belt at ``belt_z``. Every pixel's ray is intersected with the face
plane and the face's paint function decides its colour; depth is exact. ``gain`` scales colours
(a brighter or dimmer light), ``noise`` adds Gaussian sensor noise.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from perception.frames import RGBDFrame

Paint = Callable[[np.ndarray, np.ndarray], np.ndarray]  # (s, t) in [-0.5, 0.5] -> (N, 3) RGB

BELT_RGB = (40, 40, 46)


def camera(height_m: float, size: int = 160, fov_deg: float = 25.0, xy=(0.45, -0.30)):
    f = 0.5 * size / math.tan(math.radians(fov_deg) / 2)
    K = np.array([[f, 0, size / 2 - 0.5], [0, f, size / 2 - 0.5], [0, 0, 1.0]])
    T = np.eye(4)
    # camera x = world -y, camera y = world -x, camera z = world -z
    T[:3, 0], T[:3, 1], T[:3, 2] = (0, -1, 0), (-1, 0, 0), (0, 0, -1)
    T[:3, 3] = (xy[0], xy[1], height_m)
    return K, T


def render_face(
    paint: Paint,
    size_m: tuple[float, float],
    *,
    yaw: float = 0.0,
    centre_xy: tuple[float, float] = (0.45, -0.30),
    top_z: float = 0.055,
    belt_z: float = 0.02,
    camera_height: float = 0.30,
    gain: float = 1.0,
    noise: float = 0.0,
    rng: np.random.Generator | None = None,
    size: int = 160,
) -> RGBDFrame:
    K, T = camera(camera_height, size)
    v, u = np.mgrid[0:size, 0:size].astype(float)
    ray = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    ray_w = ray @ T[:3, :3].T  # z component is -1
    cam = T[:3, 3]
    t_top = cam[2] - top_z  # distance along the optical axis to the face plane
    p = cam[:2] + ray_w[..., :2] * t_top
    c, s = math.cos(yaw), math.sin(yaw)
    d = p - np.asarray(centre_xy)
    local_x = (c * d[..., 0] + s * d[..., 1]) / size_m[0]
    local_y = (-s * d[..., 0] + c * d[..., 1]) / size_m[1]
    inside = (np.abs(local_x) <= 0.5) & (np.abs(local_y) <= 0.5)
    rgb = np.empty((size, size, 3), float)
    rgb[:] = BELT_RGB
    rgb[inside] = paint(local_x[inside], local_y[inside])
    rgb *= gain
    depth = np.where(inside, cam[2] - top_z, cam[2] - belt_z).astype(np.float32)
    if noise > 0:
        rng = rng if rng is not None else np.random.default_rng(0)
        rgb = rgb + rng.normal(0, noise, rgb.shape)
    return RGBDFrame(np.clip(np.rint(rgb), 0, 255).astype(np.uint8), depth, K, T)


def empty_frames(n: int = 4, camera_height: float = 0.30, gains=(0.8, 1.0, 1.2, 1.4), noise=0.0):
    paint = lambda s, t: np.zeros((len(s), 3))  # noqa: E731 - never drawn
    rng = np.random.default_rng(1)
    return [
        render_face(
            paint, (1e-6, 1e-6), centre_xy=(5.0, 5.0), camera_height=camera_height,
            gain=gains[i % len(gains)], noise=noise, rng=rng,
        )
        for i in range(n)
    ]  # fmt: skip


def arrival_series(paint: Paint, size_m, n: int = 6, step_m: float = 0.006, **kwargs):
    """The face moving along -x into the image centre (last frame centred)."""
    x0, y0 = kwargs.pop("centre_xy", (0.45, -0.30))
    gains = kwargs.pop("gains", None)
    rng = kwargs.pop("rng", np.random.default_rng(2))
    frames = []
    for k in range(n):
        offset = (n - 1 - k) * step_m
        gain = gains[k % len(gains)] if gains is not None else kwargs.get("gain", 1.0)
        kw = {**kwargs, "gain": gain}
        frames.append(render_face(paint, size_m, centre_xy=(x0 + offset, y0), rng=rng, **kw))
    return frames


# --- paints ------------------------------------------------------------------------------------


def plain(rgb) -> Paint:
    return lambda s, t: np.tile(np.asarray(rgb, float), (len(s), 1))


def two_tone(a, b, frac: float = 0.5) -> Paint:
    return lambda s, t: np.where(
        (s < frac - 0.5)[:, None], np.asarray(a, float), np.asarray(b, float)
    )


def frame_and_bars(outer, mid, left, right) -> Paint:
    """Fig. 2b-like: an outer ring, a middle bar flanked by two bars (4 colour clusters)."""

    def paint(s, t):
        out = np.tile(np.asarray(outer, float), (len(s), 1))
        inner = (np.abs(s) < 0.3) & (np.abs(t) < 0.3)
        out[inner & (s < -0.1)] = left
        out[inner & (np.abs(s) <= 0.1)] = mid
        out[inner & (s > 0.1)] = right
        return out

    return paint


def quadrants(a, b, c, d) -> Paint:
    def paint(s, t):
        out = np.empty((len(s), 3))
        out[(s < 0) & (t < 0)] = a
        out[(s >= 0) & (t < 0)] = b
        out[(s < 0) & (t >= 0)] = c
        out[(s >= 0) & (t >= 0)] = d
        return out

    return paint


def corner_mark(base, mark, where: int = 0) -> Paint:
    """A square mark in one corner: rotationally asymmetric."""
    sx, sy = [(-1, -1), (1, -1), (1, 1), (-1, 1)][where]

    def paint(s, t):
        out = np.tile(np.asarray(base, float), (len(s), 1))
        out[(s * sx > 0.15) & (t * sy > 0.15)] = mark
        return out

    return paint
