"""Inverse kinematics: one interface (:class:`IKSolver`), backends chosen by name.

``make_ik(model, "qp")`` or ``make_ik(model, "mink")``; more backends come from the
``robot_cell.ik`` entry-point group (:mod:`kinematics.ik.registry`). The mink backend (and with
it MuJoCo) is imported on first use only.
"""

from kinematics.ik.base import QP_SOLVERS, IKOptions, IKResult, IKSolver
from kinematics.ik.qp import QPIK
from kinematics.ik.registry import (
    ENTRY_POINT_GROUP,
    available_ik_backends,
    make_ik,
    register_ik,
)
from kinematics.model import RobotModel


def _make_mink(model: RobotModel) -> IKSolver:
    from kinematics.ik.mink_backend import MinkIK

    return MinkIK(model)


register_ik(QPIK.name, QPIK)
register_ik("mink", _make_mink)


def __getattr__(name: str):
    if name == "MinkIK":
        from kinematics.ik.mink_backend import MinkIK

        return MinkIK
    raise AttributeError(f"module 'kinematics.ik' has no attribute {name!r}")


__all__ = [
    "ENTRY_POINT_GROUP",
    "QPIK",
    "QP_SOLVERS",
    "IKOptions",
    "IKResult",
    "IKSolver",
    "MinkIK",
    "available_ik_backends",
    "make_ik",
    "register_ik",
]
