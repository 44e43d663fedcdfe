"""The faces of a part's estimated box, as the input station's cameras see them.

Where it sits: the cell's perception service describes camera 1's series (the top face) and
estimates the part's pose as an upright box; :func:`box_views` then reads every arrival view
(oblique cameras around the station, a camera below the belt) at rest, each segmented against
its own empty scene, and assigns each part pixel to the face of the estimated box it lies on
(its back-projected point in the estimated frame). Per face it keeps the colours of the camera
that saw it best, with each colour's centroid in the estimated frame, so a learner can say
which side of the part a colour is on (:class:`perception.base.BoxViews`).

Pixels near a frame's border cut (a part running off the image) or near the mask's rim (mixed
colours) are left out; a face seen by fewer than ``min_px`` pixels is not reported.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import cv2
import numpy as np

from perception.base import BOX_FACES, BoxFace, BoxViews, SurfaceColour
from perception.exceptions import NoObjectError
from perception.frames import RGBDFrame
from perception.quantize import GLOBAL_PALETTE, Palette
from perception.segmentation import Background, segment_series

__all__ = ["box_views", "face_of_points"]

ON_SURFACE = (0.6, 1.5)  # |normalised coordinate| of a point on the box surface: kept band
MIN_FACE_PX = 12


def face_of_points(p_part: np.ndarray, extents_xyz) -> tuple[np.ndarray, np.ndarray]:
    """Index into :data:`BOX_FACES` of the face each point (N, 3) in the estimated frame lies
    on (the largest coordinate relative to the half extents), and whether it lies near the box
    surface at all."""
    half = np.maximum(np.asarray(extents_xyz, float) / 2.0, 1e-3)
    q = p_part / half
    axis = np.argmax(np.abs(q), axis=1)
    value = q[np.arange(len(q)), axis]
    face = 2 * axis + (value < 0)
    a = np.abs(value)
    return face, (a > ON_SURFACE[0]) & (a < ON_SURFACE[1])


def box_views(
    series_by_view: Mapping[str, Sequence[RGBDFrame]],
    backgrounds: Mapping[str, Background | None],
    T_world_part: np.ndarray,
    extents_xyz,
    palette: Palette = GLOBAL_PALETTE,
    min_px: int = MIN_FACE_PX,
) -> BoxViews:
    """Colours of every face of the estimated box that some view shows (see the module).

    Args:
        series_by_view: Each camera's frames by name; the last frame (the part at rest, where
            the pose was estimated) is read.
        backgrounds: Each camera's empty scene by the same names; a view without one is skipped.
        T_world_part: (4, 4) the estimated box's pose (centre; z up).
        extents_xyz: The box's size along its axes [m].
        palette: The colour palette of the labels.
        min_px: Fewest pixels for a face to be reported.
    """
    T = np.asarray(T_world_part, float)
    best: dict[int, tuple[int, str, np.ndarray, np.ndarray, np.ndarray]] = {}
    for name, frames in series_by_view.items():
        if not frames or backgrounds.get(name) is None:
            continue
        try:
            view = segment_series([frames[-1]], backgrounds[name]).genuine_view
        except NoObjectError:
            continue
        mask = cv2.erode(view.mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        if view.cut_px:
            # The part runs off the image: pixels next to the cut are mixed or partial.
            mask[:3], mask[-3:], mask[:, :3], mask[:, -3:] = False, False, False, False
        if mask.sum() < min_px:
            continue
        rgb = cv2.medianBlur(view.rgb, 3)[mask].astype(float)
        p_part = (view.xyz_world[mask] - T[:3, 3]) @ T[:3, :3]
        face, on = face_of_points(p_part, extents_xyz)
        for f in range(len(BOX_FACES)):
            sel = on & (face == f)
            n = int(sel.sum())
            if n >= min_px and n > best.get(f, (0,))[0]:
                best[f] = (n, name, rgb[sel], p_part[sel], palette.labels(rgb[sel]))
    faces = []
    for f in sorted(best):
        n, name, rgb, pts, labels = best[f]
        colours = []
        for label in np.unique(labels):
            sel = labels == label
            share = float(sel.sum()) / n
            if share < 0.03:
                continue  # rim and speckle
            colours.append(SurfaceColour(
                int(label), share, tuple(float(v) for v in rgb[sel].mean(axis=0)),
                tuple(float(v) for v in pts[sel].mean(axis=0)),
            ))  # fmt: skip
        colours.sort(key=lambda c: -c.share)
        faces.append(BoxFace(BOX_FACES[f], name, n, tuple(colours)))
    return BoxViews(tuple(faces))
