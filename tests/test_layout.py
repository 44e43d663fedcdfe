"""The cell layout loader: the real file loads; bad files name file, field, value and choices."""

from pathlib import Path

import numpy as np
import pytest

from cell.exceptions import CellConfigError
from cell.layout import DEFAULT_CELL_CONFIG, load_cell_config
from kinematics.exceptions import ConfigError


def test_default_layout_loads():
    config = load_cell_config()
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
