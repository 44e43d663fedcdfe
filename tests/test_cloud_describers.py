"""Contract tests over every registered cloud describer, and the registry itself."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from perception.exceptions import (
    DescriberUnavailableError,
    InvalidInputError,
    PerceptionError,
    UnknownDescriberError,
)
from perception.pointcloud import (
    DEFAULT_CLOUD_DESCRIBER,
    CloudDescriber,
    PointCloud,
    cloud_describer_names,
    make_cloud_describer,
    read_pcd,
)

DATA = Path(__file__).parent / "data" / "pcd"


def _make(name):
    if name == "deep":
        pytest.importorskip("torch")
        pytest.importorskip("efficientnet_lite_pytorch")
    return make_cloud_describer(name)


@pytest.fixture(scope="module")
def views():
    return [read_pcd(DATA / f) for f in ("mug_24.pcd", "cocacola_52.pcd", "pepsi_23.pcd")]


def test_registry_lists_the_describers():
    names = cloud_describer_names()
    assert {"good", "esf"} <= set(names)
    assert DEFAULT_CLOUD_DESCRIBER in names


@pytest.mark.parametrize("name", cloud_describer_names())
def test_contract(name, views):
    describer = _make(name)
    assert isinstance(describer, CloudDescriber)
    assert describer.name == name
    descriptors = []
    for cloud in views:
        d = describer.describe(cloud)
        assert d.shape == (describer.length,)
        assert d.dtype == np.float64
        assert np.all(np.isfinite(d))
        np.testing.assert_array_equal(describer.describe(cloud), d)  # deterministic
        descriptors.append(d)
    # Three different objects: three different descriptors.
    for i in range(3):
        for j in range(i + 1, 3):
            assert not np.allclose(descriptors[i], descriptors[j])


@pytest.mark.parametrize("name", cloud_describer_names())
def test_rejects_bad_clouds(name):
    describer = _make(name)
    with pytest.raises(InvalidInputError):
        describer.describe(np.zeros((10, 3)))  # not a PointCloud
    with pytest.raises(InvalidInputError):
        describer.describe(PointCloud(np.zeros((10, 2))))
    with pytest.raises(InvalidInputError):
        describer.describe(PointCloud(np.full((10, 3), np.nan)))
    with pytest.raises(InvalidInputError):
        describer.describe(PointCloud(np.zeros((0, 3))))


def test_unknown_name_lists_the_choices():
    with pytest.raises(UnknownDescriberError) as info:
        make_cloud_describer("goood")
    assert "goood" in str(info.value)
    for name in ("good", "esf"):
        assert name in str(info.value)
    assert isinstance(info.value, PerceptionError)


def test_unknown_argument_is_reported():
    with pytest.raises(InvalidInputError, match="n_bins"):
        make_cloud_describer("good", bins=15)


def test_arguments_reach_the_describer():
    assert make_cloud_describer("good", n_bins=5).length == 75


def test_deep_without_extra_says_how_to_install(monkeypatch):
    import sys

    from perception.pointcloud import deep

    # A None entry in sys.modules makes that import fail, as when the extra is not installed.
    monkeypatch.setitem(sys.modules, "efficientnet_lite_pytorch", None)
    deep._network.cache_clear()
    try:
        with pytest.raises(DescriberUnavailableError, match=r"pip install robot-cell\[deep\]"):
            make_cloud_describer("deep")
    finally:
        deep._network.cache_clear()


@pytest.mark.parametrize("kwargs", [{"pooling": "sum"}, {"grid": 4}, {"grid": 64.0}])
def test_deep_rejects_bad_arguments(kwargs):
    with pytest.raises(InvalidInputError):
        make_cloud_describer("deep", **kwargs)


def test_deep_pooling_lengths(views):
    pytest.importorskip("torch")
    pytest.importorskip("efficientnet_lite_pytorch")
    app = make_cloud_describer("deep", pooling="app").describe(views[0])
    assert app.shape == (3 * 1280,)
    per_view = app.reshape(3, 1280)
    np.testing.assert_allclose(
        make_cloud_describer("deep", pooling="max").describe(views[0]), per_view.max(axis=0)
    )
    np.testing.assert_allclose(
        make_cloud_describer("deep", pooling="avg").describe(views[0]), per_view.mean(axis=0)
    )


@pytest.mark.parametrize("name", ["good-rgb", "esf-rgb", "esf-rgb-size"])
def test_colour_describers_weigh_shape_and_colour(name, views):
    describer = make_cloud_describer(name, colour_weight=0.4)
    shape_length = describer.shape.length
    d = describer.describe(views[0])
    colour_end = (
        shape_length + describer.hue_bins * describer.saturation_bins * describer.value_bins
    )
    assert d[:shape_length].sum() == pytest.approx(1.0)
    assert d[shape_length:colour_end].sum() == pytest.approx(0.4)
    np.testing.assert_allclose(
        d[:shape_length] / d[:shape_length].sum(),
        describer.shape.describe(views[0]) / describer.shape.describe(views[0]).sum(),
    )


@pytest.mark.parametrize("name", ["good-rgb", "esf-rgb", "esf-rgb-size"])
def test_colour_separates_same_shape_different_colour(name, views):
    can = views[1]
    repainted = PointCloud(can.xyz, can.rgb[:, ::-1].copy())  # red label -> blue label
    describer = make_cloud_describer(name)
    a, b = describer.describe(can), describer.describe(repainted)
    n = describer.shape.length
    np.testing.assert_array_equal(a[:n], b[:n])
    assert np.abs(a[n:] - b[n:]).sum() > 0.5 * describer.colour_weight


@pytest.mark.parametrize("name", ["good-rgb", "esf-rgb", "esf-rgb-size"])
def test_colour_describers_need_colour(name, views):
    with pytest.raises(InvalidInputError, match="coloured"):
        make_cloud_describer(name).describe(PointCloud(views[0].xyz))


@pytest.mark.parametrize(
    "kwargs", [{"colour_weight": 0.0}, {"colour_weight": float("nan")}, {"hue_bins": 0}]
)
def test_colour_describers_reject_bad_arguments(kwargs):
    with pytest.raises(InvalidInputError):
        make_cloud_describer("good-rgb", **kwargs)


def test_hsv_histogram_of_pure_colours():
    from perception.pointcloud import hsv_histogram

    rgb = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255], [0, 0, 0]], dtype=np.uint8)
    h = hsv_histogram(rgb, hue_bins=6, saturation_bins=2, value_bins=2).reshape(6, 2, 2)
    assert h.sum() == pytest.approx(1.0)
    # Red: hue 0, saturated, bright; green hue 1/3 -> cell 2; blue 2/3 -> cell 4; black: all 0.
    assert h[0, 1, 1] == h[2, 1, 1] == h[4, 1, 1] == h[0, 0, 0] == pytest.approx(0.25)


def test_repr_tells_configurations_apart():
    assert repr(make_cloud_describer("esf", seed=0)) != repr(make_cloud_describer("esf", seed=1))
    assert (
        repr(make_cloud_describer("good", n_bins=5)) == "GOODDescriber(n_bins=5, threshold=0.0015)"
    )
    a = make_cloud_describer("esf-rgb", colour_weight=0.5)
    b = make_cloud_describer("esf-rgb", colour_weight=0.6)
    assert repr(a) != repr(b)
    assert "ESFDescriber(seed=0)" in repr(a)


# --- esf-rgb-size: the size block --------------------------------------------------------------


def _random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def test_size_block_is_the_extent_histogram(views):
    from perception.pointcloud import extent_histogram

    describer = make_cloud_describer("esf-rgb-size", size_weight=0.5, size_bins=10)
    d = describer.describe(views[0])
    assert d.shape == (640 + 256 + 30,)
    np.testing.assert_allclose(d[-30:], 0.5 * extent_histogram(views[0].xyz, 10))
    assert d[-30:].sum() == pytest.approx(0.5)
    # Without the size block it is esf-rgb with the same colour weight.
    esf_rgb = make_cloud_describer("esf-rgb", colour_weight=describer.colour_weight)
    np.testing.assert_array_equal(d[:-30], esf_rgb.describe(views[0]))


def test_extents_ignore_rigid_motion_and_density(views):
    from perception.pointcloud import extent_histogram, pca_extents

    rng = np.random.default_rng(3)
    xyz = views[0].xyz
    moved = xyz @ _random_rotation(rng).T + np.array([0.4, -1.2, 0.7])
    np.testing.assert_allclose(pca_extents(moved), pca_extents(xyz), atol=1e-9)
    np.testing.assert_allclose(extent_histogram(moved), extent_histogram(xyz), atol=1e-9)
    # Half of the points, drawn at random: the extents move by well under a bin (~24 %).
    half = xyz[rng.permutation(len(xyz))[: len(xyz) // 2]]
    np.testing.assert_allclose(pca_extents(half), pca_extents(xyz), rtol=0.05)


def test_size_tells_a_scaled_copy_apart(views):
    from perception.pointcloud import extent_histogram, pca_extents

    xyz = views[0].xyz
    np.testing.assert_allclose(pca_extents(2.0 * xyz), 2.0 * pca_extents(xyz))
    a, b = extent_histogram(xyz), extent_histogram(2.0 * xyz)
    # Twice the size is ~3 centre spacings up: the histograms barely overlap (sum 1 each).
    assert np.minimum(a, b).sum() < 0.2
    # ESF and colour are scale-free, so only the size block separates the two.
    describer = make_cloud_describer("esf-rgb-size")
    big = PointCloud(2.0 * xyz, views[0].rgb)
    da, db = describer.describe(views[0]), describer.describe(big)
    n = describer.length - 3 * describer.size_bins
    assert np.abs(da[n:] - db[n:]).sum() > describer.size_weight


def test_extent_histogram_of_a_box_peaks_at_its_sides():
    from perception.pointcloud import extent_histogram
    from perception.pointcloud.shape_size import SIZE_RANGE_M

    rng = np.random.default_rng(0)
    sides = np.array([0.2, 0.05, 0.01])  # [m], one on the first centre (0.008) or above
    xyz = (rng.random((20000, 3)) - 0.5) * sides
    h = extent_histogram(xyz, bins=16).reshape(3, 16)
    centres = np.exp(np.linspace(*np.log(SIZE_RANGE_M), 16))
    for j in range(3):
        assert h[j].sum() == pytest.approx(1 / 3)
        # 2nd to 98th percentile of a uniform side is 0.96 of it
        assert abs(np.log(centres[np.argmax(h[j])] / (0.96 * sides[j]))) < 0.13
    # A single point (all extents 0) counts as the smallest size, finite.
    one = extent_histogram(np.zeros((1, 3)))
    assert np.all(np.isfinite(one)) and np.argmax(one[:16]) == 0


@pytest.mark.parametrize(
    "kwargs",
    [{"size_weight": 0.0}, {"size_weight": float("inf")}, {"size_bins": 1}, {"size_bins": 2.5}],
)
def test_size_describer_rejects_bad_arguments(kwargs):
    with pytest.raises(InvalidInputError):
        make_cloud_describer("esf-rgb-size", **kwargs)


def test_default_describer_is_the_size_aware_one():
    assert DEFAULT_CLOUD_DESCRIBER == "esf-rgb-size"
