"""RobotModel: Pinocchio FK against PyBullet's link states, Jacobians against finite differences."""

import numpy as np
import pinocchio as pin
import pytest

from cell._pybullet import p
from kinematics.arm_config import available_arms, load_arm_config
from kinematics.exceptions import InvalidConfigurationError, UnknownNameError
from kinematics.model import TOOL_FRAME, RobotModel

ARMS = available_arms()


def _random_base(rng: np.random.Generator) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = pin.exp3(rng.normal(size=3))
    T[:3, 3] = rng.uniform(-0.5, 0.5, size=3)
    return T


@pytest.fixture(scope="module")
def models():
    return {name: RobotModel.load(name) for name in ARMS}


@pytest.fixture(scope="module")
def bullet():
    client = p.connect(p.DIRECT)
    yield client
    p.disconnect(client)


@pytest.mark.parametrize("name", ARMS)
def test_fk_agrees_with_pybullet(name, bullet):
    rng = np.random.default_rng(7)
    T_world_base = _random_base(rng)
    model = RobotModel.from_config(load_arm_config(name).with_base_pose(T_world_base))
    xyzw = pin.Quaternion(T_world_base[:3, :3]).coeffs()  # x, y, z, w
    body = p.loadURDF(
        str(model.config.urdf_path),
        basePosition=T_world_base[:3, 3].tolist(),
        baseOrientation=xyzw.tolist(),
        useFixedBase=True,
        flags=p.URDF_IGNORE_VISUAL_SHAPES,
        physicsClientId=bullet,
    )
    joints, tool_link = {}, None
    for index in range(p.getNumJoints(body, physicsClientId=bullet)):
        info = p.getJointInfo(body, index, physicsClientId=bullet)
        joints[info[1].decode()] = index
        if info[12].decode() == model.tool_frame:
            tool_link = index
    assert tool_link is not None, f"{model.tool_frame} is not a PyBullet link"
    for joint_name, value in model.config.locked_joints.items():
        p.resetJointState(body, joints[joint_name], value, physicsClientId=bullet)
    worst_position = worst_rotation = 0.0
    for _ in range(50):
        q = model.random_q(rng)
        for joint_name, value in zip(model.joint_names, q, strict=True):
            p.resetJointState(body, joints[joint_name], value, physicsClientId=bullet)
        state = p.getLinkState(
            body, tool_link, computeForwardKinematics=True, physicsClientId=bullet
        )
        # Indices 4/5: the URDF link frame (0/1 would be the inertial frame).
        T_world_flange = np.eye(4)
        T_world_flange[:3, 3] = state[4]
        T_world_flange[:3, :3] = pin.Quaternion(np.array(state[5])).toRotationMatrix()
        T_expected = T_world_flange @ model.config.T_flange_tool
        T = model.fk(q)
        worst_position = max(worst_position, np.abs(T[:3, 3] - T_expected[:3, 3]).max())
        worst_rotation = max(worst_rotation, np.abs(T[:3, :3] - T_expected[:3, :3]).max())
        np.testing.assert_allclose(model.fk(q, model.tool_frame), T_world_flange, atol=1e-6)
    p.removeBody(body, physicsClientId=bullet)
    assert worst_position < 1e-6
    assert worst_rotation < 1e-6


@pytest.mark.parametrize("name", ARMS)
def test_jacobian_matches_finite_differences(name, models):
    model = models[name]
    rng = np.random.default_rng(3)
    eps = 1e-6
    frames = [None, model.tool_frame, model.frame_names[len(model.frame_names) // 2]]
    for _ in range(5):
        q = model.random_q(rng)
        for frame in frames:
            J = model.jacobian(q, frame)
            assert J.shape == (6, model.nq)
            J_fd = np.zeros((6, model.nq))
            for i in range(model.nq):
                dq = np.zeros(model.nq)
                dq[i] = eps
                T_plus, T_minus = model.fk(q + dq, frame), model.fk(q - dq, frame)
                J_fd[:3, i] = (T_plus[:3, 3] - T_minus[:3, 3]) / (2 * eps)
                # World-aligned angular velocity: log of the rotation increment in world axes.
                J_fd[3:, i] = pin.log3(T_plus[:3, :3] @ T_minus[:3, :3].T) / (2 * eps)
            np.testing.assert_allclose(J, J_fd, atol=1e-6)


def test_jacobian_of_base_moved_model_is_in_world_axes():
    rng = np.random.default_rng(11)
    T_world_base = _random_base(rng)
    base = RobotModel.load("panda")
    moved = RobotModel.from_config(base.config.with_base_pose(T_world_base))
    q = base.random_q(rng)
    np.testing.assert_allclose(moved.fk(q), T_world_base @ base.fk(q), atol=1e-12)
    R = T_world_base[:3, :3]
    J_base = base.jacobian(q)
    J_moved = moved.jacobian(q)
    np.testing.assert_allclose(J_moved[:3], R @ J_base[:3], atol=1e-12)
    np.testing.assert_allclose(J_moved[3:], R @ J_base[3:], atol=1e-12)


def test_tool_point_includes_the_fixed_offset(models):
    model = models["iiwa"]
    q = model.q_home
    T_flange = model.fk(q, model.tool_frame)
    np.testing.assert_allclose(model.fk(q), T_flange @ model.config.T_flange_tool, atol=1e-12)
    np.testing.assert_allclose(model.fk(q, TOOL_FRAME), model.fk(q), atol=0)
    assert np.linalg.norm(model.fk(q)[:3, 3] - T_flange[:3, 3]) == pytest.approx(0.045)


def test_panda_model_is_reduced(models):
    model = models["panda"]
    assert model.nq == 7
    assert model.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    assert "panda_leftfinger" in model.frame_names
    np.testing.assert_allclose(model.v_max, [2.175] * 4 + [2.61] * 3)


def test_limits_helpers(models):
    model = models["ur5"]
    rng = np.random.default_rng(0)
    samples = np.array([model.random_q(rng) for _ in range(200)])
    assert np.all(samples >= model.q_min) and np.all(samples <= model.q_max)
    assert model.within_limits(model.mid_q())
    np.testing.assert_allclose(model.mid_q(), 0.5 * (model.q_min + model.q_max))
    q = model.q_max.copy()
    q[0] += 1e-3
    assert not model.within_limits(q)
    assert model.within_limits(q, tol=2e-3)
    assert model.within_limits(model.q_home)


def test_bad_inputs_raise_clear_errors(models):
    model = models["panda"]
    with pytest.raises(InvalidConfigurationError, match=r"shape \(7,\)"):
        model.fk(np.zeros(9))
    with pytest.raises(InvalidConfigurationError, match="NaN"):
        model.jacobian(np.full(7, np.nan))
    with pytest.raises(UnknownNameError) as info:
        model.fk(model.q_home, "panda_hand_tpc")
    assert "panda_hand_tcp" in info.value.choices
    with pytest.raises(TypeError):
        RobotModel("panda")


def test_fk_all_names_every_frame(models):
    model = models["xarm7"]
    frames = model.fk_all(model.q_home)
    assert set(frames) == set(model.frame_names)
    np.testing.assert_allclose(frames["link_eef"], model.fk(model.q_home, "link_eef"))
