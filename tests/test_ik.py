"""IK backends: contract tests over every backend and arm, plus each argument check.

Success counts use a generous time budget so that they measure the algorithm, not the speed of
the machine running the tests (speed lives in ``cell bench ik``).
"""

import json
import sys

import mink
import numpy as np
import pinocchio as pin
import pytest

from kinematics.arm_config import available_arms, load_arm_config
from kinematics.exceptions import (
    InvalidConfigurationError,
    InvalidOptionError,
    InvalidTargetError,
    KinematicsError,
    UnknownNameError,
)
from kinematics.ik import (
    QPIK,
    IKOptions,
    IKResult,
    IKSolver,
    MinkIK,
    available_ik_backends,
    make_ik,
    register_ik,
)
from kinematics.model import RobotModel

ARMS = available_arms()
BACKENDS = ("qp", "mink")
TOLERANCE = 1e-5
RELAXED = IKOptions(time_budget=0.25)  # algorithmic success, independent of machine load


@pytest.fixture(scope="module")
def models():
    return {name: RobotModel.load(name) for name in ARMS}


@pytest.fixture(scope="module")
def solvers(models):
    return {(arm, backend): make_ik(models[arm], backend) for arm in ARMS for backend in BACKENDS}


def _targets(model: RobotModel, n: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [model.fk(model.random_q(rng)) for _ in range(n)]


def _errors(model: RobotModel, q: np.ndarray, T: np.ndarray) -> tuple[float, float]:
    T_q = model.fk(q)
    return (
        float(np.linalg.norm(T_q[:3, 3] - T[:3, 3])),
        float(np.linalg.norm(pin.log3(T[:3, :3] @ T_q[:3, :3].T))),
    )


def test_both_backends_are_registered():
    assert set(BACKENDS) <= set(available_ik_backends())


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("arm", ARMS)
def test_backend_solves_random_reachable_targets(arm, backend, models, solvers):
    model, solver = models[arm], solvers[(arm, backend)]
    assert isinstance(solver, IKSolver)
    solved = 0
    q_seed = model.mid_q()
    for T in _targets(model, 200, seed=sum(map(ord, arm))):
        result = solver.solve(T, q_seed, RELAXED)
        assert isinstance(result, IKResult)
        # Every returned q is within the limits, success or not, and its reported errors
        # are the true ones.
        assert model.within_limits(result.q)
        position_error, rotation_error = _errors(model, result.q, T)
        assert result.position_error == pytest.approx(position_error, abs=1e-12)
        assert result.rotation_error == pytest.approx(rotation_error, abs=1e-12)
        if result.success:
            assert position_error <= TOLERANCE and rotation_error <= TOLERANCE
            solved += 1
        assert result.iterations >= 1 and result.time > 0
    assert solved >= 195


@pytest.mark.parametrize("arm", ARMS)
def test_qp_and_mink_reach_the_same_pose(arm, models, solvers):
    model = models[arm]
    patient = IKOptions(time_budget=2.0)  # ten targets: never let machine load decide
    for T in _targets(model, 10, seed=99):
        q_qp = solvers[(arm, "qp")].solve(T, model.mid_q(), patient)
        q_mink = solvers[(arm, "mink")].solve(T, model.mid_q(), patient)
        assert q_qp.success and q_mink.success
        T_qp, T_mink = model.fk(q_qp.q), model.fk(q_mink.q)
        assert np.linalg.norm(T_qp[:3, 3] - T_mink[:3, 3]) <= 2 * TOLERANCE
        assert np.linalg.norm(pin.log3(T_qp[:3, :3] @ T_mink[:3, :3].T)) <= 2 * TOLERANCE


@pytest.mark.parametrize("arm", ["panda", "ur5"])
def test_from_a_nearby_seed_both_converge_to_the_same_configuration(arm, models, solvers):
    model = models[arm]
    rng = np.random.default_rng(4)
    checked = 0
    while checked < 5:
        q_true = model.random_q(rng)
        # Stay clear of the limits, where the two limit formulations legitimately differ, and
        # of singularities, where nearby solutions are not unique.
        q_true = np.clip(q_true, model.q_min + 0.2, model.q_max - 0.2)
        if np.linalg.svd(model.jacobian(q_true), compute_uv=False)[5] < 0.05:
            continue
        checked += 1
        T = model.fk(q_true)
        q_seed = q_true + rng.normal(scale=0.02, size=model.nq)
        options = IKOptions(time_budget=0.25, max_restarts=0)
        q_qp = solvers[(arm, "qp")].solve(T, q_seed, options)
        q_mink = solvers[(arm, "mink")].solve(T, q_seed, options)
        assert q_qp.success and q_mink.success
        if model.nq == 6:  # non-redundant: the nearby solution is unique
            np.testing.assert_allclose(q_qp.q, q_true, atol=1e-4)
            np.testing.assert_allclose(q_mink.q, q_true, atol=1e-4)
        np.testing.assert_allclose(q_qp.q, q_mink.q, atol=5e-3)


@pytest.mark.parametrize("budget_clock", ["wall", "cpu"])
@pytest.mark.parametrize("backend", BACKENDS)
def test_unreachable_target_returns_best_q_without_raising(backend, budget_clock, models, solvers):
    model = models["ur5"]
    T = np.eye(4)
    T[:3, 3] = [3.0, 0.0, 0.5]  # far beyond the UR5's ~0.85 m reach
    options = IKOptions(time_budget=0.02, budget_clock=budget_clock)
    result = solvers[("ur5", backend)].solve(T, model.mid_q(), options)
    assert not result.success
    # The budget, on either clock, is spent on restarts: more than one descent ran.
    assert result.iterations > options.max_iterations
    assert model.within_limits(result.q)
    # The best q found stretches towards the target: at most reach-limited distance away.
    assert 3.0 - 1.0 < result.position_error < 3.0
    assert result.position_error == pytest.approx(_errors(model, result.q, T)[0])


@pytest.mark.parametrize("backend", BACKENDS)
def test_bad_targets_and_seeds_raise_clear_errors(backend, models, solvers):
    model, solver = models["panda"], solvers[("panda", backend)]
    T = model.fk(model.q_home)
    bad = T.copy()
    bad[0, 3] = np.nan
    with pytest.raises(InvalidTargetError, match="NaN"):
        solver.solve(bad, model.q_home)
    bad = T.copy()
    bad[1, 1] = np.inf
    with pytest.raises(InvalidTargetError, match="NaN/Inf"):
        solver.solve(bad, model.q_home)
    with pytest.raises(InvalidTargetError, match="4x4"):
        solver.solve(T[:3], model.q_home)
    sheared = T.copy()
    sheared[:3, :3] *= 1.1
    with pytest.raises(InvalidTargetError, match="orthonormal"):
        solver.solve(sheared, model.q_home)
    bottom = T.copy()
    bottom[3, 0] = 1.0
    with pytest.raises(InvalidTargetError, match="last row"):
        solver.solve(bottom, model.q_home)
    with pytest.raises(InvalidConfigurationError, match=r"shape \(7,\)"):
        solver.solve(T, np.zeros(9))
    with pytest.raises(InvalidConfigurationError, match="NaN"):
        solver.solve(T, np.full(7, np.nan))


@pytest.mark.parametrize("backend", BACKENDS)
def test_seed_outside_limits_is_clamped(backend, models, solvers):
    model = models["panda"]
    T = model.fk(model.q_home)
    result = solvers[("panda", backend)].solve(T, model.q_max + 1.0, RELAXED)
    assert result.success and model.within_limits(result.q)


@pytest.mark.parametrize("backend", BACKENDS)
def test_targets_on_joint_limits_are_solved_within_limits(backend, models, solvers):
    # The limits are constraints: solutions whose true q sits on a limit are still found, and
    # never beyond it.
    model = models["panda"]
    rng = np.random.default_rng(8)
    solved = 0
    for i in range(20):
        q_true = model.random_q(rng)
        joint = i % model.nq
        q_true[joint] = model.q_max[joint] if i % 2 else model.q_min[joint]
        result = solvers[("panda", backend)].solve(model.fk(q_true), model.mid_q(), RELAXED)
        assert model.within_limits(result.q)
        solved += result.success
    assert solved >= 19


@pytest.mark.parametrize("backend", BACKENDS)
def test_no_restarts_means_one_descent(backend, models, solvers):
    model = models["ur5"]
    T = np.eye(4)
    T[:3, 3] = [3.0, 0.0, 0.5]
    options = IKOptions(time_budget=1.0, max_restarts=0, max_iterations=7)
    result = solvers[("ur5", backend)].solve(T, model.mid_q(), options)
    assert not result.success
    assert result.iterations <= 7


def test_holding_pinned_joints_gives_the_qp_solver_steps(models):
    # The shortcut for joints held on a limit is certified by the KKT conditions, so a bounded
    # descent (the polish, and the posture solve) takes exactly the steps it takes when every
    # bounded step goes to the QP solver.
    model = models["panda"]
    fast, reference = QPIK(model), QPIK(model)
    reference._hold_pinned = False
    calls = {"fast": 0, "reference": 0}
    for name, solver in (("fast", fast), ("reference", reference)):
        original = solver._bounded_step

        def counted(*args, name=name, original=original):
            calls[name] += 1
            return original(*args)

        solver._bounded_step = counted
    options = IKOptions(time_budget=10.0, max_restarts=3)
    rng = np.random.default_rng(5)
    for _ in range(40):
        T = model.fk(model.random_q(rng))
        a = fast._solve_bounded(T, model.mid_q(), options, 0.0)
        b = reference._solve_bounded(T, model.mid_q(), options, 0.0)
        assert a.iterations == b.iterations and a.success == b.success
        np.testing.assert_allclose(a.q, b.q, atol=1e-9)
    assert calls["fast"] < 0.8 * calls["reference"]


@pytest.mark.parametrize("backend", BACKENDS)
def test_osqp_solver_solves_limit_bound_targets(backend, models):
    model = models["panda"]
    solver = make_ik(model, backend)
    options = IKOptions(time_budget=0.5, qp_solver="osqp")
    rng = np.random.default_rng(2)
    solved = 0
    for i in range(20):
        q_true = model.random_q(rng)
        q_true[i % model.nq] = model.q_min[i % model.nq]  # limits bind: the QP solver runs
        result = solver.solve(model.fk(q_true), model.mid_q(), options)
        assert model.within_limits(result.q)
        solved += result.success
    assert solved >= 19
    if backend == "qp":
        # Restarts come before the polish, so make the seed's descent the only one: those that
        # converge just outside the limits are polished by the bounded QP, through OSQP.
        assert QPIK(model)._osqp is None
        one_descent = IKOptions(time_budget=0.5, qp_solver="osqp", max_restarts=0)
        rng = np.random.default_rng(2)
        for i in range(20):
            q_true = model.random_q(rng)
            q_true[i % model.nq] = model.q_min[i % model.nq]
            result = solver.solve(model.fk(q_true), model.mid_q(), one_descent)
            assert model.within_limits(result.q)
        assert solver._osqp is not None  # set up once, then updated


@pytest.mark.parametrize("backend", BACKENDS)
def test_posture_task_keeps_convergence_and_pulls_redundancy(backend, models, solvers):
    model = models["panda"]
    solver = solvers[("panda", backend)]
    q_posture = model.q_home
    plain = IKOptions(time_budget=0.25, max_restarts=0)
    posture = IKOptions(
        time_budget=0.25, max_restarts=0, posture_weight=1.0, q_posture=tuple(q_posture)
    )
    rng = np.random.default_rng(6)
    closer = 0
    for _ in range(10):
        q_true = np.clip(model.q_home + rng.normal(scale=0.3, size=7), model.q_min, model.q_max)
        T = model.fk(q_true)
        seed = np.clip(q_true + rng.normal(scale=0.5, size=7), model.q_min, model.q_max)
        a = solver.solve(T, seed, plain)
        b = solver.solve(T, seed, posture)
        assert b.success
        if a.success:
            closer += np.linalg.norm(b.q - q_posture) <= np.linalg.norm(a.q - q_posture) + 1e-9
    assert closer >= 7


def test_mink_step_is_mink_solve_ik(models):
    # The unconstrained shortcut in MinkIK.step must be exactly mink's own QP solution.
    model = models["panda"]
    solver = MinkIK(model)
    rng = np.random.default_rng(1)
    options = IKOptions(damping=1e-6)
    bound_seen = False
    held = {"accepted": 0}
    original = solver._bounded.held_step

    def counted(*args):
        step = original(*args)
        held["accepted"] += step is not None
        return step

    solver._bounded.held_step = counted
    for i in range(60):
        q = model.random_q(rng)
        if i % 3 == 0:
            q[i % 7] = model.q_max[i % 7] - 1e-3  # near a limit: the constraint may bind
        elif i % 3 == 1:
            q[i % 7] = model.q_min[i % 7]  # on a limit: the held-joint shortcut may apply
            q[(i + 3) % 7] = model.q_max[(i + 3) % 7]
        T = model.fk(model.random_q(rng))
        solver._task.set_target(mink.SE3.from_matrix(T))
        solver.configuration.update(solver._to_mujoco(q))
        ours = solver.step([solver._task], options)
        reference = mink.solve_ik(
            solver.configuration,
            [solver._task],
            1.0,
            solver="daqp",
            damping=options.damping,
            limits=solver._limits,
        )
        np.testing.assert_allclose(ours, reference, atol=1e-8)
        inequality = solver._limits[0].compute_qp_inequalities(solver.configuration, 1.0)
        bound_seen |= bool(np.isclose(inequality.G @ ours, inequality.h, atol=1e-9).any())
    assert bound_seen
    assert held["accepted"] > 0


def test_mink_model_matches_pinocchio_with_a_moved_base():
    T_world_base = np.eye(4)
    T_world_base[:3, :3] = pin.exp3(np.array([0.3, -0.2, 1.0]))
    T_world_base[:3, 3] = [0.4, -0.1, 0.2]
    model = RobotModel.from_config(load_arm_config("iiwa").with_base_pose(T_world_base))
    solver = MinkIK(model)
    rng = np.random.default_rng(0)
    data = solver.configuration.data
    for _ in range(10):
        q = model.random_q(rng)
        solver.configuration.update(solver._to_mujoco(q))
        T = np.eye(4)
        T[:3, 3] = data.site_xpos[solver._site_id]
        T[:3, :3] = data.site_xmat[solver._site_id].reshape(3, 3)
        np.testing.assert_allclose(T, model.fk(q), atol=1e-12)
    target = model.fk(model.random_q(rng))
    assert solver.solve(target, model.mid_q(), RELAXED).success


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("position_tolerance", 0.0, "position_tolerance"),
        ("rotation_tolerance", -1e-5, "rotation_tolerance"),
        ("time_budget", float("nan"), "time_budget"),
        ("damping", -1.0, "damping"),
        ("posture_weight", float("inf"), "posture_weight"),
        ("max_iterations", 0, "max_iterations"),
        ("max_restarts", -1, "max_restarts"),
        ("qp_solver", "quadprog", "qp_solver"),
        ("budget_clock", "gpu", "budget_clock"),
        ("q_posture", (0.0, float("nan")), "q_posture"),
    ],
)
def test_options_validate(field, value, match):
    with pytest.raises(InvalidOptionError, match=match) as info:
        IKOptions(**{field: value})
    assert isinstance(info.value, KinematicsError)


@pytest.mark.parametrize("backend", BACKENDS)
def test_posture_of_wrong_size_raises(backend, models, solvers):
    model = models["ur5"]
    options = IKOptions(posture_weight=0.1, q_posture=(0.0, 0.0))
    with pytest.raises(InvalidOptionError, match="q_posture"):
        solvers[("ur5", backend)].solve(model.fk(model.q_home), model.q_home, options)


def test_registry_names_choices_and_accepts_third_parties(models):
    with pytest.raises(UnknownNameError) as info:
        make_ik(models["ur5"], "trac")
    assert info.value.choices == sorted(available_ik_backends())
    assert "qp" in str(info.value) and "mink" in str(info.value)

    class Wrapped(QPIK):
        name = "qp_test_wrapped"

    import kinematics.ik.registry as registry

    register_ik(Wrapped.name, Wrapped)
    try:
        assert isinstance(make_ik(models["ur5"], "qp_test_wrapped"), Wrapped)
        with pytest.raises(ValueError, match="already registered"):
            register_ik("qp", Wrapped)
    finally:
        registry._REGISTRY.pop(Wrapped.name)
    with pytest.raises(TypeError):
        QPIK("ur5")


def test_benchmark_reports_every_key_and_skips_absent_peers(models, monkeypatch, capsys):
    from cell.bench.ik import PEERS, benchmark_ik
    from cell.cli import main

    monkeypatch.setitem(sys.modules, "pytracik", None)  # as if the [bench] extra were absent
    report = benchmark_ik(
        models["ur5"], n=20, options=IKOptions(time_budget=0.25), peers=("pybullet", "tracik")
    )
    keys = {"solve_rate", "median_ms", "mean_ms", "p95_ms", "p99_ms", "p99_9_ms", "mean_iterations"}
    keys |= {"cpu_solve_rate", "unbudgeted_solve_rate", "cpu_median_ms", "cpu_p99_ms"}
    assert keys <= set(report)
    assert report["solve_rate"] >= 0.95 and report["claimed_but_unverified"] == 0
    assert report["budget_clock"] == "wall"  # the protocol's figures are wall-clock ones
    cpu_budget = report["cpu_budget"]  # the same backend, the budget counted in CPU time
    assert keys <= set(cpu_budget) and cpu_budget["budget_clock"] == "cpu"
    assert cpu_budget["n"] == 20 and cpu_budget["solve_rate"] >= 0.95
    assert "cpu_budget" not in report["peers"] and "qp_cpu_budget" not in report["peers"]
    assert keys <= set(report["peers"]["pybullet"])
    assert 0.0 <= report["peers"]["pybullet"]["solve_rate"] <= 1.0
    assert report["peers"]["tracik"]["solve_rate"] is None
    assert report["peers"]["tracik"]["available"] is False
    assert "not installed" in report["peers"]["tracik"]["note"]
    assert set(PEERS) == {"pybullet", "tracik", "rtb_lm"}

    assert main(["bench", "ik", "--arm", "ur5", "--n", "5", "--peers", "none", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n"] == 5 and out["peers"] == {}
    assert main(["bench", "ik", "--arm", "ur5", "--n", "5", "--backend", "trac"]) == 2
    assert "valid choices" in capsys.readouterr().err


def test_entry_point_backends_are_found(models, monkeypatch):
    from importlib.metadata import EntryPoint

    import kinematics.ik.registry as registry

    entry = EntryPoint(name="qp_from_entry_point", value="kinematics.ik.qp:QPIK", group="x")
    monkeypatch.setattr(
        registry,
        "entry_points",
        lambda group: [entry] if group == registry.ENTRY_POINT_GROUP else [],
    )
    monkeypatch.delitem(registry._REGISTRY, "qp_from_entry_point", raising=False)
    assert "qp_from_entry_point" in available_ik_backends()
    assert isinstance(make_ik(models["ur5"], "qp_from_entry_point"), QPIK)
    registry._REGISTRY.pop("qp_from_entry_point")
