"""A rectangular box workpiece: six faces named +x, -x, +y, -y, +z, -z."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from cell.exceptions import PartError
from cell.parts.shape import FaceGeometry, Shape

__all__ = ["BoxShape"]

_Z = np.array([0.0, 0.0, 1.0])
_X = np.array([1.0, 0.0, 0.0])


class BoxShape(Shape):
    """A box of edge lengths ``size_xyz`` centred on the origin.

    Face order: 0 ``+x``, 1 ``-x``, 2 ``+y``, 3 ``-y``, 4 ``+z``, 5 ``-z``. Texture "up" is the
    part's +z on the four side faces and +x on the two z faces.

    Args:
        size_xyz: Edge lengths along x, y, z [m], each positive.
    """

    kind = "box"
    collision = "box"

    def __init__(self, size_xyz: tuple[float, float, float]) -> None:
        size = tuple(float(v) for v in size_xyz)
        if len(size) != 3 or not all(v > 0.0 for v in size):
            raise PartError("box size_xyz must be three positive lengths [m]", value=size_xyz)
        self.size = size

    def faces(self) -> list[FaceGeometry]:
        half = np.asarray(self.size) / 2.0
        faces = []
        for index, (axis, sign) in enumerate((a, s) for a in range(3) for s in (1.0, -1.0)):
            normal = np.zeros(3)
            normal[axis] = sign
            up = _X if axis == 2 else _Z
            right = np.cross(up, normal)
            h_right = float(np.abs(right) @ half)
            h_up = float(np.abs(up) @ half)
            center = normal * half[axis]
            corners = [(-1, -1), (1, -1), (1, 1), (-1, 1)]
            polygon = np.array([center + a * h_right * right + b * h_up * up for a, b in corners])
            name = ("+" if sign > 0 else "-") + "xyz"[axis]
            faces.append(
                FaceGeometry(index, name, normal, up.copy(), polygon, (2 * h_right, 2 * h_up))
            )
        return faces

    def volume(self) -> float:
        x, y, z = self.size
        return x * y * z

    def inertia_formula(self, mass: float) -> NDArray[np.float64]:
        """``I = m/12 diag(y^2 + z^2, x^2 + z^2, x^2 + y^2)``."""
        x, y, z = self.size
        return mass / 12.0 * np.diag([y * y + z * z, x * x + z * z, x * x + y * y])

    def size_xyz(self) -> tuple[float, float, float]:
        return self.size

    def describe(self) -> dict:
        return {"kind": self.kind, "size_m": [round(v, 6) for v in self.size]}
