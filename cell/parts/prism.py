"""A right prism over a regular polygon (triangle, hexagon, ...): two caps and N sides."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from cell.exceptions import PartError
from cell.parts.shape import FaceGeometry, Shape

__all__ = ["PrismShape"]

_Z = np.array([0.0, 0.0, 1.0])
_X = np.array([1.0, 0.0, 0.0])


class PrismShape(Shape):
    """A regular ``sides``-gon of circumradius ``R`` extruded by ``length`` along the part z axis.

    Face order: 0 ``cap+z``, 1 ``cap-z``, then ``side0`` ... ``side{N-1}``; side k has the outward
    normal ``(cos 2 pi k/N, sin 2 pi k/N, 0)``. Texture "up" is +x on the caps and +z on the sides.
    The centroid of the regular polygon is the origin, so the part frame origin is the centre of
    mass.

    Args:
        sides: Number of polygon sides, at least 3.
        circumradius: Distance from the axis to a polygon vertex [m].
        length: Extrusion length along z [m].
    """

    kind = "prism"
    collision = "mesh"

    def __init__(self, sides: int, circumradius: float, length: float) -> None:
        if int(sides) != sides or sides < 3:
            raise PartError("prism sides must be an integer >= 3", value=sides)
        if not (circumradius > 0.0 and length > 0.0):
            raise PartError(
                "prism circumradius and length must be positive [m]", value=(circumradius, length)
            )
        self.sides = int(sides)
        self.R = float(circumradius)
        self.length = float(length)

    def _corner(self, k: int, z: float) -> NDArray[np.float64]:
        angle = 2.0 * math.pi * k / self.sides + math.pi / self.sides
        return np.array([self.R * math.cos(angle), self.R * math.sin(angle), z])

    @property
    def side_length(self) -> float:
        return 2.0 * self.R * math.sin(math.pi / self.sides)

    @property
    def apothem(self) -> float:
        return self.R * math.cos(math.pi / self.sides)

    def faces(self) -> list[FaceGeometry]:
        n, h = self.sides, self.length / 2.0
        top = np.array([self._corner(k, h) for k in range(n)])
        bottom = np.array([self._corner(k, -h) for k in range(n)])[::-1]
        canvas = (2.0 * self.R, 2.0 * self.R)
        faces = [
            FaceGeometry(0, "cap+z", _Z.copy(), _X.copy(), top, canvas),
            FaceGeometry(1, "cap-z", -_Z, _X.copy(), bottom, canvas),
        ]
        for k in range(n):
            angle = 2.0 * math.pi * k / n
            normal = np.array([math.cos(angle), math.sin(angle), 0.0])
            # Side k spans corners k-1 and k (corner k sits at angle(k) + pi/n).
            a, b = self._corner(k - 1, -h), self._corner(k, -h)
            polygon = np.array([a, b, b + 2 * h * _Z, a + 2 * h * _Z])
            faces.append(
                FaceGeometry(
                    2 + k, f"side{k}", normal, _Z.copy(), polygon, (self.side_length, self.length)
                )
            )
        return faces

    def volume(self) -> float:
        area = 0.5 * self.sides * self.R**2 * math.sin(2.0 * math.pi / self.sides)
        return area * self.length

    def inertia_formula(self, mass: float) -> NDArray[np.float64]:
        """Regular-polygon prism about its centroid.

        The polar moment per unit mass of a regular N-gon with circumradius R is
        ``j = R^2 (1 + 2 cos^2(pi/N)) / 6``; the in-plane moments are ``j/2`` each (a regular
        polygon's area moment is isotropic), so
        ``Izz = m j`` and ``Ixx = Iyy = m (j/2 + L^2/12)``.
        """
        j = self.R**2 * (1.0 + 2.0 * math.cos(math.pi / self.sides) ** 2) / 6.0
        transverse = mass * (j / 2.0 + self.length**2 / 12.0)
        return np.diag([transverse, transverse, mass * j])

    def size_xyz(self) -> tuple[float, float, float]:
        v = self.vertices()
        extent = v.max(axis=0) - v.min(axis=0)
        return (float(extent[0]), float(extent[1]), float(extent[2]))

    def describe(self) -> dict:
        return {
            "kind": self.kind,
            "sides": self.sides,
            "circumradius_m": round(self.R, 9),
            "length_m": round(self.length, 9),
        }
