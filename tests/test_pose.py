"""Tests of perception.pose: part pose from depth, on ray-cast synthetic images and one render."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception.exceptions import InvalidInputError, PerceptionError
from perception.frames import RGBDFrame
from perception.pose import NoPartFoundError, PartEstimate, estimate_part_pose

# Camera 1 of urdf/cell.toml: overhead, image up = world +x.
EYE = np.array([0.45, -0.30, 0.30])
SIZE = 160
FOV_DEG = 25.0


def _camera() -> tuple[np.ndarray, np.ndarray]:
    f = 0.5 * SIZE / math.tan(math.radians(FOV_DEG) / 2.0)
    K = np.array([[f, 0.0, SIZE / 2 - 0.5], [0.0, f, SIZE / 2 - 0.5], [0.0, 0.0, 1.0]])
    forward = np.array([0.0, 0.0, -1.0])
    right = np.cross(forward, [1.0, 0.0, 0.0])
    down = np.cross(forward, right)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = right, down, forward, EYE
    return K, T


def _ray_cast(K, T_world_camera, support_z, box=None):
    """Metric depth of a plane at support_z, with an optional box (center, yaw, size) on it."""
    v, u = np.mgrid[0:SIZE, 0:SIZE].astype(float)
    d_cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    d_world = d_cam @ T_world_camera[:3, :3].T  # ray direction per unit optical depth
    o = T_world_camera[:3, 3]
    t_plane = (support_z - o[2]) / d_world[..., 2]
    depth = t_plane.copy()
    if box is not None:
        center, yaw, size = box
        c, s = math.cos(yaw), math.sin(yaw)
        R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        o_b = R.T @ (o - center)
        d_b = d_world @ R  # R^T d per pixel
        half = np.asarray(size) / 2.0
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-half - o_b) / d_b
            t2 = (half - o_b) / d_b
        t_near = np.max(np.minimum(t1, t2), axis=-1)
        t_far = np.min(np.maximum(t1, t2), axis=-1)
        hit = (t_near <= t_far) & (t_near > 0)
        depth = np.where(hit, np.minimum(t_near, depth), depth)
    return depth.astype(np.float32)


def _frame(depth, K, T):
    return RGBDFrame(np.zeros((SIZE, SIZE, 3), np.uint8), depth, K, T)


def _yaw_error(a, b):
    """In-plane angle difference modulo a half turn (a box's x axis has no sign)."""
    d = (a - b) % math.pi
    return min(d, math.pi - d)


@pytest.mark.parametrize(
    ("center_xy", "yaw", "size", "support_z"),
    [
        ((0.45, -0.30), 0.3, (0.05, 0.03, 0.04), 0.02),
        ((0.47, -0.28), -1.2, (0.04, 0.025, 0.03), 0.02),
        ((0.43, -0.31), 1.5, (0.06, 0.035, 0.02), 0.0),
        ((0.45, -0.30), -0.05, (0.045, 0.02, 0.035), 0.11),
    ],
)
def test_pose_of_a_synthetic_box(center_xy, yaw, size, support_z):
    K, T = _camera()
    center = np.array([*center_xy, support_z + size[2] / 2])
    empty = _ray_cast(K, T, support_z)
    depth = _ray_cast(K, T, support_z, (center, yaw, size))
    est = estimate_part_pose(_frame(depth, K, T), empty)
    assert isinstance(est, PartEstimate)
    np.testing.assert_allclose(est.T_world_part[:3, 3], center, atol=0.002)
    np.testing.assert_allclose(est.extents_xyz, size, atol=0.002)
    assert est.top_z == pytest.approx(support_z + size[2], abs=0.001)
    assert est.support_z == pytest.approx(support_z, abs=0.001)
    assert _yaw_error(est.yaw, yaw) < math.radians(2.0)
    assert -math.pi / 2 < est.yaw <= math.pi / 2
    R = est.T_world_part[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
    np.testing.assert_allclose(R[:, 2], [0, 0, 1], atol=1e-12)
    assert est.extents_xyz[0] >= est.extents_xyz[1]
    u, v = est.pixel_centroid
    assert 0 <= u < SIZE and 0 <= v < SIZE
    assert not est.clipped


def test_a_part_cut_by_the_image_border_is_flagged():
    K, T = _camera()
    empty = _ray_cast(K, T, 0.02)
    # 0.45 + 0.07 m along x puts the box across the top image border (field of view ~ +-5.3 cm).
    depth = _ray_cast(K, T, 0.02, (np.array([0.50, -0.30, 0.04]), 0.0, (0.04, 0.03, 0.04)))
    est = estimate_part_pose(_frame(depth, K, T), empty)
    assert est.clipped
    assert est.extents_xyz[0] < 0.04  # the visible part is smaller than the box


def test_image_up_is_world_x():
    """A part displaced along world +x appears above the image centre (smaller v)."""
    K, T = _camera()
    empty = _ray_cast(K, T, 0.02)
    depth = _ray_cast(K, T, 0.02, (np.array([0.49, -0.30, 0.04]), 0.0, (0.03, 0.03, 0.04)))
    est = estimate_part_pose(_frame(depth, K, T), empty)
    assert est.pixel_centroid[1] < SIZE / 2 - 10
    assert abs(est.pixel_centroid[0] - (SIZE / 2 - 0.5)) < 2


def test_noise_and_holes_are_tolerated():
    K, T = _camera()
    rng = np.random.default_rng(0)
    empty = _ray_cast(K, T, 0.02)
    depth = _ray_cast(K, T, 0.02, (np.array([0.45, -0.30, 0.04]), 0.7, (0.05, 0.03, 0.04)))
    depth = depth + rng.normal(0, 0.001, depth.shape).astype(np.float32)
    depth[rng.random(depth.shape) < 0.01] = np.nan
    est = estimate_part_pose(_frame(depth, K, T), empty)
    np.testing.assert_allclose(est.extents_xyz, (0.05, 0.03, 0.04), atol=0.004)
    assert _yaw_error(est.yaw, 0.7) < math.radians(4.0)
    # The top height is not biased by the noise (a high percentile would be, by ~1.6 sigma).
    assert est.top_z == pytest.approx(0.06, abs=0.0005)


def test_caller_mask_is_used():
    K, T = _camera()
    empty = _ray_cast(K, T, 0.02)
    depth = _ray_cast(K, T, 0.02, (np.array([0.45, -0.30, 0.04]), 0.0, (0.04, 0.03, 0.04)))
    mask = np.zeros(depth.shape, bool)
    with pytest.raises(NoPartFoundError):
        estimate_part_pose(_frame(depth, K, T), empty, mask=mask)
    with pytest.raises(InvalidInputError, match="mask has shape"):
        estimate_part_pose(_frame(depth, K, T), empty, mask=mask[:10])


def test_empty_scene_raises_no_part_found():
    K, T = _camera()
    empty = _ray_cast(K, T, 0.02)
    with pytest.raises(NoPartFoundError):
        estimate_part_pose(_frame(empty.copy(), K, T), empty)
    assert issubclass(NoPartFoundError, PerceptionError)


def test_bad_inputs_raise_invalid_input():
    K, T = _camera()
    empty = _ray_cast(K, T, 0.02)
    nan = np.full_like(empty, np.nan)
    with pytest.raises(InvalidInputError, match="no finite positive"):
        estimate_part_pose(_frame(nan, K, T), empty)
    with pytest.raises(InvalidInputError, match="empty_depth_m has shape"):
        estimate_part_pose(_frame(empty, K, T), empty[:-1])
    with pytest.raises(InvalidInputError, match="2-D"):
        estimate_part_pose(_frame(empty[None], K, T), empty)
    with pytest.raises(InvalidInputError, match="K must be"):
        estimate_part_pose(_frame(empty, np.zeros((3, 3)), T), empty)
    with pytest.raises(InvalidInputError, match="T_world_camera"):
        estimate_part_pose(_frame(empty, K, np.full((4, 4), np.nan)), empty)
    with pytest.raises(InvalidInputError, match="min_height"):
        estimate_part_pose(_frame(empty, K, T), empty, min_height=0.0)


def test_rendered_box_in_pybullet():
    """One real TinyRenderer frame of a box on the table, through the cell's camera 1."""
    from cell._pybullet import p
    from cell.camera import Lighting, render
    from cell.layout import load_cell_config

    spec = load_cell_config().camera1
    client = p.connect(p.DIRECT)
    try:
        half = [0.025, 0.015, 0.02]
        p.createMultiBody(
            0,
            p.createCollisionShape(
                p.GEOM_BOX, halfExtents=[0.3, 0.3, 0.01], physicsClientId=client
            ),
            p.createVisualShape(p.GEOM_BOX, halfExtents=[0.3, 0.3, 0.01], physicsClientId=client),
            basePosition=[0.45, -0.30, 0.01],
            physicsClientId=client,
        )
        empty = render(client, spec, Lighting("controlled")).depth_m
        yaw = 0.5
        p.createMultiBody(
            0,
            p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client),
            p.createVisualShape(
                p.GEOM_BOX, halfExtents=half, rgbaColor=[0.8, 0.2, 0.2, 1], physicsClientId=client
            ),
            basePosition=[0.455, -0.295, 0.02 + half[2]],
            baseOrientation=p.getQuaternionFromEuler([0, 0, yaw]),
            physicsClientId=client,
        )
        frame = render(client, spec, Lighting("controlled"))
    finally:
        p.disconnect(client)
    est = estimate_part_pose(frame, empty)
    np.testing.assert_allclose(est.T_world_part[:3, 3], [0.455, -0.295, 0.04], atol=0.003)
    np.testing.assert_allclose(est.extents_xyz, 2 * np.array(half), atol=0.003)
    assert _yaw_error(est.yaw, yaw) < math.radians(3.0)


@pytest.mark.parametrize(
    ("extents", "top_xy", "fill", "sides"),
    [
        ((0.036, 0.042, 0.0364), (0.036, 0.009), 0.9, 3),  # a triangle lying: a ridge on top
        ((0.045, 0.060, 0.052), (0.045, 0.030), 0.95, 6),  # a hexagon lying: one side on top
        ((0.042, 0.0364, 0.035), (0.042, 0.0364), 0.5, 3),  # a triangle on its cap
        ((0.060, 0.052, 0.045), (0.060, 0.052), 0.75, 6),  # a hexagon on its cap
        ((0.040, 0.035, 0.030), (0.040, 0.035), 0.99, None),  # a box of prism-like aspect
        ((0.060, 0.050, 0.044), (0.060, 0.050), 0.99, None),  # a box
        ((0.036, 0.042, 0.020), (0.036, 0.009), 0.9, None),  # too low for a regular triangle
        ((0.045, 0.060, 0.052), (0.045, 0.050), 0.95, None),  # top too wide for a hexagon's
    ],
)
def test_prism_sides_seen_tells_the_catalogue_prisms_from_boxes(extents, top_xy, fill, sides):
    from perception.pose import prism_sides_seen

    assert prism_sides_seen(np.array(extents), top_xy, fill) == sides
