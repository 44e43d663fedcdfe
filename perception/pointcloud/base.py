"""The point-cloud describer interface and its registry.

Data flow: a PCD file (:mod:`perception.pointcloud.pcd`) or a depth view from the cell becomes a
:class:`PointCloud`; a :class:`CloudDescriber` turns it into one fixed-length 1-D histogram; the
learning package stores and compares those vectors (it sees nothing else of perception).

Describers register themselves by name with :func:`register_cloud_describer`, so a command line
can pick one with ``make_cloud_describer("good", n_bins=15)``.
"""

from __future__ import annotations

import abc
import importlib
import inspect
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from perception.exceptions import InvalidInputError, UnknownDescriberError

#: The describer open-ended learning uses when none is named: shape + colour + size, the best in
#: 10-fold 1-NN and with the simulated teacher at tau = 0.9 on the restaurant set (see
#: :mod:`perception.pointcloud.colour` and :mod:`perception.pointcloud.shape_size`).
DEFAULT_CLOUD_DESCRIBER = "esf-rgb-size"


class PointCloud(NamedTuple):
    """One object view as a set of points.

    Attributes:
        xyz: (N, 3) float64 positions [m], all finite.
        rgb: (N, 3) uint8 colours, or None when the source has no colour.
    """

    xyz: np.ndarray
    rgb: np.ndarray | None = None


def check_cloud(cloud: PointCloud, min_points: int = 1) -> tuple[np.ndarray, np.ndarray | None]:
    """Validate a cloud and return its arrays as (float64 xyz, uint8 rgb or None).

    Raises:
        InvalidInputError: wrong type, shape or dtype, non-finite positions, or fewer than
            ``min_points`` points.
    """
    if not isinstance(cloud, PointCloud):
        raise InvalidInputError(f"expected a PointCloud, got {type(cloud).__name__}")
    xyz = np.asarray(cloud.xyz, dtype=np.float64)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise InvalidInputError(f"PointCloud.xyz must have shape (N, 3), got {xyz.shape}")
    if len(xyz) < min_points:
        raise InvalidInputError(f"point cloud has {len(xyz)} points; at least {min_points} needed")
    if not np.all(np.isfinite(xyz)):
        raise InvalidInputError("PointCloud.xyz holds NaN or infinite values")
    rgb = cloud.rgb
    if rgb is not None:
        rgb = np.asarray(rgb)
        if rgb.shape != xyz.shape:
            raise InvalidInputError(f"PointCloud.rgb must have shape {xyz.shape}, got {rgb.shape}")
        if rgb.dtype != np.uint8:
            raise InvalidInputError(f"PointCloud.rgb must be uint8, got {rgb.dtype}")
    return xyz, rgb


class CloudDescriber(abc.ABC):
    """Turns one point cloud into one fixed-length 1-D float descriptor.

    Attributes:
        name: the registry name (``"good"``, ``"esf"``, ...).
        length: the number of values every descriptor has.
    """

    name: str = ""

    @property
    @abc.abstractmethod
    def length(self) -> int:
        """Number of values in every descriptor."""

    @abc.abstractmethod
    def describe(self, cloud: PointCloud) -> np.ndarray:
        """Return the descriptor of ``cloud`` as a (length,) float64 array.

        Raises:
            InvalidInputError: the cloud is malformed or too small for this describer.
        """

    def __repr__(self) -> str:
        # Every public attribute is a constructor setting, so the repr tells two configurations
        # apart (descriptor caches key on it).
        settings = ", ".join(f"{k}={v!r}" for k, v in vars(self).items() if not k.startswith("_"))
        return f"{type(self).__name__}({settings})"


_REGISTRY: dict[str, Callable[..., CloudDescriber]] = {}

# Modules that register describers when imported. ``deep`` registers too but imports torch only
# when an instance is made, so listing it here costs nothing when the extra is missing.
_DESCRIBER_MODULES = (
    "perception.pointcloud.good",
    "perception.pointcloud.esf",
    "perception.pointcloud.colour",
    "perception.pointcloud.shape_size",
    "perception.pointcloud.deep",
)


def register_cloud_describer(name: str) -> Callable[[type], type]:
    """Class decorator: register a :class:`CloudDescriber` subclass under ``name``."""

    def decorator(cls: type) -> type:
        if name in _REGISTRY and _REGISTRY[name] is not cls:
            raise ValueError(f"cloud describer {name!r} registered twice")
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return decorator


def _load_all() -> None:
    for module in _DESCRIBER_MODULES:
        importlib.import_module(module)


def cloud_describer_names() -> list[str]:
    """The registered describer names, sorted."""
    _load_all()
    return sorted(_REGISTRY)


def make_cloud_describer(name: str, **kwargs: object) -> CloudDescriber:
    """Build the describer registered as ``name`` with constructor arguments ``kwargs``.

    Raises:
        UnknownDescriberError: ``name`` is not registered (the message lists the names).
        DescriberUnavailableError: the describer needs an extra that is not installed.
        InvalidInputError: a constructor argument is invalid.
    """
    _load_all()
    if name not in _REGISTRY:
        raise UnknownDescriberError(name, sorted(_REGISTRY))
    factory = _REGISTRY[name]
    accepted = [p for p in inspect.signature(factory).parameters if p != "self"]
    unknown = sorted(set(kwargs) - set(accepted))
    if unknown:
        raise InvalidInputError(
            f"cloud describer {name!r} takes no argument {', '.join(unknown)}; "
            f"it takes: {', '.join(accepted) or 'nothing'}"
        )
    return factory(**kwargs)
