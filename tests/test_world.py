"""The PyBullet world of the cell: layout bodies, the arm at home, the kinematic belt that moves
parts by friction only, and clear errors for arms PyBullet cannot use."""

import math

import numpy as np
import pytest
from _cell_fixtures import panda_cell

from cell.parts import load_part_meta, orientation_with_face_down


@pytest.fixture(scope="module")
def cell():
    config, arm, world, cup, model, ik = panda_cell(with_cup=False)
    yield config, arm, world
    world.close()


def test_arm_starts_at_home_and_tool_matches_pinocchio(cell):
    config, arm, world = cell
    from kinematics.model import RobotModel

    world.command(arm.q_home)
    world.wait(0.2)
    q = world.joint_state().q
    np.testing.assert_allclose(q, arm.q_home, atol=2e-3)
    T_pin = RobotModel.from_config(arm).fk(q)
    np.testing.assert_allclose(world.T_world_tool(), T_pin, atol=1e-4)


def test_belt_carries_a_part_by_friction(cell):
    config, arm, world = cell
    meta = load_part_meta("WP3.1")
    face = meta.stable_faces[0]
    conv = config.conveyor
    z = conv.top_z + 0.01 + meta.faces[face].distance_m
    body = world.spawn_part(
        "WP3.1", (*conv.start_xy, z), orientation_with_face_down(meta, face, 0.4)
    )
    world.wrap_belt_home()
    world.wait(0.4)
    start, quat0 = world.part_pose(body)
    assert start[2] == pytest.approx(conv.top_z + meta.faces[face].distance_m, abs=3e-3)
    world.run_belt()
    world.wait(world.belt_length / conv.speed)
    world.stop_belt()
    world.wait(0.2)
    end, quat1 = world.part_pose(body)
    travelled = (end - start)[:2] @ world.belt_axis[:2]
    assert travelled == pytest.approx(world.belt_length, abs=0.02)
    d = (end - start)[:2]
    assert abs(world.belt_axis[0] * d[1] - world.belt_axis[1] * d[0]) < 0.01
    # Carried, not tumbled: the same face stays down.
    assert abs(quat0 @ quat1) > math.cos(math.radians(10) / 2)
    # Wrapping the belt home moves the slab, never the part.
    world.wrap_belt_home()
    world.wait(0.2)
    after, _ = world.part_pose(body)
    np.testing.assert_allclose(after, end, atol=2e-3)
    assert world.belt_position == pytest.approx(0.0, abs=1e-3)
    world.remove_part(body)


def test_stopped_belt_holds_the_part(cell):
    config, arm, world = cell
    meta = load_part_meta("WP1.1")
    face = meta.stable_faces[0]
    z = config.conveyor.top_z + meta.faces[face].distance_m + 0.005
    body = world.spawn_part(
        "WP1.1", (*config.conveyor.start_xy, z), orientation_with_face_down(meta, face, 0.0)
    )
    world.wait(0.5)
    a, _ = world.part_pose(body)
    world.wait(1.0)
    b, _ = world.part_pose(body)
    assert np.linalg.norm(b - a) < 1e-3
    world.remove_part(body)


def test_arm_that_pybullet_cannot_load_gives_config_error(tmp_path):
    from cell.exceptions import CellConfigError
    from cell.layout import load_cell_config
    from cell.world import CellWorld
    from kinematics.arm_config import load_arm_config
    from kinematics.exceptions import ConfigError

    arm = load_arm_config("panda")
    import dataclasses

    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='x'><link name='a'>")
    bad = dataclasses.replace(arm, urdf_path=broken)
    with pytest.raises(ConfigError) as info:
        CellWorld(load_cell_config(), bad)
    assert isinstance(info.value, CellConfigError)
    assert "broken.urdf" in str(info.value)


def test_arm_culling_leaves_images_unchanged(cell):
    from cell.camera import CameraSpec, Lighting, render

    config, arm, world = cell
    saved = world.config
    world.config = config.with_lighting("controlled")  # no noise: images are comparable
    try:
        side = CameraSpec(
            "side", (1.2, 0.0, 0.8), (0.2, 0.0, 0.3), (0, 0, 1), 50.0, 96, 96, 0.05, 3.0
        )
        assert world._arm_in_view(side)
        assert not world._arm_in_view(config.camera1)
        assert not world._arm_in_view(config.camera2)
        for spec in (config.camera1, config.camera2, side):
            culled = world.render(spec)
            full = render(world.client, spec, Lighting("controlled"))
            np.testing.assert_array_equal(culled.rgb, full.rgb)
            np.testing.assert_array_equal(culled.depth_m, full.depth_m)
    finally:
        world.config = saved
