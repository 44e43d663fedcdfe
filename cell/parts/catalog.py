"""The workpiece catalogue: the 20 parts of seed 000, Table II, as declarative specs.

Where it sits: the generator (:mod:`cell.parts.generator`) turns each :class:`PartSpec` into files
under ``urdf/parts/<ID>/``. Sizes and shapes are fixed here; the generator seed only permutes which
design goes on which non-target face and which glyphs are drawn, so every seed gives a valid
library (the target face stays unique by construction) and seed 0 is the committed one.

Classes (SPEC.md, "Workpieces"):
    WP1: small (3-4 cm) and nearly featureless: every face is plain or two-tone; only the target
        face is two-tone, the face opposite it is plain in the accent colour, and the remaining
        faces repeat the main colour.
    WP2: six boxes of almost the same size (4.4-4.6 x 3.9-4.1 x 3.4-3.6 cm) in one muted palette
        whose faces differ only in pattern orientation or a muted colour; each target carries the
        same tan mark at a different place, so targets look alike across parts.
    WP3: rich textures on every face (stripes, checkers, glyphs, gradients, rings, arrows, dots)
        in bold colours; the target is a rotationally asymmetric glyph.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cell.exceptions import PartError
from cell.parts.box import BoxShape
from cell.parts.prism import PrismShape
from cell.parts.shape import Shape
from cell.parts.textures import FaceDesign

__all__ = ["CLASSES", "PART_IDS", "PartSpec", "build_catalog"]

PART_IDS: tuple[str, ...] = (
    *(f"WP1.{i}" for i in range(1, 8)),
    *(f"WP2.{i}" for i in range(1, 7)),
    *(f"WP3.{i}" for i in range(1, 8)),
)
CLASSES = ("WP1", "WP2", "WP3")

# Palette (RGB). Every channel <= 205 (the controlled light scales colours by about 1.25), no
# black and no neutral grey (background, table and pedestal).
RED = (190, 45, 45)
BLUE = (45, 75, 190)
YELLOW = (205, 185, 45)
GREEN = (45, 150, 65)
ORANGE = (205, 115, 35)
PURPLE = (125, 55, 165)
CYAN = (45, 165, 185)
CREAM = (205, 195, 150)
PINK = (205, 95, 155)
LIME = (150, 195, 55)
NAVY = (35, 45, 120)
BROWN = (135, 85, 45)
TEAL = (35, 125, 120)
MAROON = (120, 30, 50)
SKY = (120, 170, 215)

# WP2's muted palette: one base, three pattern tones and the tan target mark.
WP2_BASE = (150, 175, 200)
WP2_TONES = ((95, 125, 175), (120, 160, 140), (170, 150, 190))
WP2_MARK = (205, 130, 70)

DENSITY = {"WP1": 1100.0, "WP2": 900.0, "WP3": 800.0}  # [kg/m^3] plastic-like


@dataclass(frozen=True)
class PartSpec:
    """One workpiece before generation.

    Attributes:
        part_id: "WP1.1" ... "WP3.7".
        part_class: "WP1", "WP2" or "WP3".
        shape: The solid.
        density: [kg/m^3].
        designs: One design per face, in face order.
        target_face: Index of the target face.
    """

    part_id: str
    part_class: str
    shape: Shape
    density: float
    designs: tuple[FaceDesign, ...]
    target_face: int

    def __post_init__(self) -> None:
        n = len(self.shape.faces())
        if len(self.designs) != n:
            raise PartError(f"{self.part_id}: needs {n} face designs", value=len(self.designs))
        if not 0 <= self.target_face < n:
            raise PartError(f"{self.part_id}: target face out of range", value=self.target_face)


def _tri(side: float, length: float) -> PrismShape:
    return PrismShape(3, side / math.sqrt(3.0), length)


def _plain(color) -> FaceDesign:
    return FaceDesign("plain", (color,))


def _wp1(part_id: str, shape: Shape, main, accent, target: int, design: FaceDesign) -> PartSpec:
    faces = shape.faces()
    opposite = int(np.argmin([f.normal @ faces[target].normal for f in faces]))
    designs = [_plain(main)] * len(faces)
    designs[target] = design
    if faces[opposite].normal @ faces[target].normal < -0.99:
        designs[opposite] = _plain(accent)
    return PartSpec(part_id, "WP1", shape, DENSITY["WP1"], tuple(designs), target)


def _wp1_parts() -> list[PartSpec]:
    return [
        _wp1("WP1.1", BoxShape((0.035, 0.035, 0.035)), RED, CREAM, 4,
             FaceDesign("band", (RED, CREAM), frac=0.3, where=0)),
        _wp1("WP1.2", BoxShape((0.030, 0.035, 0.040)), BLUE, YELLOW, 0,
             FaceDesign("corner", (BLUE, YELLOW), frac=0.32, where=0)),
        _wp1("WP1.3", BoxShape((0.032, 0.032, 0.032)), YELLOW, NAVY, 2,
             FaceDesign("split", (YELLOW, NAVY), frac=0.6, where=0)),
        _wp1("WP1.4", BoxShape((0.030, 0.030, 0.040)), GREEN, CREAM, 5,
             FaceDesign("band", (GREEN, CREAM), frac=0.3, where=1)),
        _wp1("WP1.5", _tri(0.042, 0.035), ORANGE, CREAM, 0,
             FaceDesign("band", (ORANGE, CREAM), frac=0.35, where=0)),
        _wp1("WP1.6", BoxShape((0.030, 0.035, 0.035)), PURPLE, LIME, 4,
             FaceDesign("split", (PURPLE, LIME), frac=0.5, where=1)),
        _wp1("WP1.7", BoxShape((0.035, 0.040, 0.030)), CYAN, RED, 3,
             FaceDesign("corner", (CYAN, RED), frac=0.35, where=2)),
    ]  # fmt: skip


def _wp2_parts(rng: np.random.Generator) -> list[PartSpec]:
    sizes = [
        (0.045, 0.040, 0.035),
        (0.046, 0.040, 0.035),
        (0.045, 0.041, 0.034),
        (0.044, 0.040, 0.036),
        (0.045, 0.039, 0.035),
        (0.046, 0.041, 0.036),
    ]
    t1, t2, t3 = WP2_TONES
    base = WP2_BASE
    pool = [
        _plain(base),
        FaceDesign("stripes", (base, t1), count=4, where=0),
        FaceDesign("stripes", (base, t1), count=4, where=1),
        FaceDesign("dots", (base, t2), count=2),
        FaceDesign("band", (base, t3), frac=0.3, where=3),
        FaceDesign("checker", (base, t2), count=2),
        FaceDesign("stripes", (base, t3), count=3, where=2),
    ]
    marks = [
        FaceDesign("corner", (base, WP2_MARK), frac=0.32, where=0),
        FaceDesign("corner", (base, WP2_MARK), frac=0.32, where=1),
        FaceDesign("corner", (base, WP2_MARK), frac=0.32, where=2),
        FaceDesign("band", (base, WP2_MARK), frac=0.25, where=0),
        FaceDesign("band", (base, WP2_MARK), frac=0.25, where=1),
        FaceDesign("corner", (base, WP2_MARK), frac=0.32, where=3),
    ]
    parts = []
    for i, size in enumerate(sizes):
        order = rng.permutation(len(pool))
        designs = [pool[j] for j in order[:6]]
        target = int(rng.integers(0, 6))
        under = designs[target]
        designs[target] = FaceDesign(under.kind, under.colors, under.text, under.count, under.frac,
                                     under.where, overlay=(marks[i],))  # fmt: skip
        parts.append(
            PartSpec(f"WP2.{i + 1}", "WP2", BoxShape(size), DENSITY["WP2"], tuple(designs), target)
        )
    return parts


_WP3_TRIPLES = (
    (SKY, NAVY, ORANGE),
    (YELLOW, RED, BLUE),
    (LIME, PURPLE, CREAM),
    (PINK, TEAL, YELLOW),
    (CREAM, GREEN, RED),
    (ORANGE, NAVY, LIME),
    (CYAN, MAROON, YELLOW),
    (BLUE, YELLOW, PINK),
    (RED, CREAM, TEAL),
    (GREEN, PINK, NAVY),
    (PURPLE, LIME, ORANGE),
    (BROWN, SKY, CREAM),
)
_WP3_GLYPHS = "FGJKLPRTYAE3479"  # none is symmetric under a half turn


def _wp3_design(kind: str, colors, rng: np.random.Generator, glyphs: list[str]) -> FaceDesign:
    if kind == "stripes":
        return FaceDesign(
            "stripes", colors, count=3 * int(rng.integers(1, 3)), where=int(rng.integers(0, 3))
        )
    if kind == "checker":
        return FaceDesign("checker", colors, count=3, where=int(rng.integers(0, 9)))
    if kind == "glyph":
        return FaceDesign("glyph", colors, text=glyphs.pop())
    if kind == "gradient":
        return FaceDesign("gradient", colors, where=int(rng.integers(0, 3)))
    if kind == "dots":
        return FaceDesign("dots", colors, count=2, where=int(rng.integers(0, 4)))
    if kind == "ring":
        return FaceDesign("ring", colors, where=int(rng.integers(0, 4)))
    return FaceDesign("arrow", colors, where=int(rng.integers(0, 4)))


def _wp3_parts(rng: np.random.Generator) -> list[PartSpec]:
    shapes_targets = [
        (BoxShape((0.050, 0.050, 0.050)), 4),
        (BoxShape((0.032, 0.032, 0.075)), 0),  # elongated
        (PrismShape(6, 0.030, 0.045), 3),  # hexagonal prism, target on a side
        (_tri(0.050, 0.060), 0),  # triangular prism, target on a cap
        (BoxShape((0.030, 0.045, 0.070)), 1),  # elongated
        (BoxShape((0.040, 0.050, 0.030)), 4),
        (BoxShape((0.045, 0.045, 0.040)), 3),
    ]
    kinds = ("stripes", "checker", "gradient", "ring", "dots", "arrow", "glyph", "stripes")
    # Glyphs and target colour triples are drawn once for the class, so no two WP3 targets share
    # a letter or a colour scheme: WP3 is the class that should be easy to tell apart.
    glyphs = [str(g) for g in rng.permutation(list(_WP3_GLYPHS))]
    target_triples = rng.permutation(len(_WP3_TRIPLES))[: len(shapes_targets)]
    parts = []
    for i, (shape, target) in enumerate(shapes_targets):
        n = len(shape.faces())
        own = int(target_triples[i])
        others = [j for j in rng.permutation(len(_WP3_TRIPLES)) if j != own][: n - 1]
        kind_order = [kinds[j] for j in rng.permutation(len(kinds))[:n]]
        designs = []
        for face in range(n):
            if face == target:
                designs.append(FaceDesign("glyph", _WP3_TRIPLES[own], text=glyphs.pop()))
            else:
                colors = _WP3_TRIPLES[int(others.pop())]
                designs.append(_wp3_design(kind_order[face], colors, rng, glyphs))
        parts.append(PartSpec(f"WP3.{i + 1}", "WP3", shape, DENSITY["WP3"], tuple(designs), target))
    return parts


def build_catalog(seed: int = 0) -> list[PartSpec]:
    """Every part spec, in :data:`PART_IDS` order, for generator seed ``seed``."""
    rng = np.random.default_rng(seed)
    parts = _wp1_parts() + _wp2_parts(rng) + _wp3_parts(rng)
    if tuple(p.part_id for p in parts) != PART_IDS:
        raise PartError("catalogue ids out of order", value=[p.part_id for p in parts])
    return parts
