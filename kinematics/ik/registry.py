"""IK backends by name: ``make_ik(model, "qp")``.

The cell config names its IK backend; this registry turns the name into a solver. Built-in
backends register themselves with :func:`register_ik`; third-party packages add theirs without a
code change here, through the entry-point group :data:`ENTRY_POINT_GROUP`::

    [project.entry-points."robot_cell.ik"]
    my_ik = "my_package.my_module:MyIK"   # an IKSolver subclass taking (model)
"""

from __future__ import annotations

from collections.abc import Callable
from importlib.metadata import entry_points

from kinematics.exceptions import UnknownNameError
from kinematics.ik.base import IKSolver
from kinematics.model import RobotModel

ENTRY_POINT_GROUP = "robot_cell.ik"

_REGISTRY: dict[str, Callable[[RobotModel], IKSolver]] = {}


def register_ik(name: str, factory: Callable[[RobotModel], IKSolver] | None = None):
    """Register an IK backend factory (usually the class) under ``name``; usable as a decorator.

    Raises:
        ValueError: The name is already taken by another factory.
    """

    def add(factory: Callable[[RobotModel], IKSolver]):
        if not isinstance(name, str) or not name:
            raise ValueError(f"IK backend name must be a non-empty string, got {name!r}")
        if name in _REGISTRY and _REGISTRY[name] is not factory:
            raise ValueError(f"IK backend {name!r} is already registered")
        _REGISTRY[name] = factory
        return factory

    return add if factory is None else add(factory)


def _load_entry_points() -> None:
    for entry in entry_points(group=ENTRY_POINT_GROUP):
        if entry.name not in _REGISTRY:
            _REGISTRY[entry.name] = entry.load()


def available_ik_backends() -> list[str]:
    """Names of every known IK backend (built-in and entry points)."""
    _load_entry_points()
    return sorted(_REGISTRY)


def make_ik(model: RobotModel, backend: str = "qp") -> IKSolver:
    """A solver of the named backend for ``model``.

    Raises:
        UnknownNameError: No backend has this name; the error lists the known ones.
    """
    if backend not in _REGISTRY:
        _load_entry_points()
    if backend not in _REGISTRY:
        raise UnknownNameError("IK backend", backend, sorted(_REGISTRY))
    solver = _REGISTRY[backend](model)
    if not isinstance(solver, IKSolver):
        raise TypeError(f"IK backend {backend!r} made a {type(solver).__name__}, not an IKSolver")
    return solver
