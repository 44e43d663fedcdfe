"""The contact sheet: every face of every part in one PNG (``cell parts sheet``).

Rows are parts, columns are faces (in face-index order), each rendered by camera 2 under the
controlled light with that face up on the pedestal at yaw 0 and cropped around the part. The target
face is framed in magenta. Each cell is labelled with the face name and its symmetry; a cell for a
face the part can never show on top in a stable rest (a triangular prism's sides) is marked
"never up".
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from cell.exceptions import PartError
from cell.parts.meta import PartMeta
from cell.parts.stage import PartStage

__all__ = ["contact_sheet", "write_contact_sheet"]

_CELL = 120  # [px] crop of a 160 x 160 camera-2 frame around the part
_LABEL_W = 64  # [px] row label column
_HEADER_H = 18  # [px]
_FRAME_BGR = (255, 0, 255)


def contact_sheet(metas: Iterable[PartMeta], stage: PartStage) -> NDArray[np.uint8]:
    """The sheet as an RGB image."""
    metas = list(metas)
    if not metas:
        raise PartError("contact sheet needs at least one part")
    cols = max(len(m.faces) for m in metas)
    sheet = np.full(
        (_HEADER_H + len(metas) * (_CELL + 14), _LABEL_W + cols * _CELL, 3), 235, np.uint8
    )
    font = cv2.FONT_HERSHEY_SIMPLEX
    for c in range(cols):
        cv2.putText(sheet, f"face {c}", (_LABEL_W + c * _CELL + 36, 13), font, 0.4, (0, 0, 0), 1)
    for r, meta in enumerate(metas):
        y0 = _HEADER_H + r * (_CELL + 14)
        cv2.putText(sheet, meta.part_id, (4, y0 + _CELL // 2), font, 0.5, (0, 0, 0), 1)
        cv2.putText(sheet, meta.shape_kind, (4, y0 + _CELL // 2 + 16), font, 0.35, (60, 60, 60), 1)
        for face in meta.faces:
            frame = stage.render_face(meta, face.index, 0.0)
            h, w = frame.rgb.shape[:2]
            top, left = (h - _CELL) // 2, (w - _CELL) // 2
            crop = frame.rgb[top : top + _CELL, left : left + _CELL].copy()
            if face.index == meta.target_face:
                cv2.rectangle(crop, (1, 1), (_CELL - 2, _CELL - 2), _FRAME_BGR[::-1], 3)
            x0 = _LABEL_W + face.index * _CELL
            sheet[y0 : y0 + _CELL, x0 : x0 + _CELL] = crop
            sym = "none" if face.symmetry_deg == 360 else f"{face.symmetry_deg}deg"
            text = f"{face.name} sym {sym}"
            if face.index not in meta.up_faces:
                text = f"{face.name} never up"
            cv2.putText(sheet, text, (x0 + 3, y0 + _CELL + 11), font, 0.33, (0, 0, 0), 1)
    return sheet


def write_contact_sheet(out: str | Path, ids: Iterable[str] | None = None) -> Path:
    """Render the sheet of ``ids`` (default all parts) to the PNG file ``out``."""
    from cell.parts import PART_IDS, load_part_meta
    from cell.parts.generator import check_ids
    from cell.parts.writer import write_png

    path = Path(out)
    if path.suffix.lower() != ".png":
        raise PartError("contact sheet output must be a .png file", value=str(path))
    if path.is_dir():
        raise PartError("contact sheet output is a folder, not a file", value=str(path))
    if not path.parent.is_dir():
        raise PartError("contact sheet output folder does not exist", value=str(path.parent))
    wanted = check_ids(ids) if ids is not None else list(PART_IDS)
    with PartStage() as stage:
        sheet = contact_sheet([load_part_meta(i) for i in wanted], stage)
    write_png(path, sheet)
    return path
