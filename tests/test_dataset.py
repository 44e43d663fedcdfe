"""Dataset paths: archives unpacked into a cache, category folders, and clear errors."""

import io
import tarfile
from pathlib import Path

import pytest

from learning.exceptions import DatasetError, LearningError
from learning.openended.dataset import open_dataset


def _archive(folder: Path, category: str, views: int) -> Path:
    path = folder / f"{category}.tar.xz"
    with tarfile.open(path, "w:xz") as tar:
        for i in range(views, 0, -1):
            data = f"view {i}\n".encode()
            info = tarfile.TarInfo(f"{category}/{category}_{i}.pcd")
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    return path


def test_archives_unpack_into_the_cache_once(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    _archive(data, "mug", 12)
    _archive(data, "cup", 3)
    cache = tmp_path / "cache"
    index = open_dataset(data, cache=cache)
    assert index.categories == ("cup", "mug")
    assert len(index) == 15
    # natural order: mug_2 before mug_10
    names = [p.name for p in index.views[1]]
    assert names[:3] == ["mug_1.pcd", "mug_2.pcd", "mug_3.pcd"] and names[-1] == "mug_12.pcd"
    assert all(cache in p.parents for _, p in index.items())
    assert index.views[0][0].read_text() == "view 1\n"
    # second use reads the cache: unpacked files are not rewritten
    stamp = index.views[0][0].stat().st_mtime_ns
    again = open_dataset(data, cache=cache)
    assert again.views == index.views
    assert again.views[0][0].stat().st_mtime_ns == stamp
    small = index.subset(views_per_category=2, categories=1)
    assert small.categories == ("cup",) and len(small) == 2


def test_category_folders(tmp_path):
    for category in ("fork", "knife"):
        (tmp_path / category).mkdir()
        for i in range(3):
            (tmp_path / category / f"{category}_{i}.pcd").write_text("x")
    (tmp_path / "README.md").write_text("not a category")
    index = open_dataset(tmp_path)
    assert index.categories == ("fork", "knife")
    assert [len(v) for v in index.views] == [3, 3]


def test_folder_without_categories_names_it(tmp_path):
    (tmp_path / "notes.txt").write_text("nothing here")
    with pytest.raises(DatasetError, match="no categories found") as info:
        open_dataset(tmp_path)
    assert str(tmp_path) in str(info.value)
    assert isinstance(info.value, LearningError)
    assert info.value.path == tmp_path


def test_missing_path_and_file_instead_of_folder(tmp_path):
    with pytest.raises(DatasetError, match="no such dataset folder"):
        open_dataset(tmp_path / "absent")
    file = tmp_path / "a.pcd"
    file.write_text("x")
    with pytest.raises(DatasetError, match="must be a folder"):
        open_dataset(file)


def test_corrupt_archive_names_the_archive(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    good = _archive(data, "bowl", 4)
    bad = data / "plate.tar.xz"
    bad.write_bytes(good.read_bytes()[:40])  # truncated
    with pytest.raises(DatasetError, match="corrupt or truncated") as info:
        open_dataset(data, cache=tmp_path / "cache")
    assert str(bad) in str(info.value)
    # nothing half-unpacked is left to be trusted next time
    bad.write_bytes(b"not an archive at all")
    with pytest.raises(DatasetError, match="plate.tar.xz"):
        open_dataset(data, cache=tmp_path / "cache")


def test_archive_escaping_its_folder_is_refused(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    with tarfile.open(data / "evil.tar.xz", "w:xz") as tar:
        info = tarfile.TarInfo("../../escaped.pcd")
        info.size = 1
        tar.addfile(info, io.BytesIO(b"x"))
    with pytest.raises(DatasetError, match="evil.tar.xz"):
        open_dataset(data, cache=tmp_path / "cache")
    assert not (tmp_path / "escaped.pcd").exists()


def test_category_without_views(tmp_path):
    (tmp_path / "spoon").mkdir()
    (tmp_path / "spoon" / "spoon.txt").write_text("x")
    with pytest.raises(DatasetError, match="'spoon' has no .pcd views"):
        open_dataset(tmp_path)
