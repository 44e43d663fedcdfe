"""``meta.json`` of a generated part, loaded into frozen dataclasses.

This is scoring-side ground truth: which face is the target, each face's outward normal in the
part frame, the faces a part can rest on. Only :mod:`cell` (spawning and scoring) reads it;
perception and learning never see it.

Part frame: the origin is the centre of mass (the geometric centre of these uniform solids).
Boxes have faces 0..5 = +x, -x, +y, -y, +z, -z. Prisms have their axis along z: face 0 ``cap+z``,
face 1 ``cap-z``, then ``side0`` ... ``side{N-1}`` with side k's normal at angle 2 pi k / N from +x.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from cell.exceptions import PartError

__all__ = ["FaceMeta", "PartMeta", "read_part_meta"]

META_VERSION = 1


@dataclass(frozen=True)
class FaceMeta:
    """One face of a part, in the part frame.

    Attributes:
        index: Face index.
        name: "+x" ... "-z" for boxes, "cap+z", "cap-z", "side0" ... for prisms.
        normal: Outward unit normal.
        up_axis: In-plane unit axis that is "up" in the face's texture (and in ``target.png``
            at yaw 0 for the target face).
        distance_m: Centre of mass to face plane [m] (resting on this face, the centre of mass
            is this high above the support).
        depth_m: How far the part reaches behind the centre of mass opposite this face [m]
            (with this face up, the centre of mass is this high above the support).
        size_m: Face canvas (width along ``up_axis x normal``, height along ``up_axis``) [m].
        polygon_m: Face corners [m], counter-clockwise seen from outside.
        symmetry_deg: Smallest in-plane rotation that maps the face (outline and paint) onto
            itself: 60, 90, 120, 180, or 360 when it has no rotational symmetry.
        look_alike: Faces of this part with the same look_alike number share design and size
            (WP1 repeats side faces on purpose).
        stable: The part rests stably on this face (face down).
        tip_angle_deg: Tilt needed to tip the part over an edge when resting on this face.
        design: Readable design label ("glyph:F").
    """

    index: int
    name: str
    normal: tuple[float, float, float]
    up_axis: tuple[float, float, float]
    distance_m: float
    depth_m: float
    size_m: tuple[float, float]
    polygon_m: tuple[tuple[float, float, float], ...]
    symmetry_deg: int
    look_alike: int
    stable: bool
    tip_angle_deg: float
    design: str

    @property
    def normal_array(self) -> NDArray[np.float64]:
        """The unit normal (re-normalised: the file stores 9 decimals)."""
        n = np.asarray(self.normal, dtype=np.float64)
        return n / np.linalg.norm(n)

    @property
    def up_array(self) -> NDArray[np.float64]:
        """The unit up axis, made exactly orthogonal to :attr:`normal_array`."""
        n = self.normal_array
        v = np.asarray(self.up_axis, dtype=np.float64)
        v = v - (v @ n) * n
        return v / np.linalg.norm(v)


@dataclass(frozen=True)
class PartMeta:
    """Ground truth of one generated part (``urdf/parts/<ID>/meta.json``).

    Attributes:
        part_id: "WP1.1" ... "WP3.7".
        part_class: "WP1", "WP2" or "WP3".
        shape: Shape parameters, e.g. ``{"kind": "box", "size_m": [...]}``.
        shape_kind: "box" or "prism".
        elongated: Longest edge at least 1.5 times the shortest.
        size_m: Axis-aligned bounding box of the part [m].
        mass_kg: [kg].
        density_kg_m3: [kg/m^3].
        volume_m3: [m^3].
        inertia_kg_m2: Inertia about the centre of mass, part axes [kg m^2].
        faces: Every face, in index order.
        target_face: Index of the target face (the face the cell must put on top).
        stable_faces: Faces the part rests stably on (face down), ascending.
        up_faces: Faces that are on top in some stable rest (the face opposite a stable face).
        seed: Generator seed.
        folder: The part's folder.
    """

    part_id: str
    part_class: str
    shape: dict
    shape_kind: str
    elongated: bool
    size_m: tuple[float, float, float]
    mass_kg: float
    density_kg_m3: float
    volume_m3: float
    inertia_kg_m2: tuple[tuple[float, float, float], ...]
    faces: tuple[FaceMeta, ...]
    target_face: int
    stable_faces: tuple[int, ...]
    up_faces: tuple[int, ...]
    seed: int
    folder: Path

    @property
    def target(self) -> FaceMeta:
        return self.faces[self.target_face]

    @property
    def urdf_path(self) -> Path:
        return self.folder / "part.urdf"

    @property
    def target_image_path(self) -> Path:
        return self.folder / "target.png"

    def normals(self) -> NDArray[np.float64]:
        """(F, 3) outward face normals in the part frame."""
        return np.array([f.normal_array for f in self.faces])

    def face_index(self, name: str) -> int:
        """Index of the face called ``name``."""
        for face in self.faces:
            if face.name == name:
                return face.index
        raise PartError(
            f"{self.part_id} has no face named this",
            value=name,
            choices=[f.name for f in self.faces],
        )

    def opposite_face(self, index: int) -> int | None:
        """The face whose normal is opposite face ``index``'s, or ``None`` (triangle sides)."""
        n = self.faces[index].normal_array
        for face in self.faces:
            if float(face.normal_array @ n) < -0.999:
                return face.index
        return None


def _tuple3(values) -> tuple[float, float, float]:
    return tuple(float(v) for v in values)


def read_part_meta(path: Path) -> PartMeta:
    """Load ``meta.json``; a missing or malformed file raises :class:`PartError` naming it."""
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError as error:
        raise PartError(
            "part meta file not found; run `cell parts generate`", value=str(path)
        ) from error
    except (OSError, json.JSONDecodeError) as error:
        raise PartError(f"cannot read part meta file: {error}", value=str(path)) from error
    try:
        if data.get("meta_version") != META_VERSION:
            raise PartError(
                f"{path}: unsupported meta_version",
                value=data.get("meta_version"),
                choices=[META_VERSION],
            )
        faces = tuple(
            FaceMeta(
                index=int(f["index"]),
                name=str(f["name"]),
                normal=_tuple3(f["normal"]),
                up_axis=_tuple3(f["up_axis"]),
                distance_m=float(f["distance_m"]),
                depth_m=float(f["depth_m"]),
                size_m=(float(f["size_m"][0]), float(f["size_m"][1])),
                polygon_m=tuple(_tuple3(v) for v in f["polygon_m"]),
                symmetry_deg=int(f["symmetry_deg"]),
                look_alike=int(f["look_alike"]),
                stable=bool(f["stable"]),
                tip_angle_deg=float(f["tip_angle_deg"]),
                design=str(f["design"]),
            )
            for f in data["faces"]
        )
        return PartMeta(
            part_id=str(data["id"]),
            part_class=str(data["class"]),
            shape=dict(data["shape"]),
            shape_kind=str(data["shape"]["kind"]),
            elongated=bool(data["elongated"]),
            size_m=_tuple3(data["size_m"]),
            mass_kg=float(data["mass_kg"]),
            density_kg_m3=float(data["density_kg_m3"]),
            volume_m3=float(data["volume_m3"]),
            inertia_kg_m2=tuple(_tuple3(row) for row in data["inertia_kg_m2"]),
            faces=faces,
            target_face=int(data["target_face"]),
            stable_faces=tuple(int(i) for i in data["stable_faces"]),
            up_faces=tuple(int(i) for i in data["up_faces"]),
            seed=int(data["seed"]),
            folder=Path(path).resolve().parent,
        )
    except (KeyError, TypeError, ValueError, IndexError) as error:
        if isinstance(error, PartError):
            raise
        raise PartError(f"{path}: malformed part meta ({error!r})", value=str(path)) from error
