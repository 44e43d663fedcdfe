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


@pytest.mark.parametrize("name", ["good-rgb", "esf-rgb"])
def test_colour_describers_weigh_shape_and_colour(name, views):
    describer = make_cloud_describer(name, colour_weight=0.4)
    shape_length = describer.shape.length
    d = describer.describe(views[0])
    assert d[:shape_length].sum() == pytest.approx(1.0)
    assert d[shape_length:].sum() == pytest.approx(0.4)
    np.testing.assert_allclose(
        d[:shape_length] / d[:shape_length].sum(),
        describer.shape.describe(views[0]) / describer.shape.describe(views[0]).sum(),
    )


@pytest.mark.parametrize("name", ["good-rgb", "esf-rgb"])
def test_colour_separates_same_shape_different_colour(name, views):
    can = views[1]
    repainted = PointCloud(can.xyz, can.rgb[:, ::-1].copy())  # red label -> blue label
    describer = make_cloud_describer(name)
    a, b = describer.describe(can), describer.describe(repainted)
    n = describer.shape.length
    np.testing.assert_array_equal(a[:n], b[:n])
    assert np.abs(a[n:] - b[n:]).sum() > 0.5 * describer.colour_weight


@pytest.mark.parametrize("name", ["good-rgb", "esf-rgb"])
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
