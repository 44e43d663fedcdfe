"""Arm config files: every shipped arm loads; every kind of bad file names file, field, value."""

from pathlib import Path

import numpy as np
import pytest

from kinematics.arm_config import (
    ACCELERATION_PER_VELOCITY,
    ARMS_DIR,
    JERK_PER_ACCELERATION,
    available_arms,
    load_arm_config,
)
from kinematics.exceptions import ConfigError

TWO_LINK_URDF = """<?xml version="1.0"?>
<robot name="two_link">
  <link name="base"/>
  <link name="link1"/>
  <link name="link2"/>
  <link name="flange"/>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="link1"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" velocity="1.5" effort="10"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" velocity="2.5" effort="10"/>
  </joint>
  <joint name="tip" type="fixed">
    <parent link="link2"/><child link="flange"/><origin xyz="0.2 0 0"/>
  </joint>
</robot>
"""

TWO_LINK_TOML = """
[urdf]
path = "two_link.urdf"

[tool]
frame = "flange"

[home]
q = [0.0, 0.5]
"""


def _write(tmp_path: Path, toml: str, urdf: str = TWO_LINK_URDF) -> Path:
    (tmp_path / "two_link.urdf").write_text(urdf)
    path = tmp_path / "arm.toml"
    path.write_text(toml)
    return path


def _panda_variant(tmp_path: Path, old: str, new: str) -> Path:
    text = (ARMS_DIR / "panda.toml").read_text()
    assert old in text
    path = tmp_path / "panda_bad.toml"
    path.write_text(text.replace(old, new))
    return path


def test_all_required_arms_are_shipped():
    assert {"panda", "ur5", "ur10", "z1", "xarm7", "iiwa"} <= set(available_arms())


@pytest.mark.parametrize("name", available_arms())
def test_shipped_arm_loads_consistently(name):
    config = load_arm_config(name)
    assert config.name == name
    assert config.urdf_path.is_absolute() and config.urdf_path.is_file()
    n = config.nq
    for array in (config.q_home, config.max_velocity, config.max_acceleration, config.max_jerk):
        assert array.shape == (n,)
        assert not array.flags.writeable
    assert np.all(config.max_velocity > 0)
    assert np.all((config.q_min <= config.q_home) & (config.q_home <= config.q_max))
    assert config.T_world_base.shape == (4, 4) and config.T_flange_tool.shape == (4, 4)
    assert not set(config.locked_joints) & set(config.joint_names)


def test_panda_fingers_are_locked_and_tool_is_tcp():
    config = load_arm_config("panda")
    assert config.nq == 7
    assert set(config.locked_joints) == {"panda_finger_joint1", "panda_finger_joint2"}
    assert config.tool_frame == "panda_hand_tcp"
    assert config.joint_names[0] == "panda_joint1" and config.joint_names[-1] == "panda_joint7"


def test_iiwa_comes_from_pybullet_data_with_datasheet_speeds():
    config = load_arm_config("iiwa")
    assert config.urdf_path.parts[-3:] == ("pybullet_data", "kuka_iiwa", "model.urdf")
    np.testing.assert_allclose(
        np.degrees(config.max_velocity), [85, 85, 100, 75, 130, 135, 135], atol=0.01
    )
    np.testing.assert_allclose(config.T_flange_tool[:3, 3], [0, 0, 0.045])


def test_default_limits_are_the_documented_multiples(tmp_path):
    config = load_arm_config(_write(tmp_path, TWO_LINK_TOML))
    np.testing.assert_allclose(config.max_velocity, [1.5, 2.5])  # from the URDF
    np.testing.assert_allclose(
        config.max_acceleration, ACCELERATION_PER_VELOCITY * np.array([1.5, 2.5])
    )
    np.testing.assert_allclose(config.max_jerk, JERK_PER_ACCELERATION * config.max_acceleration)
    assert config.joint_names == ("j1", "j2")


def test_explicit_limits_and_poses(tmp_path):
    toml = (
        TWO_LINK_TOML
        + """
[base]
xyz = [1.0, 2.0, 3.0]
rpy = [0.0, 0.0, 1.5707963267948966]

[limits]
max_velocity = [1.0, 1.0]
max_acceleration = [3.0, 4.0]
max_jerk = [30.0, 40.0]
"""
    )
    config = load_arm_config(_write(tmp_path, toml))
    np.testing.assert_allclose(config.max_acceleration, [3, 4])
    np.testing.assert_allclose(config.max_jerk, [30, 40])
    np.testing.assert_allclose(config.T_world_base[:3, 3], [1, 2, 3])
    np.testing.assert_allclose(config.T_world_base[:3, 0], [0, 1, 0], atol=1e-12)


def test_malformed_toml(tmp_path):
    with pytest.raises(ConfigError, match="malformed TOML") as info:
        load_arm_config(_write(tmp_path, "[urdf\nrobot = 'panda'"))
    assert info.value.file is not None and str(info.value.file).endswith("arm.toml")


def test_missing_field(tmp_path):
    with pytest.raises(ConfigError, match="missing required field") as info:
        load_arm_config(_write(tmp_path, TWO_LINK_TOML.replace('frame = "flange"', "")))
    assert info.value.field == "tool.frame"


def test_missing_table(tmp_path):
    toml = TWO_LINK_TOML.replace("[home]\nq = [0.0, 0.5]", "")
    with pytest.raises(ConfigError) as info:
        load_arm_config(_write(tmp_path, toml))
    assert info.value.field == "home"


def test_unknown_example_robot_data_name(tmp_path):
    path = _panda_variant(tmp_path, 'robot = "panda"', 'robot = "pandaa"')
    with pytest.raises(ConfigError, match="unknown example-robot-data robot") as info:
        load_arm_config(path)
    assert info.value.field == "urdf.robot"
    assert info.value.value == "pandaa"
    assert "panda" in info.value.choices and "ur5" in info.value.choices
    assert "panda_bad.toml" in str(info.value)


def test_unknown_frame(tmp_path):
    path = _panda_variant(tmp_path, 'frame = "panda_hand_tcp"', 'frame = "panda_tcp"')
    with pytest.raises(ConfigError) as info:
        load_arm_config(path)
    assert info.value.field == "tool.frame"
    assert info.value.value == "panda_tcp"
    assert "panda_hand_tcp" in info.value.choices and "panda_link8" in info.value.choices


def test_unknown_joint(tmp_path):
    path = _panda_variant(tmp_path, "panda_finger_joint2 = 0.04", "panda_finger_joint3 = 0.04")
    with pytest.raises(ConfigError, match="unknown joint") as info:
        load_arm_config(path)
    assert info.value.field == "locked_joints.panda_finger_joint3"
    assert "panda_finger_joint2" in info.value.choices and "panda_joint1" in info.value.choices


def test_locked_value_outside_limits(tmp_path):
    path = _panda_variant(tmp_path, "panda_finger_joint2 = 0.04", "panda_finger_joint2 = 0.5")
    with pytest.raises(ConfigError, match="outside the joint limits") as info:
        load_arm_config(path)
    assert info.value.field == "locked_joints.panda_finger_joint2"


@pytest.mark.parametrize("bad", ["0.0", "-1.0"])
@pytest.mark.parametrize("key", ["max_velocity", "max_acceleration", "max_jerk"])
def test_nonpositive_limit(tmp_path, key, bad):
    toml = TWO_LINK_TOML + f"\n[limits]\n{key} = [1.0, {bad}]\n"
    with pytest.raises(ConfigError, match="must be > 0") as info:
        load_arm_config(_write(tmp_path, toml))
    assert info.value.field == f"limits.{key}"
    assert info.value.value == [1.0, float(bad)]


def test_limit_of_wrong_length(tmp_path):
    toml = TWO_LINK_TOML + "\n[limits]\nmax_jerk = [1.0, 2.0, 3.0]\n"
    with pytest.raises(ConfigError, match="must have 2 numbers"):
        load_arm_config(_write(tmp_path, toml))


def test_missing_urdf_velocity_must_be_given(tmp_path):
    urdf = TWO_LINK_URDF.replace('velocity="2.5"', 'velocity="0"')
    with pytest.raises(ConfigError, match="no positive velocity limit") as info:
        load_arm_config(_write(tmp_path, TWO_LINK_TOML, urdf))
    assert info.value.field == "limits.max_velocity"
    toml = TWO_LINK_TOML + "\n[limits]\nmax_velocity = [1.0, 1.0]\n"
    assert load_arm_config(_write(tmp_path, toml, urdf)).max_velocity[1] == 1.0


def test_home_outside_limits(tmp_path):
    with pytest.raises(ConfigError, match="outside its limits") as info:
        load_arm_config(_write(tmp_path, TWO_LINK_TOML.replace("[0.0, 0.5]", "[0.0, 1.5]")))
    assert info.value.field == "home.q"
    assert "'j2'" in str(info.value)
    assert info.value.value == [0.0, 1.5]


def test_home_of_wrong_length(tmp_path):
    with pytest.raises(ConfigError, match="must have 2 numbers"):
        load_arm_config(_write(tmp_path, TWO_LINK_TOML.replace("[0.0, 0.5]", "[0.0]")))


def test_nonexistent_urdf_path(tmp_path):
    toml = TWO_LINK_TOML.replace("two_link.urdf", "missing/arm.urdf")
    with pytest.raises(ConfigError, match="URDF file does not exist") as info:
        load_arm_config(_write(tmp_path, toml))
    assert info.value.field == "urdf.path"
    assert info.value.value == "missing/arm.urdf"


def test_unparsable_urdf(tmp_path):
    with pytest.raises(ConfigError, match="cannot parse URDF") as info:
        load_arm_config(_write(tmp_path, TWO_LINK_TOML, "<robot name='x'><link></robot>"))
    assert info.value.field == "urdf"


def test_exactly_one_urdf_source(tmp_path):
    toml = TWO_LINK_TOML.replace('path = "two_link.urdf"', 'path = "two_link.urdf"\nrobot = "ur5"')
    with pytest.raises(ConfigError, match="exactly one URDF source") as info:
        load_arm_config(_write(tmp_path, toml))
    assert info.value.choices == ["robot", "path", "pybullet_data"]


def test_unknown_field_is_rejected(tmp_path):
    toml = TWO_LINK_TOML.replace('frame = "flange"', 'frame = "flange"\nofset_xyz = [0, 0, 0]')
    with pytest.raises(ConfigError, match="unknown field") as info:
        load_arm_config(_write(tmp_path, toml))
    assert info.value.field == "tool.ofset_xyz"
    assert "offset_xyz" in info.value.choices


def test_unknown_arm_name():
    with pytest.raises(ConfigError, match="unknown arm") as info:
        load_arm_config("pandas")
    assert "panda" in info.value.choices


def test_with_base_pose_validates():
    config = load_arm_config("ur5")
    T = np.eye(4)
    T[:3, 3] = [0.1, 0.2, 0.3]
    moved = config.with_base_pose(T)
    np.testing.assert_allclose(moved.T_world_base, T)
    np.testing.assert_allclose(config.T_world_base, np.eye(4))  # the original is untouched
    with pytest.raises(ConfigError, match="rigid"):
        config.with_base_pose(np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(ConfigError, match="4x4"):
        config.with_base_pose(np.eye(3))


def test_with_tool_offset_validates():
    config = load_arm_config("panda")
    T = np.eye(4)
    T[2, 3] = 0.05
    tooled = config.with_tool_offset(T)
    np.testing.assert_allclose(tooled.T_flange_tool, T)
    assert not tooled.T_flange_tool.flags.writeable
    np.testing.assert_allclose(config.T_flange_tool, np.eye(4))
    with pytest.raises(ConfigError, match="rigid"):
        config.with_tool_offset(np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(ConfigError, match="finite"):
        config.with_tool_offset(np.full((4, 4), np.nan))
