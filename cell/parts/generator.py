"""The deterministic workpiece generator behind ``cell parts generate``.

catalogue spec -> mesh, texture atlas, URDF, meta.json (:mod:`cell.parts.writer`) -> load the URDF
on the place pedestal with the target face up at yaw 0 -> camera 2, controlled light ->
``target.png``.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from cell.exceptions import PartError
from cell.layout import CellConfig
from cell.parts.catalog import PART_IDS, build_catalog
from cell.parts.meta import read_part_meta
from cell.parts.stage import PartStage
from cell.parts.writer import write_part_files, write_png

__all__ = ["check_ids", "check_output_folder", "generate_parts"]


def check_ids(ids: Iterable[str] | None) -> list[str]:
    """The requested part ids in catalogue order; unknown ids raise :class:`PartError`."""
    if ids is None:
        return list(PART_IDS)
    wanted = list(ids)
    for part_id in wanted:
        if part_id not in PART_IDS:
            raise PartError("unknown part id", value=part_id, choices=PART_IDS)
    return [i for i in PART_IDS if i in wanted]


def check_output_folder(out: str | Path) -> Path:
    """Create ``out`` if needed; raise :class:`PartError` when it cannot hold the parts."""
    folder = Path(out)
    if folder.exists() and not folder.is_dir():
        raise PartError("output folder is an existing file, not a folder", value=str(folder))
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise PartError(
            f"cannot create output folder ({error.strerror})", value=str(folder)
        ) from error
    if not os.access(folder, os.W_OK | os.X_OK):
        raise PartError("output folder is not writable", value=str(folder))
    return folder


def generate_parts(
    out: str | Path | None = None,
    seed: int = 0,
    ids: Iterable[str] | None = None,
    config: CellConfig | None = None,
) -> list[Path]:
    """Generate part folders ``out/<ID>/``; returns the folders written.

    Args:
        out: Output folder (default: the committed library, ``urdf/parts``).
        seed: Generator seed (0 is the committed library).
        ids: Part ids to generate (default: all of :data:`PART_IDS`).
        config: Cell layout for camera 2 and the pedestal (default ``urdf/cell.toml``).
    """
    from cell.parts import parts_dir

    wanted = check_ids(ids)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise PartError("seed must be a non-negative integer", value=seed)
    root = check_output_folder(parts_dir() if out is None else out)
    specs = [s for s in build_catalog(seed) if s.part_id in wanted]
    written = []
    with PartStage(config) as stage:
        for spec in specs:
            folder = root / spec.part_id
            if folder.exists() and not folder.is_dir():
                raise PartError("part folder path is an existing file", value=str(folder))
            try:
                write_part_files(spec, folder, seed)
            except OSError as error:
                raise PartError(
                    f"cannot write part files ({error.strerror})", value=str(folder)
                ) from error
            meta = read_part_meta(folder / "meta.json")
            frame = stage.render_face(meta, meta.target_face, 0.0)
            write_png(folder / "target.png", frame.rgb)
            written.append(folder)
    if ids is None:
        (root / "README.md").write_text(
            library_readme([read_part_meta(f / "meta.json") for f in written], seed)
        )
    from cell.parts import _load_cached

    _load_cached.cache_clear()  # meta files may have changed under the cache
    return written


def library_readme(metas: list, seed: int) -> str:
    """``urdf/parts/README.md``: the library at a glance (written with every full generation)."""
    lines = [
        "# Workpiece library (generated)",
        "",
        f"Written by `cell parts generate` (seed {seed}); do not edit. See `cell/parts/` for the",
        "design rules and `cell parts sheet --out FILE.png` for a picture of every face.",
        "Each folder holds `part.urdf`, `part.obj` + `part.mtl` + `texture.png` (one 128 px tile",
        "per face), `target.png` (camera 2, controlled light, target face up at yaw 0) and",
        "`meta.json` (ground truth for scoring only).",
        "",
        "| id | class | shape | size [cm] | mass [g] | faces | stable faces | target face |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for m in metas:
        shape = m.shape_kind
        if shape == "prism":
            shape = {3: "triangular prism", 6: "hexagonal prism"}.get(m.shape["sides"], "prism")
        elif m.elongated:
            shape = "elongated box"
        size = " x ".join(f"{100 * v:.1f}" for v in m.size_m)
        target = m.target
        lines.append(
            f"| {m.part_id} | {m.part_class} | {shape} | {size} | {1000 * m.mass_kg:.1f} | "
            f"{len(m.faces)} | {len(m.stable_faces)} | {target.name} ({target.design}) |"
        )
    return "\n".join(lines) + "\n"
