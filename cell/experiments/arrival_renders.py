"""Camera 1's arrival series, rendered for analysis: candidate views and the features compared.

Where it sits: :mod:`cell.experiments.identifiability` asks this module for every arrival
state's images. The part is *set* at each belt mark of camera 1's series in the cell's own world
(:class:`cell.world.CellWorld`, controlled light): an analysis of what the cameras can see, not a
run of the cell. Each image becomes per-pixel features (box-filtered colour in 8-bit levels and
height above the empty scene in levels) and a foreground mask.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import replace

import cv2
import numpy as np

from cell.camera import CameraSpec
from cell.layout import ArrivalView, CellConfig

__all__ = [
    "BLUR_PX",
    "CANDIDATE_LAYOUTS",
    "DEPTH_LEVELS_PER_MM",
    "FOREGROUND_M",
    "ArrivalRenderer",
    "candidate_views",
    "configured_views",
]

DEPTH_LEVELS_PER_MM = 4.0  # depth difference weight against colour [levels / mm]
FOREGROUND_M = 0.004  # [m] nearer than the empty scene by this: the part's pixels
BLUR_PX = 5  # box filter of colour and depth: a sub-pixel shift of an edge stays small


# ---------------------------------------------------------------------- candidate layouts


def _oblique(config: CellConfig, name: str, azimuth_deg: float, elevation_deg=35.0, r=0.26):
    x, y = config.input_xy
    z = config.conveyor.top_z + 0.02  # [m] about a part's mid-height
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    eye = (
        x + r * math.cos(el) * math.cos(az),
        y + r * math.cos(el) * math.sin(az),
        z + r * math.sin(el),
    )
    c1 = config.camera1
    spec = replace(c1, name=name, eye_xyz=eye, target_xyz=(x, y, z), up_xyz=(0.0, 0.0, 1.0))
    return ArrivalView(spec, min(3, config.camera1_frames), False)


def candidate_views(config: CellConfig) -> dict[str, ArrivalView]:
    """The pool of views the candidate layouts are built from.

    ``top`` is camera 1 as configured (straight down, the whole series). Oblique views look at
    the input station from 50 degrees elevation, 32 cm away, and take the last three marks;
    azimuths are measured from world +x (upstream). ``below`` looks up through a window in the
    belt at the input station, at the last mark (the part at rest on the window).
    """
    x, y = config.input_xy
    top_z = config.conveyor.top_z
    c1 = config.camera1
    below = replace(
        c1, name="below", eye_xyz=(x, y, top_z - 0.28), target_xyz=(x, y, top_z),
        up_xyz=(1.0, 0.0, 0.0),
    )  # fmt: skip
    views = {"top": ArrivalView(c1, config.camera1_frames, False)}
    for az in (-90, 90, 30, 150, 0, 180):
        views[f"oblique{az:+d}"] = _oblique(config, f"oblique{az:+d}", az)
    views["below"] = ArrivalView(below, 1, True)
    return views


CANDIDATE_LAYOUTS: dict[str, tuple[str, ...]] = {
    "top": ("top",),
    "top+oblique": ("top", "oblique-90"),
    "top+both sides": ("top", "oblique-90", "oblique+90"),
    "top+3 oblique 120deg": ("top", "oblique-90", "oblique+30", "oblique+150"),
    "top+below": ("top", "below"),
    "top+both sides+below": ("top", "oblique-90", "oblique+90", "below"),
    "top+3 oblique 120deg+below": ("top", "oblique-90", "oblique+30", "oblique+150", "below"),
    "top+4 oblique 90deg": ("top", "oblique-90", "oblique+90", "oblique+0", "oblique+180"),
    "top+4 oblique 90deg+below": (
        "top", "oblique-90", "oblique+90", "oblique+0", "oblique+180", "below",
    ),
}  # fmt: skip


def configured_views(config: CellConfig) -> dict[str, ArrivalView]:
    """Camera 1 plus the layout's ``[arrival_views]``: what the configured cell sees."""
    views = {"camera1": ArrivalView(config.camera1, config.camera1_frames, False)}
    for v in config.arrival_views:
        views[v.spec.name] = v
    return views


# ---------------------------------------------------------------------- rendering


def _scaled(spec: CameraSpec, scale: float) -> CameraSpec:
    return replace(
        spec, width=max(16, int(round(spec.width * scale))),
        height=max(16, int(round(spec.height * scale))),
    )  # fmt: skip


class ArrivalRenderer:
    """The cell's world with one part set at the belt marks; renders every view's marks."""

    def __init__(self, config: CellConfig, views: dict[str, ArrivalView], scale: float) -> None:
        from cell.tool import SuctionSpec
        from cell.world import CellWorld
        from kinematics.arm_config import load_arm_config
        from kinematics.rotations import make_T, rpy_to_matrix

        self.config = config.with_lighting("controlled")
        arm = load_arm_config(config.resolve_arm_config())
        arm = arm.with_base_pose(make_T(rpy_to_matrix(config.arm.base_rpy), config.arm.base_xyz))
        s = config.suction
        cup = (s.length, s.radius, s.attach_distance, s.attach_angle_deg, s.max_force)
        suction = SuctionSpec(*cup)
        self.world = CellWorld(
            self.config, arm, suction=suction if config.arm.tool == "suction" else None
        )
        self.views = {name: replace(v, spec=_scaled(v.spec, scale)) for name, v in views.items()}
        n = config.camera1_frames
        spacing = config.cycle.arrival_spacing
        axis = self.world.belt_axis[:2]
        station = np.asarray(config.input_xy, float)
        self.marks_xy = [station - axis * spacing * (n - 1 - k) for k in range(n)]
        # Every (view, mark) image, in a fixed order.
        self.images = [(name, k) for name, v in self.views.items() for k in range(n - v.frames, n)]
        self.empty = {key: self._render(key) for key in self.images}
        self._body: dict[str, int] = {}

    def _render(self, key) -> tuple[np.ndarray, np.ndarray]:
        frame = self.world.render_view(self.views[key[0]])
        return frame.rgb, frame.depth_m

    def _place(self, meta, face: int, yaw: float, k: int) -> None:
        from cell._pybullet import p
        from cell.parts import orientation_with_face_down

        body = self._body.get(meta.part_id)
        if body is None:
            for other in list(self._body.values()):
                self.world.remove_part(other)
            self._body.clear()
            body = self._body[meta.part_id] = self.world.spawn_part(
                meta.part_id, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0, 1.0)
            )
        xy = self.marks_xy[k]
        z = self.config.conveyor.top_z + meta.faces[face].distance_m
        quat = orientation_with_face_down(meta, face, yaw)
        p.resetBasePositionAndOrientation(
            body, [float(xy[0]), float(xy[1]), z], quat.tolist(), physicsClientId=self.world.client
        )

    def series(self, meta, face: int, yaw: float, rng=None) -> list[tuple[np.ndarray, ...]]:
        """Per image: (features (H, W, 4) float32, foreground (H, W) bool).

        ``rng`` adds the layout's sensor noise (the noise-floor renders).
        """
        by_mark = defaultdict(list)
        for i, (_, k) in enumerate(self.images):
            by_mark[k].append(i)
        out: list = [None] * len(self.images)
        light = self.config.lighting
        for k in sorted(by_mark):
            self._place(meta, face, yaw, k)
            for i in by_mark[k]:
                key = self.images[i]
                rgb, depth = self._render(key)
                rgb = rgb.astype(np.float32)
                if rng is not None:
                    rgb = rgb + rng.normal(0.0, light.rgb_noise_std, rgb.shape).astype(np.float32)
                    depth = depth + rng.normal(0.0, light.depth_noise_std, depth.shape)
                empty_depth = self.empty[key][1]
                rgb = cv2.blur(rgb, (BLUR_PX, BLUR_PX))
                height = cv2.blur((empty_depth - depth).astype(np.float32), (3, 3))
                fg = height > FOREGROUND_M
                height_mm = height * 1000.0
                features = np.concatenate([rgb, DEPTH_LEVELS_PER_MM * height_mm[..., None]], -1)
                out[i] = (features, fg)
        return out

    def close(self) -> None:
        self.world.close()
