"""Loading generated parts into a PyBullet world: the one way any part enters the simulation."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from cell._pybullet import p
from cell.exceptions import PartError
from cell.parts.meta import PartMeta

__all__ = ["load_part_urdf", "spawn_part"]


def load_part_urdf(
    client: int,
    urdf_path: Path,
    position_xyz: Sequence[float],
    orientation_xyzw: Sequence[float],
) -> int:
    """Load one part URDF (inertia from the file, friction from its ``<contact>`` tag).

    ``URDF_USE_INERTIA_FROM_FILE`` matters: without it PyBullet recomputes the inertia from the
    collision shape, which for the prisms is a convex hull, not the generated tensor.
    """
    if len(position_xyz) != 3 or len(orientation_xyzw) != 4:
        raise PartError(
            "spawn pose needs position_xyz (3 numbers) and orientation_xyzw (4 numbers)",
            value=(tuple(position_xyz), tuple(orientation_xyzw)),
        )
    if not Path(urdf_path).is_file():
        raise PartError("part URDF not found; run `cell parts generate`", value=str(urdf_path))
    return p.loadURDF(
        str(urdf_path),
        basePosition=[float(v) for v in position_xyz],
        baseOrientation=[float(v) for v in orientation_xyzw],
        flags=p.URDF_USE_INERTIA_FROM_FILE | p.URDF_INITIALIZE_SAT_FEATURES,
        physicsClientId=client,
    )


def spawn_part(
    client: int,
    part: str | PartMeta,
    position_xyz: Sequence[float],
    orientation_xyzw: Sequence[float],
) -> int:
    """Spawn a workpiece by id (or meta) at a world pose; returns the PyBullet body id.

    The body frame is the part frame (origin at the centre of mass). To spawn it at rest on face
    ``f`` at yaw ``y`` on a support at height ``z0``, use
    ``orientation_with_face_down(meta, f, y)`` and ``z = z0 + meta.faces[f].distance_m``.

    Raises:
        PartError: Unknown part id (the message lists the valid ids) or missing files.
    """
    from cell.parts import load_part_meta

    meta = part if isinstance(part, PartMeta) else load_part_meta(part)
    return load_part_urdf(client, meta.urdf_path, position_xyz, orientation_xyzw)
