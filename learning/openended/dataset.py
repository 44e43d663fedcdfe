"""Dataset paths for open-ended learning: which view files belong to which category.

Where it sits: the experiments (``cell experiment offline`` / ``open-ended``) turn a dataset path
into a :class:`ViewIndex` here, then read each view with perception's PCD reader and describe it.
Nothing here reads a point cloud; it only finds the files.

A dataset path is either

* a folder of ``CATEGORY.tar.xz`` (or ``.tar.gz``, ``.tar``) archives, each holding
  ``CATEGORY/CATEGORY_N.pcd`` (the layout of ``datasets/restaurant``), unpacked at first use
  into a cache folder (default ``~/.cache/robot-cell/datasets``), or
* a folder of category folders, each holding ``*.pcd`` views.

The category of a view is the name of its folder (or archive). Anything else gets a
:class:`~learning.exceptions.DatasetError` that names the path.
"""

from __future__ import annotations

import hashlib
import lzma
import os
import re
import shutil
import tarfile
import tempfile
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

from learning.exceptions import DatasetError

__all__ = ["ARCHIVE_SUFFIXES", "DEFAULT_CACHE", "ViewIndex", "open_dataset"]

ARCHIVE_SUFFIXES = (".tar.xz", ".tar.gz", ".tgz", ".tar")
VIEW_SUFFIX = ".pcd"
DEFAULT_CACHE = Path("~/.cache/robot-cell/datasets")
_DONE = ".unpacked"  # marker written last, so a half-unpacked archive is never trusted


class ViewIndex(NamedTuple):
    """The views of a dataset, grouped by category.

    Attributes:
        root: The dataset path as given (a folder of archives or of category folders).
        categories: Category names, sorted.
        views: For each category (same order), its view files, in natural order
            (``mug_2.pcd`` before ``mug_10.pcd``).
    """

    root: Path
    categories: tuple[str, ...]
    views: tuple[tuple[Path, ...], ...]

    def __len__(self) -> int:
        return sum(len(v) for v in self.views)

    def items(self) -> Iterator[tuple[str, Path]]:
        """(category, view path) pairs, category by category."""
        for category, files in zip(self.categories, self.views, strict=True):
            for path in files:
                yield category, path

    def subset(self, views_per_category: int | None = None, categories: int | None = None):
        """The first ``categories`` categories with their first ``views_per_category`` views."""
        cats = self.categories[:categories]
        views = tuple(v[:views_per_category] for v in self.views[: len(cats)])
        return ViewIndex(self.root, cats, views)


def _natural_key(path: Path) -> list:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name)]


def _archive_category(path: Path) -> str | None:
    for suffix in ARCHIVE_SUFFIXES:
        if path.name.endswith(suffix):
            return path.name[: -len(suffix)]
    return None


def _unpack(archive: Path, target: Path) -> None:
    """Unpack ``archive`` into ``target`` atomically (temp folder, then rename)."""
    target.parent.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        with tarfile.open(archive) as tar:
            # The "data" filter refuses absolute paths, links out of the tree and devices.
            tar.extractall(scratch, filter="data")
        (scratch / _DONE).write_text(str(archive))
        try:
            os.replace(scratch, target)
        except OSError:
            if not (target / _DONE).exists():  # another process won the race if it is done
                raise
    except (tarfile.TarError, lzma.LZMAError, zlib.error, EOFError, OSError) as error:
        raise DatasetError(
            f"cannot unpack the archive ({type(error).__name__}: {error}); it is corrupt or "
            "truncated",
            archive,
        ) from None
    finally:
        if scratch.exists():
            shutil.rmtree(scratch, ignore_errors=True)


def _cache_folder(root: Path, cache: Path) -> Path:
    # One folder per dataset location; archives are re-unpacked if they change (size, mtime).
    digest = hashlib.sha1(str(root.resolve()).encode()).hexdigest()[:10]
    return cache.expanduser() / f"{root.resolve().name}-{digest}"


def _views_in(folder: Path) -> tuple[Path, ...]:
    return tuple(sorted(folder.rglob(f"*{VIEW_SUFFIX}"), key=_natural_key))


def open_dataset(path: str | Path, cache: str | Path | None = None) -> ViewIndex:
    """Find the categories and views of a dataset folder, unpacking archives into ``cache``.

    Args:
        path: A folder of ``CATEGORY.tar.xz`` archives or of category folders.
        cache: Where archives are unpacked (default ``~/.cache/robot-cell/datasets``).

    Raises:
        DatasetError: ``path`` is missing or not a folder, holds no categories, an archive is
            corrupt, or a category has no ``.pcd`` views. The message names the path.
    """
    root = Path(path).expanduser()
    if not root.exists():
        raise DatasetError("no such dataset folder", root)
    if not root.is_dir():
        raise DatasetError(
            "a dataset must be a folder of CATEGORY.tar.xz or category folders", root
        )
    archives = sorted(
        (p for p in root.iterdir() if p.is_file() and _archive_category(p)), key=_natural_key
    )
    folders = {}
    if archives:
        unpacked = _cache_folder(root, Path(cache) if cache is not None else DEFAULT_CACHE)
        for archive in archives:
            category = _archive_category(archive)
            stat = archive.stat()
            target = unpacked / f"{category}-{stat.st_size}-{int(stat.st_mtime)}"
            if not (target / _DONE).exists():
                _unpack(archive, target)
            folders[category] = (target, archive)
    else:
        for sub in sorted(root.iterdir(), key=_natural_key):
            if sub.is_dir() and not sub.name.startswith("."):
                folders[sub.name] = (sub, sub)
    if not folders:
        raise DatasetError(
            "no categories found: expected CATEGORY.tar.xz archives or CATEGORY/ folders of "
            f"{VIEW_SUFFIX} views",
            root,
        )
    categories, views = [], []
    for category in sorted(folders):
        folder, origin = folders[category]
        files = _views_in(folder)
        if not files:
            raise DatasetError(f"category {category!r} has no {VIEW_SUFFIX} views", origin)
        categories.append(category)
        views.append(files)
    return ViewIndex(root, tuple(categories), tuple(views))
