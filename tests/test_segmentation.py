"""Segmentation, colour correction, geometry and colour quantisation on synthetic frames."""

from __future__ import annotations

import math

import _synthetic_faces as synth
import numpy as np
import pytest

from perception.exceptions import InvalidInputError, NoObjectError
from perception.quantize import GLOBAL_PALETTE, fit_palette, label_image, merge_similar
from perception.segmentation import Background, check_frame, segment_series

RED, BLUE = (190, 45, 45), (45, 75, 190)


@pytest.fixture(scope="module")
def background():
    return Background.fit(synth.empty_frames(4, noise=2.0))


def test_object_found_and_genuine_frame_is_most_central(background):
    frames = synth.arrival_series(synth.plain(RED), (0.04, 0.03), n=5, step_m=0.01)
    series = segment_series(frames, background)
    assert len(series.views) == 5
    assert series.geometry.genuine_frame == 4  # the last frame is centred
    u, v = series.geometry.centre_px
    assert abs(u - 79.5) < 1.0 and abs(v - 79.5) < 1.0
    # object moving along -x (image down): earlier frames are higher in the image
    vs = [view.centre_px[1] for view in series.views]
    assert vs == sorted(vs)


def test_geometry_in_metres(background):
    yaw = 0.4
    frames = [synth.render_face(synth.plain(RED), (0.045, 0.03), yaw=yaw, camera_height=0.30)]
    g = segment_series(frames, background).geometry
    assert g.size_m == pytest.approx((0.045, 0.03), abs=8e-4)
    assert g.area_m2 == pytest.approx(0.045 * 0.03, rel=0.03)
    assert g.height_m == pytest.approx(0.035, abs=5e-4)
    assert g.centre_world[:2] == pytest.approx((0.45, -0.30), abs=5e-4)
    assert abs(((g.yaw_rad - yaw + math.pi / 2) % math.pi) - math.pi / 2) < 0.03


def test_colour_gain_undoes_the_light(background):
    dim = synth.render_face(synth.plain(RED), (0.04, 0.03), gain=0.8)
    bright = synth.render_face(synth.plain(RED), (0.04, 0.03), gain=1.3)
    a = segment_series([dim], background).genuine_view
    b = segment_series([bright], background).genuine_view
    mean_a, mean_b = a.rgb[a.mask].mean(axis=0), b.rgb[b.mask].mean(axis=0)
    assert np.abs(mean_a - mean_b).max() < 4.0  # raw colours differ by about 0.5 * 190
    assert np.abs(dim.rgb[a.mask].mean(0) - bright.rgb[b.mask].mean(0)).max() > 50


def test_empty_scene_is_no_object(background):
    with pytest.raises(NoObjectError, match="no object found in 2 frame"):
        segment_series(synth.empty_frames(2), background)


def test_without_background_uses_depth(background):
    frames = [synth.render_face(synth.plain(BLUE), (0.04, 0.03))]
    series = segment_series(frames, None)
    assert series.geometry.area_m2 == pytest.approx(0.04 * 0.03, rel=0.05)
    assert math.isnan(series.geometry.height_m)


def test_flat_depth_falls_back_to_colour():
    """A prior image (RGB only) given a flat depth map is still segmented."""
    frame = synth.render_face(synth.plain(BLUE), (0.04, 0.03), yaw=0.3)
    flat = frame._replace(depth_m=np.full_like(frame.depth_m, 0.245))
    series = segment_series([flat], None)
    assert series.geometry.area_m2 == pytest.approx(0.04 * 0.03, rel=0.05)


def _frame(**change):
    f = synth.render_face(synth.plain(RED), (0.04, 0.03))
    return f._replace(**change)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"rgb": np.zeros((160, 160), np.uint8)}, "rgb: expected an \\(H, W, 3\\)"),
        ({"rgb": np.zeros((160, 160, 3), np.float32)}, "dtype uint8"),
        ({"depth_m": np.zeros((10, 10), np.float32)}, "depth_m: expected shape"),
        ({"depth_m": np.full((160, 160), np.nan, np.float32)}, "NaN or infinite"),
        ({"depth_m": np.zeros((160, 160), np.int32)}, "float array"),
        ({"K": np.eye(2)}, "K: expected finite 3x3"),
        ({"T_world_camera": np.full((4, 4), np.nan)}, "T_world_camera"),
    ],
)
def test_bad_frames(background, change, message):
    with pytest.raises(InvalidInputError, match=message):
        segment_series([_frame(**change)], background)


def test_bad_series(background):
    with pytest.raises(InvalidInputError, match="empty"):
        segment_series([], background)
    with pytest.raises(InvalidInputError, match="single frame"):
        segment_series(_frame(), background)
    with pytest.raises(InvalidInputError, match="RGBDFrame"):
        check_frame("not a frame")
    with pytest.raises(InvalidInputError, match="background"):
        segment_series([_frame()], background="empty")
    small = synth.render_face(synth.plain(RED), (0.04, 0.03), size=80)
    with pytest.raises(InvalidInputError, match="differs from the background"):
        segment_series([small], background)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"var_threshold": 0},
        {"min_height_m": -1},
        {"mog_height_m": 0.01, "min_height_m": 0.004},
        {"min_blob_px": 0},
    ],
)
def test_background_arguments(kwargs):
    with pytest.raises(InvalidInputError):
        Background(**kwargs)


def test_background_fit_checks():
    with pytest.raises(InvalidInputError, match="at least one"):
        Background.fit([])
    with pytest.raises(InvalidInputError, match="not fitted"):
        Background().foreground(_frame())


def test_global_palette_labels():
    rgb = np.array([[0, 0, 0], [255, 255, 255], [63, 64, 200], [128, 0, 191]])
    assert GLOBAL_PALETTE.labels(rgb).tolist() == [1, 64, 1 + 0 + 4 + 3, 1 + 32 + 0 + 2]


def test_fit_palette_separates_clusters():
    rng = np.random.default_rng(0)
    levels = np.array([20.0, 90.0, 160.0, 230.0])
    pixels = np.repeat(levels, 50)[:, None] + rng.normal(0, 3, (200, 3))
    palette = fit_palette(pixels)
    for edges in palette.edges:
        assert all(a < e < b for a, e, b in zip(levels[:-1], edges, levels[1:], strict=True))
    with pytest.raises(InvalidInputError):
        fit_palette(np.zeros((2, 3)))


def test_merge_similar_joins_a_colour_split_by_a_threshold():
    rgb = np.zeros((20, 20, 3), np.uint8)
    rgb[:] = (100, 100, 190)
    rgb[:, 10:] = (100, 100, 194)  # same paint, either side of the 192 threshold
    rgb[5:15, 2:6] = (200, 40, 40)  # a real edge
    mask = np.ones((20, 20), bool)
    labels = label_image(rgb, mask)
    assert len(np.unique(labels)) == 3
    merged = merge_similar(labels, rgb)
    assert len(np.unique(merged)) == 2
