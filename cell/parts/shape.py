"""The abstract shape of a workpiece: its faces as convex polygons in the part frame.

This is the geometric root of the workpiece library (:mod:`cell.parts`). A shape knows its faces
(outward normal, texture axes, polygon), its closed-form volume and inertia, and which collision
primitive PyBullet should use. Everything else (mesh, mass properties, stability, URDF) is derived
from the face polygons, so the closed-form numbers stay an independent check.

Part frame: the origin is the centre of mass, which for these uniform-density convex solids is the
geometric centre. Each face carries two in-plane unit axes for its texture: ``up_axis`` (image up
on the face's texture tile) and ``right_axis = up_axis x normal`` (image right), so that
``(right_axis, up_axis, normal)`` is a right-handed frame and the polygon runs counter-clockwise
seen from outside.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["FaceGeometry", "Shape"]


@dataclass(frozen=True, eq=False)
class FaceGeometry:
    """One planar face of a convex workpiece, in the part frame.

    Attributes:
        index: Face index within the part (0-based, the order of :meth:`Shape.faces`).
        name: Readable face name ("+x", "cap+z", "side2").
        normal: Outward unit normal.
        up_axis: Unit in-plane axis that is image "up" on the face's texture tile.
        polygon: (K, 3) vertices [m], counter-clockwise seen from outside.
        canvas_size: (width, height) [m] of the texture canvas, centred on ``center`` along
            ``right_axis`` and ``up_axis``; it covers the whole polygon.
    """

    index: int
    name: str
    normal: NDArray[np.float64]
    up_axis: NDArray[np.float64]
    polygon: NDArray[np.float64]
    canvas_size: tuple[float, float]

    @property
    def right_axis(self) -> NDArray[np.float64]:
        """Image "right" on the face's texture tile: ``up_axis x normal``."""
        return np.cross(self.up_axis, self.normal)

    @property
    def distance(self) -> float:
        """Distance from the centre of mass to the face plane [m]."""
        return float(self.polygon[0] @ self.normal)

    @property
    def center(self) -> NDArray[np.float64]:
        """Foot of the perpendicular from the centre of mass onto the face plane [m]."""
        return self.distance * self.normal

    def edge_distance(self) -> float:
        """Smallest in-plane distance from :attr:`center` to an edge of the polygon [m].

        The centre of mass projects onto :attr:`center` when the part rests on this face, so this
        is how far it may shift before the part tips over an edge.
        """
        best = math.inf
        k = len(self.polygon)
        for i in range(k):
            a, b = self.polygon[i], self.polygon[(i + 1) % k]
            edge = b - a
            t = float(np.clip((self.center - a) @ edge / (edge @ edge), 0.0, 1.0))
            best = min(best, float(np.linalg.norm(self.center - (a + t * edge))))
        return best

    def tip_angle_deg(self) -> float:
        """Static tipping angle when resting on this face [deg]: ``atan(edge_distance / h)``.

        ``h`` is the height of the centre of mass above the face (:attr:`distance`). A part
        resting on the face must be tilted by this angle before its centre of mass passes over
        the nearest edge.
        """
        return math.degrees(math.atan2(self.edge_distance(), self.distance))

    def uv(self, point: NDArray[np.float64]) -> tuple[float, float]:
        """Canvas coordinates ``(s, t)`` of a point on the face: s right, t down, both in [0, 1]."""
        offset = point - self.center
        width, height = self.canvas_size
        return 0.5 + float(offset @ self.right_axis) / width, 0.5 - float(
            offset @ self.up_axis
        ) / height


class Shape(abc.ABC):
    """A convex, uniform-density workpiece shape centred on its centre of mass."""

    kind: str  # "box" or "prism"
    collision: str  # "box": PyBullet box primitive; "mesh": the convex mesh

    @abc.abstractmethod
    def faces(self) -> list[FaceGeometry]:
        """The faces, in index order."""

    @abc.abstractmethod
    def volume(self) -> float:
        """Closed-form volume [m^3]."""

    @abc.abstractmethod
    def inertia_formula(self, mass: float) -> NDArray[np.float64]:
        """Closed-form inertia tensor about the centre of mass, part axes [kg m^2]."""

    @abc.abstractmethod
    def size_xyz(self) -> tuple[float, float, float]:
        """Axis-aligned bounding box of the part [m]."""

    @abc.abstractmethod
    def describe(self) -> dict:
        """The shape parameters, JSON-ready (kind plus dimensions in metres)."""

    def vertices(self) -> NDArray[np.float64]:
        """Every distinct vertex [m]."""
        points = np.concatenate([face.polygon for face in self.faces()])
        return np.unique(np.round(points, 12), axis=0)

    def depth_below(self, face: FaceGeometry) -> float:
        """How far the part reaches behind the centre of mass, opposite ``face`` [m].

        With ``face`` up and the part resting on a support, the centre of mass sits this high
        above the support.
        """
        return float(np.max(-(self.vertices() @ face.normal)))
