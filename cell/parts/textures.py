"""Face textures of the workpieces: declarative designs painted into a per-part texture atlas.

Where it sits: :mod:`cell.parts.catalog` says which design goes on which face; this module paints
each design on an aspect-correct canvas (so glyphs and arrows are not stretched on the part), finds
the face's rotational symmetry from the painted pixels, and packs one 128 x 128 tile per face into
a 512 x 256 atlas PNG that the OBJ's UVs point into.

Design rules, chosen for perception at camera scale (a 3.5 cm face is about 45 px wide in a
160 x 160 render): large bold shapes, no detail finer than about 1/8 of a face; no pure black
(the unlit background) and no neutral grey (the table and the pedestal); every channel at most
about 205, because the controlled light multiplies texture colours by about 1.25 and would
otherwise clip distinct colours to the same white.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from cell.exceptions import PartError
from cell.parts.shape import FaceGeometry

__all__ = [
    "ATLAS_COLS",
    "ATLAS_ROWS",
    "DESIGN_KINDS",
    "FaceDesign",
    "TILE_PX",
    "face_canvas",
    "face_symmetry_deg",
    "pack_atlas",
    "tile_uv",
]

RGB = tuple[int, int, int]

TILE_PX = 128  # [px] one face tile in the atlas
ATLAS_COLS, ATLAS_ROWS = 4, 2  # up to 8 faces (a hexagonal prism) per atlas
_CANVAS_PX = 256  # [px] longer side of the supersampled, aspect-correct canvas
_UV_INSET_PX = 2.0  # [px] keep UVs off tile borders so sampling never bleeds into a neighbour


@dataclass(frozen=True)
class FaceDesign:
    """What one face looks like.

    Attributes:
        kind: One of :data:`DESIGN_KINDS`.
        colors: RGB colours; ``colors[0]`` is the background, the rest are the pattern's.
        text: The glyph for ``kind == "glyph"``.
        count: Number of stripes, checker cells per side, or dots per side.
        frac: Size of a band, corner or split as a fraction of the face.
        where: Which edge (0 top, 1 right, 2 bottom, 3 left), corner (0 top-left, clockwise),
            direction or cell the pattern refers to.
        overlay: Designs painted on top, without their background.
    """

    kind: str
    colors: tuple[RGB, ...]
    text: str = ""
    count: int = 0
    frac: float = 0.0
    where: int = 0
    overlay: tuple[FaceDesign, ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in _PAINTERS:
            raise PartError("unknown face design kind", value=self.kind, choices=DESIGN_KINDS)
        for color in self.colors:
            if len(color) != 3 or not all(0 <= c <= 255 for c in color):
                raise PartError("design colours must be RGB triples in 0..255", value=color)
        if len(self.colors) < _MIN_COLORS[self.kind]:
            raise PartError(
                f"design '{self.kind}' needs {_MIN_COLORS[self.kind]} colours", value=self.colors
            )

    def label(self) -> str:
        """A short readable name ("glyph:F+corner")."""
        name = f"{self.kind}:{self.text}" if self.text else self.kind
        return "+".join([name] + [layer.label() for layer in self.overlay])


Rect = tuple[int, int, int, int]  # x0, y0, x1, y1 [px], the area a pattern's features go into


def _fill(img: NDArray[np.uint8], color: RGB) -> None:
    img[:, :] = color


_SHIFT = 4  # sub-pixel bits for OpenCV drawing


def _circle(img, center, radius: float, color: RGB, thickness: int = -1) -> None:
    """A circle at a continuous position (pixel edges at integers, as the canvas rect), drawn
    with sub-pixel accuracy so that mirrored layouts stay exactly mirrored."""
    k = 1 << _SHIFT
    c = (int(round((center[0] - 0.5) * k)), int(round((center[1] - 0.5) * k)))
    cv2.circle(img, c, int(round(radius * k)), color, thickness, cv2.LINE_8, _SHIFT)


def _paint_plain(img, rect, d: FaceDesign, fill: bool) -> None:
    if fill:
        _fill(img, d.colors[0])


def _paint_band(img, rect, d: FaceDesign, fill: bool) -> None:
    if fill:
        _fill(img, d.colors[0])
    h, w = img.shape[:2]
    x0, y0, x1, y1 = rect
    bw, bh = int(round(d.frac * (x1 - x0))), int(round(d.frac * (y1 - y0)))
    box = {
        0: (0, 0, w, y0 + bh),
        1: (x1 - bw, 0, w, h),
        2: (0, y1 - bh, w, h),
        3: (0, 0, x0 + bw, h),
    }
    a, b, c, e = box[d.where % 4]
    img[b:e, a:c] = d.colors[1]


def _paint_corner(img, rect, d: FaceDesign, fill: bool) -> None:
    if fill:
        _fill(img, d.colors[0])
    h, w = img.shape[:2]
    x0, y0, x1, y1 = rect
    # The half-plane cut off by the line through the two points at `frac` of the way along the
    # edges from the corner; it reaches the canvas corner, so polygon faces show it at their edge.
    legx, legy = 2.0 * d.frac * (x1 - x0), 2.0 * d.frac * (y1 - y0)
    cx, cy, sx, sy = [(x0, y0, 1, 1), (x1, y0, -1, 1), (x1, y1, -1, -1), (x0, y1, 1, -1)][
        d.where % 4
    ]
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64) + 0.5  # pixel centres
    inside = (xx - cx) * sx / legx + (yy - cy) * sy / legy < 1.0
    img[inside] = d.colors[1]


def _paint_split(img, rect, d: FaceDesign, fill: bool) -> None:
    if fill:
        _fill(img, d.colors[0])
    x0, y0, x1, y1 = rect
    if d.where % 2 == 0:  # vertical split: colors[1] on the right
        img[:, int(round(x0 + d.frac * (x1 - x0))) :] = d.colors[1]
    else:  # horizontal split: colors[1] at the bottom
        img[int(round(y0 + d.frac * (y1 - y0))) :, :] = d.colors[1]


def _paint_stripes(img, rect, d: FaceDesign, fill: bool) -> None:
    h, w = img.shape[:2]
    n, palette = max(d.count, 2), d.colors
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64) + 0.5  # pixel centres
    x0, y0, x1, y1 = rect
    if d.where == 0:  # horizontal bands, first colour at the top
        coord = (yy - y0) / (y1 - y0)
    elif d.where == 1:  # vertical bands, first colour at the left
        coord = (xx - x0) / (x1 - x0)
    else:  # diagonal bands
        coord = ((xx - x0) / (x1 - x0) + (yy - y0) / (y1 - y0)) / 2.0
    band = np.clip(np.floor(coord * n), 0, n - 1).astype(int)
    for i in range(n):
        color = palette[i % len(palette)]
        if fill or i % len(palette) != 0:
            img[band == i] = color


def _paint_checker(img, rect, d: FaceDesign, fill: bool) -> None:
    if fill:
        _fill(img, d.colors[0])
    n = max(d.count, 2)
    x0, y0, x1, y1 = rect
    for r in range(n):
        for c in range(n):
            color = d.colors[(r + c) % 2]
            if len(d.colors) > 2 and r * n + c == d.where:
                color = d.colors[2]
            a, b = int(round(x0 + c * (x1 - x0) / n)), int(round(x0 + (c + 1) * (x1 - x0) / n))
            e, f = int(round(y0 + r * (y1 - y0) / n)), int(round(y0 + (r + 1) * (y1 - y0) / n))
            img[e:f, a:b] = color


def _paint_glyph(img, rect, d: FaceDesign, fill: bool) -> None:
    if fill:
        _fill(img, d.colors[0])
    x0, y0, x1, y1 = rect
    size = min(x1 - x0, y1 - y0)
    font = cv2.FONT_HERSHEY_SIMPLEX
    thickness = max(2, int(round(0.12 * size)))
    # Scale the glyph so that its inked box, stroke width included, spans about 70% of the face.
    (tw, th), _ = cv2.getTextSize(d.text, font, 1.0, 1)
    scale = 0.7 * size / max(tw + thickness, th + thickness)
    (tw, th), _ = cv2.getTextSize(d.text, font, scale, thickness)
    cx, cy = (x0 + x1) / 2.0, (y0 + y1) / 2.0 - (0.06 * size if len(d.colors) > 2 else 0.0)
    origin = (int(round(cx - tw / 2.0)), int(round(cy + th / 2.0)))
    cv2.putText(img, d.text, origin, font, scale, d.colors[1], thickness, cv2.LINE_8)
    if len(d.colors) > 2:  # a bar under the glyph in a third colour
        top = int(round(cy + th / 2.0 + thickness / 2.0 + 0.05 * size))
        left, right = int(round(cx - 0.3 * size)), int(round(cx + 0.3 * size))
        img[top : top + int(round(0.09 * size)), left:right] = d.colors[2]


def _paint_arrow(img, rect, d: FaceDesign, fill: bool) -> None:
    if fill:
        _fill(img, d.colors[0])
    x0, y0, x1, y1 = rect
    w, h = x1 - x0, y1 - y0
    # An arrow pointing to edge `where` (0 up), drawn in unit coordinates then rotated.
    unit = np.array(
        [
            [0.0, -0.42],
            [0.34, -0.02],
            [0.13, -0.02],
            [0.13, 0.4],
            [-0.13, 0.4],
            [-0.13, -0.02],
            [-0.34, -0.02],
        ]
    )
    angle = math.pi / 2.0 * (d.where % 4)
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    pts = unit @ rot.T * np.array([w, h]) + np.array([(x0 + x1) / 2.0, (y0 + y1) / 2.0])
    cv2.fillPoly(img, [np.round(pts).astype(np.int32)], d.colors[1])
    if len(d.colors) > 2:  # a disc near the tail, off-centre
        tail = np.array([0.3, 0.3]) @ rot.T * np.array([w, h]) + np.array(
            [(x0 + x1) / 2.0, (y0 + y1) / 2.0]
        )
        _circle(img, tail, 0.12 * min(w, h), d.colors[2])


def _paint_gradient(img, rect, d: FaceDesign, fill: bool) -> None:
    h, w = img.shape[:2]
    x0, y0, x1, y1 = rect
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64) + 0.5  # pixel centres
    if d.where == 0:
        s = (yy - y0) / (y1 - y0)
    elif d.where == 1:
        s = (xx - x0) / (x1 - x0)
    else:
        s = ((xx - x0) / (x1 - x0) + (yy - y0) / (y1 - y0)) / 2.0
    s = np.clip(s, 0.0, 1.0)[..., None]
    a, b = np.array(d.colors[0], float), np.array(d.colors[1], float)
    img[:, :] = np.round((1.0 - s) * a + s * b).astype(np.uint8)
    if len(d.colors) > 2:  # a bold bar across the first quarter
        if d.where == 1:
            img[:, int(x0 + 0.18 * (x1 - x0)) : int(x0 + 0.34 * (x1 - x0))] = d.colors[2]
        else:
            img[int(y0 + 0.18 * (y1 - y0)) : int(y0 + 0.34 * (y1 - y0)), :] = d.colors[2]


def _paint_dots(img, rect, d: FaceDesign, fill: bool) -> None:
    if fill:
        _fill(img, d.colors[0])
    n = max(d.count, 1)
    x0, y0, x1, y1 = rect
    radius = 0.3 * min(x1 - x0, y1 - y0) / n
    for r in range(n):
        for c in range(n):
            color = d.colors[2] if len(d.colors) > 2 and r * n + c == d.where else d.colors[1]
            center = (x0 + (c + 0.5) * (x1 - x0) / n, y0 + (r + 0.5) * (y1 - y0) / n)
            _circle(img, center, radius, color)


def _paint_ring(img, rect, d: FaceDesign, fill: bool) -> None:
    if fill:
        _fill(img, d.colors[0])
    x0, y0, x1, y1 = rect
    size = min(x1 - x0, y1 - y0)
    offsets = [(-1, -1), (1, -1), (1, 1), (-1, 1)]
    ox, oy = offsets[d.where % 4]
    center = ((x0 + x1) / 2 + ox * 0.17 * (x1 - x0), (y0 + y1) / 2 + oy * 0.17 * (y1 - y0))
    _circle(img, center, 0.3 * size, d.colors[1], int(round(0.12 * size)))
    if len(d.colors) > 2:
        _circle(img, center, 0.12 * size, d.colors[2])


_PAINTERS: dict[str, Callable[..., None]] = {
    "plain": _paint_plain,
    "band": _paint_band,
    "corner": _paint_corner,
    "split": _paint_split,
    "stripes": _paint_stripes,
    "checker": _paint_checker,
    "glyph": _paint_glyph,
    "arrow": _paint_arrow,
    "gradient": _paint_gradient,
    "dots": _paint_dots,
    "ring": _paint_ring,
}
_MIN_COLORS = {k: 1 if k == "plain" else 2 for k in _PAINTERS}
DESIGN_KINDS = tuple(_PAINTERS)


def _canvas_px(face: FaceGeometry) -> tuple[int, int]:
    width, height = face.canvas_size
    scale = _CANVAS_PX / max(width, height)
    return int(round(width * scale)), int(round(height * scale))


def _polygon_px(face: FaceGeometry, size_px: tuple[int, int]) -> NDArray[np.float64]:
    w, h = size_px
    return np.array([[s * w, t * h] for s, t in (face.uv(v) for v in face.polygon)])


def _feature_rect(face: FaceGeometry, size_px: tuple[int, int]) -> Rect:
    """Where the pattern's features go: the whole canvas of a rectangle, else the square
    inscribed in the polygon's incircle (so glyphs on a triangle cap stay on the cap)."""
    w, h = size_px
    if len(face.polygon) == 4:
        return 0, 0, w, h
    inradius_px = face.edge_distance() / face.canvas_size[0] * w
    half = inradius_px * 0.92
    return (
        int(round(w / 2 - half)),
        int(round(h / 2 - half)),
        int(round(w / 2 + half)),
        int(round(h / 2 + half)),
    )


def face_canvas(
    face: FaceGeometry, design: FaceDesign
) -> tuple[NDArray[np.uint8], NDArray[np.bool_]]:
    """Paint ``design`` on ``face`` at true aspect ratio.

    Returns:
        The RGB canvas (uint8, H x W x 3; row 0 is the face's "up" edge) and the mask of the
        pixels inside the face polygon.
    """
    size = _canvas_px(face)
    img = np.zeros((size[1], size[0], 3), np.uint8)
    rect = _feature_rect(face, size)
    _PAINTERS[design.kind](img, rect, design, True)
    for layer in design.overlay:
        _PAINTERS[layer.kind](img, rect, layer, False)
    mask = np.zeros((size[1], size[0]), np.uint8)
    cv2.fillPoly(mask, [np.round(_polygon_px(face, size)).astype(np.int32)], 1)
    return img, mask.astype(bool)


def _candidate_angles(face: FaceGeometry) -> list[int]:
    """Rotations that map the face polygon onto itself, smallest first [deg]."""
    k = len(face.polygon)
    if k == 4:
        width, height = face.canvas_size
        return [90, 180] if math.isclose(width, height, rel_tol=1e-9) else [180]
    return [a for a in range(360 // k, 360, 360 // k) if 360 % a == 0]


def face_symmetry_deg(face: FaceGeometry, design: FaceDesign) -> int:
    """Smallest in-plane rotation that leaves the painted face unchanged [deg]; 360 means none.

    The face (polygon and paint) is rotated about its centre by each angle that maps the polygon
    onto itself. Both versions are shrunk to camera scale (48 px on the longer side, where
    one-pixel rasterisation offsets of the 256 px canvas vanish) and the face counts as symmetric
    when, inside the polygon eroded by 2 px, at most 2% of the pixels differ by more than 16
    levels in some channel.
    """
    img, mask = face_canvas(face, design)
    h, w = mask.shape
    for angle in _candidate_angles(face):
        if angle in (90, 180) and len(face.polygon) == 4:
            rotated = np.rot90(img, k=angle // 90)  # exact for rectangles
        else:
            M = cv2.getRotationMatrix2D(((w - 1) / 2.0, (h - 1) / 2.0), float(angle), 1.0)
            rotated = cv2.warpAffine(img, M, (w, h), flags=cv2.INTER_NEAREST)
        scale = _SYMMETRY_PX / max(w, h)
        size = (max(1, int(round(w * scale))), max(1, int(round(h * scale))))
        a = cv2.resize(img, size, interpolation=cv2.INTER_AREA).astype(int)
        b = cv2.resize(rotated, size, interpolation=cv2.INTER_AREA).astype(int)
        small = cv2.resize(mask.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST)
        inner = cv2.erode(small, np.ones((5, 5), np.uint8)).astype(bool)
        diff = np.abs(a - b).max(axis=2)
        if np.mean(diff[inner] > 16) <= 0.02:
            return angle
    return 360


_SYMMETRY_PX = 48  # [px] about a face's width in camera 1 and camera 2 images


def tile_uv(tile_index: int, s: float, t: float) -> tuple[float, float]:
    """Atlas texture coordinate (OBJ ``vt``, v up) of canvas point (s right, t down) on a tile."""
    col, row = tile_index % ATLAS_COLS, tile_index // ATLAS_COLS
    inset = _UV_INSET_PX / TILE_PX
    s = inset + s * (1.0 - 2.0 * inset)
    t = inset + t * (1.0 - 2.0 * inset)
    return (col + s) / ATLAS_COLS, 1.0 - (row + t) / ATLAS_ROWS


def pack_atlas(faces: list[FaceGeometry], designs: list[FaceDesign]) -> NDArray[np.uint8]:
    """The RGB texture atlas: tile ``i`` (row-major, 4 x 2) is face ``i`` resampled to 128 px."""
    if len(faces) > ATLAS_COLS * ATLAS_ROWS:
        raise PartError("too many faces for one texture atlas", value=len(faces))
    atlas = np.full((ATLAS_ROWS * TILE_PX, ATLAS_COLS * TILE_PX, 3), 128, np.uint8)
    for face, design in zip(faces, designs, strict=True):
        img, _ = face_canvas(face, design)
        tile = cv2.resize(img, (TILE_PX, TILE_PX), interpolation=cv2.INTER_AREA)
        col, row = face.index % ATLAS_COLS, face.index // ATLAS_COLS
        atlas[row * TILE_PX : (row + 1) * TILE_PX, col * TILE_PX : (col + 1) * TILE_PX] = tile
    return atlas
