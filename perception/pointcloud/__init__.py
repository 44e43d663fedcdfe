"""Point-cloud perception: PCD files in, fixed-length object descriptors out.

Data flow: :func:`read_pcd` (or a depth view from the cell) -> :class:`PointCloud` ->
:class:`CloudDescriber` (``good``, ``esf``, ``good-rgb``, ``esf-rgb``, ``esf-rgb-size``,
``deep``) -> 1-D histogram
for the learning package's k-NN memory. Build describers by name with
:func:`make_cloud_describer`.
"""

from perception.pointcloud.base import (
    DEFAULT_CLOUD_DESCRIBER,
    CloudDescriber,
    PointCloud,
    check_cloud,
    cloud_describer_names,
    make_cloud_describer,
    register_cloud_describer,
)
from perception.pointcloud.colour import (
    ESFRGBDescriber,
    GOODRGBDescriber,
    ShapeColourDescriber,
    hsv_histogram,
)
from perception.pointcloud.deep import DeepOrthographicDescriber
from perception.pointcloud.esf import ESFDescriber
from perception.pointcloud.good import GOODDescriber
from perception.pointcloud.pcd import read_pcd, write_pcd
from perception.pointcloud.shape_size import ESFRGBSizeDescriber, extent_histogram, pca_extents

__all__ = [
    "DEFAULT_CLOUD_DESCRIBER",
    "CloudDescriber",
    "DeepOrthographicDescriber",
    "ESFDescriber",
    "ESFRGBDescriber",
    "ESFRGBSizeDescriber",
    "GOODDescriber",
    "GOODRGBDescriber",
    "PointCloud",
    "ShapeColourDescriber",
    "check_cloud",
    "cloud_describer_names",
    "extent_histogram",
    "hsv_histogram",
    "make_cloud_describer",
    "pca_extents",
    "read_pcd",
    "register_cloud_describer",
    "write_pcd",
]
