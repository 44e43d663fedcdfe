"""The cell layout loader: the real file loads; bad files name file, field, value and choices."""

from pathlib import Path

import numpy as np
import pytest

from cell.exceptions import CellConfigError
from cell.layout import DEFAULT_CELL_CONFIG, load_cell_config
from kinematics.exceptions import ConfigError


def test_default_layout_loads():
    config = load_cell_config()
    # Camera 1's arrival views: obliques that see the sides and a camera below the belt.
    assert [v.below_belt for v in config.arrival_views].count(True) == 1
    assert all(v.frames <= config.camera1_frames for v in config.arrival_views)
    assert config.camera1.width > 0
    assert config.place.top_z > 0.05
    # Camera pose is a rigid transform looking down at its target.
    T = config.camera1.T_world_camera
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    assert T[2, 2] < -0.99


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "cell.toml"
    path.write_text(text)
    return path


def test_malformed_toml(tmp_path):
    with pytest.raises(CellConfigError, match="malformed TOML"):
        load_cell_config(_write(tmp_path, "[arm\n"))


def test_unknown_lighting_names_choices(tmp_path):
    text = DEFAULT_CELL_CONFIG.read_text().replace('mode = "uncontrolled"', 'mode = "dim"')
    with pytest.raises(ConfigError) as info:
        load_cell_config(_write(tmp_path, text))
    assert info.value.field == "lighting.mode"
    assert info.value.value == "dim"
    assert "controlled" in info.value.choices
    assert str(tmp_path) in str(info.value)


def test_missing_section(tmp_path):
    text = DEFAULT_CELL_CONFIG.read_text().replace("[camera2]", "[camera_two]")
    with pytest.raises(CellConfigError, match="camera_two"):
        load_cell_config(_write(tmp_path, text))


def test_missing_file(tmp_path):
    with pytest.raises(CellConfigError, match="does not exist"):
        load_cell_config(tmp_path / "nope.toml")


_VIEWS = """
[arrival_views.side]
eye_xyz = [0.45, -0.51, 0.19]
target_xyz = [0.45, -0.30, 0.04]
up_xyz = [0.0, 0.0, 1.0]
fov_deg = 25.0
width = 160
height = 160
near = 0.05
far = 1.0
frames = 3

[arrival_views.under]
eye_xyz = [0.45, -0.30, -0.26]
target_xyz = [0.45, -0.30, 0.02]
up_xyz = [1.0, 0.0, 0.0]
fov_deg = 25.0
width = 160
height = 160
near = 0.05
far = 1.0
frames = 1
below_belt = true
"""


def _without_views(text: str) -> str:
    # The shipped file carries its own arrival views: the tests write theirs.
    kept, skipping = [], False
    for line in text.splitlines():
        if line.startswith("["):
            skipping = line.startswith("[arrival_views.")
        if not skipping:
            kept.append(line)
    return "\n".join(kept) + "\n"


def test_arrival_views_load_in_order(tmp_path):
    text = _without_views(DEFAULT_CELL_CONFIG.read_text()) + _VIEWS
    config = load_cell_config(_write(tmp_path, text))
    names = [v.spec.name for v in config.arrival_views]
    assert names == ["side", "under"]
    side, under = config.arrival_views
    assert (side.frames, side.below_belt) == (3, False)
    assert (under.frames, under.below_belt) == (1, True)
    # The under-belt camera looks up.
    assert under.spec.T_world_camera[2, 2] > 0.99


@pytest.mark.parametrize(
    "old, new, field",
    [
        ("frames = 3", "frames = 9", "arrival_views.side.frames"),
        ("below_belt = true", 'below_belt = "yes"', "arrival_views.under.below_belt"),
        ("frames = 3", "frames = 3\nzoom = 2", "arrival_views.side.zoom"),
        ("fov_deg = 25.0\nwidth = 160\nheight = 160\nnear = 0.05\nfar = 1.0\nframes = 1",
         "width = 160\nheight = 160\nnear = 0.05\nfar = 1.0\nframes = 1",
         "arrival_views.under.fov_deg"),
    ],
)  # fmt: skip
def test_bad_arrival_view_names_the_field(tmp_path, old, new, field):
    text = _without_views(DEFAULT_CELL_CONFIG.read_text()) + _VIEWS.replace(old, new)
    with pytest.raises(CellConfigError) as info:
        load_cell_config(_write(tmp_path, text))
    assert info.value.field == field


def _without_overview(text: str) -> str:
    kept, skipping = [], False
    for line in text.splitlines():
        if line.startswith("["):
            skipping = line == "[overview]"
        if not skipping:
            kept.append(line)
    return "\n".join(kept) + "\n"


def test_the_overview_camera_is_optional_and_looks_down_at_the_table(tmp_path):
    spec = load_cell_config().overview
    assert spec is not None and spec.name == "overview"
    assert spec.T_world_camera[2, 2] < -0.8  # it looks down, from the side away from the arm
    text = _without_overview(DEFAULT_CELL_CONFIG.read_text())
    assert "[overview]" not in text
    assert load_cell_config(_write(tmp_path, text)).overview is None


@pytest.mark.parametrize(
    "old, new, field",
    [
        ("width = 200", "width = 8", "overview.width"),
        ("width = 200", 'width = "wide"', "overview.width"),
        ("far = 2.0", "far = 0.4", "overview.far"),
        ("far = 2.0", "far = 2.0\nzoom = 2", "overview.zoom"),
        ("fov_deg = 30.0\n", "", "overview.fov_deg"),
    ],
)
def test_bad_overview_names_the_field(tmp_path, old, new, field):
    text = DEFAULT_CELL_CONFIG.read_text()
    start = text.index("[overview]")
    end = text.index("[lighting]")
    section = text[start:end]
    assert old in section
    text = text[:start] + section.replace(old, new) + text[end:]
    with pytest.raises(CellConfigError) as info:
        load_cell_config(_write(tmp_path, text))
    assert info.value.field == field
    assert str(tmp_path) in str(info.value)
