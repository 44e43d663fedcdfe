"""Mass properties of a closed triangle mesh of uniform density (signed-tetrahedron sums).

The generator takes mass, centre of mass and inertia from here, i.e. from the very mesh it
writes; the closed-form box and prism formulas in :mod:`cell.parts.box` and
:mod:`cell.parts.prism` check it in the tests.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["MassProperties", "mesh_mass_properties"]

# Second moments of the canonical tetrahedron (0, e1, e2, e3) per unit determinant:
# integral of x_i x_j over it is (1 + delta_ij) / 120.
_CANONICAL = (np.ones((3, 3)) + np.eye(3)) / 120.0


class MassProperties(NamedTuple):
    """Mass properties of a solid.

    Attributes:
        volume: [m^3].
        mass: [kg].
        com: Centre of mass in the mesh frame [m].
        inertia_com: (3, 3) inertia tensor about the centre of mass, mesh axes [kg m^2].
    """

    volume: float
    mass: float
    com: NDArray[np.float64]
    inertia_com: NDArray[np.float64]


def mesh_mass_properties(triangles: NDArray[np.float64], density: float) -> MassProperties:
    """Mass properties of a closed, outward-oriented triangle mesh.

    Each triangle (a, b, c) and the origin span a tetrahedron with signed volume
    ``det[a b c] / 6``. Summing volumes, first moments ``V (a + b + c) / 4`` and the second
    moments ``det * A C A^T`` (A = [a b c], C the canonical tetrahedron's moments) gives the
    solid's integrals by the divergence theorem. The inertia follows as
    ``I = tr(S) 1 - S`` with ``S`` the second-moment matrix, moved to the centre of mass with the
    parallel-axis theorem.

    Args:
        triangles: (T, 3, 3) triangle corners [m], counter-clockwise seen from outside.
        density: [kg/m^3].
    """
    tri = np.asarray(triangles, dtype=np.float64)
    A = np.transpose(tri, (0, 2, 1))  # columns are the corners
    det = np.linalg.det(A)
    volume = float(det.sum() / 6.0)
    first = (det[:, None] * tri.sum(axis=1)).sum(axis=0) / 24.0
    second = np.einsum("t,tik,kl,tjl->ij", det, A, _CANONICAL, A)
    mass = density * volume
    com = first / volume
    S = density * second
    inertia_origin = np.trace(S) * np.eye(3) - S
    inertia_com = inertia_origin - mass * (float(com @ com) * np.eye(3) - np.outer(com, com))
    return MassProperties(volume, mass, com, inertia_com)
