"""The IK benchmark of ``cell bench ik``: TRAC-IK's published protocol, ours and the peers.

Protocol (Beeson & Ames, TRAC-IK, 2015), the same for every solver in one run:

* N targets, each the forward kinematics of a configuration drawn uniformly within the joint
  limits from a fixed seed;
* every solve starts from the same seed configuration, the middle of the joint ranges;
* tolerance 1e-5 m and 1e-5 rad, and a 5 ms budget per solve;
* every returned solution is verified by our forward kinematics (Pinocchio) and against the joint
  limits: a solver's own success flag is never trusted.

Peers, measured in the same process on the same targets: PyBullet's
``calculateInverseKinematics`` (always), TRAC-IK (``pytracik``) and Robotics Toolbox's C++
``ik_LM`` (``roboticstoolbox-python``), the last two when the ``[bench]`` extra installed them.
Times are wall-clock around each call, including each wrapper's Python overhead.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from kinematics.arm_config import urdf_root_link, urdf_with_absolute_meshes
from kinematics.ik import IKOptions, make_ik
from kinematics.model import RobotModel

PEERS = ("pybullet", "tracik", "rtb_lm")
LIMIT_TOLERANCE = 1e-9  # [rad] a solution on a joint limit, up to rounding, is within it
WARM_UP = 10  # untimed solves before each solver's timed run (lazy imports, caches)
PYBULLET_MAX_ITERATIONS = 1000  # calculateInverseKinematics has no time budget; see run_pybullet


@dataclass(frozen=True)
class Targets:
    """The benchmark's targets: ``T_world_tool[i] = fk(q[i])``."""

    q: np.ndarray  # (N, nq)
    T_world_tool: np.ndarray  # (N, 4, 4)


def make_targets(model: RobotModel, n: int, seed: int = 0) -> Targets:
    """N reachable targets from configurations uniform within the limits (fixed seed)."""
    rng = np.random.default_rng(seed)
    q = np.array([model.random_q(rng) for _ in range(n)])
    return Targets(q=q, T_world_tool=np.array([model.fk(qi) for qi in q]))


def _warm_up_targets(model: RobotModel) -> np.ndarray:
    """Targets for the untimed warm-up calls: another seed than the benchmark's."""
    return make_targets(model, WARM_UP, seed=987_654).T_world_tool


def verify(
    model: RobotModel, q: np.ndarray | None, T_world_target: np.ndarray, tolerance: float
) -> bool:
    """Whether ``q`` is a valid solution: finite, within limits, and reaching the target."""
    if q is None:
        return False
    q = np.asarray(q, dtype=float)
    if q.shape != (model.nq,) or not np.isfinite(q).all():
        return False
    if not model.within_limits(q, tol=LIMIT_TOLERANCE):
        return False
    T = model.fk(q)
    position_error = np.linalg.norm(T[:3, 3] - T_world_target[:3, 3])
    rotation_error = np.linalg.norm(pin.log3(T_world_target[:3, :3] @ T[:3, :3].T))
    return bool(position_error <= tolerance and rotation_error <= tolerance)


def summarise(
    times: list[float],
    cpu_times: list[float],
    solved: list[bool],
    iterations: list[int] | None,
) -> dict:
    """The JSON figures of one solver: wall-clock times, and CPU times for a busy machine."""
    t = np.array(times) * 1e3
    cpu = np.array(cpu_times) * 1e3
    return {
        "solve_rate": float(np.mean(solved)) if solved else None,
        "median_ms": float(np.median(t)) if len(t) else None,
        "mean_ms": float(np.mean(t)) if len(t) else None,
        "p95_ms": float(np.percentile(t, 95)) if len(t) else None,
        "mean_iterations": float(np.mean(iterations)) if iterations else None,
        "n": len(solved),
        "cpu_median_ms": float(np.median(cpu)) if len(cpu) else None,
        "cpu_mean_ms": float(np.mean(cpu)) if len(cpu) else None,
    }


def skipped(note: str) -> dict:
    """The figures of a peer that could not run, with the reason."""
    return {
        "solve_rate": None,
        "median_ms": None,
        "mean_ms": None,
        "p95_ms": None,
        "mean_iterations": None,
        "n": 0,
        "cpu_median_ms": None,
        "cpu_mean_ms": None,
        "note": note,
    }


# ---------------------------------------------------------------------------------- solvers
def run_ours(model: RobotModel, backend: str, targets: Targets, options: IKOptions) -> dict:
    """Our backend under the protocol."""
    solver = make_ik(model, backend)
    q_seed = model.mid_q()
    for T in _warm_up_targets(model):  # first calls pay for lazy imports and caches
        solver.solve(T, q_seed, options)
    times, cpu_times, solved, iterations = [], [], [], []
    claimed_unverified = 0
    for T in targets.T_world_tool:
        start, cpu_start = time.perf_counter(), time.process_time()
        result = solver.solve(T, q_seed, options)
        times.append(time.perf_counter() - start)
        cpu_times.append(time.process_time() - cpu_start)
        ok = verify(model, result.q, T, max(options.position_tolerance, options.rotation_tolerance))
        claimed_unverified += bool(result.success and not ok)
        solved.append(ok)
        iterations.append(result.iterations)
    figures = summarise(times, cpu_times, solved, iterations)
    figures["claimed_but_unverified"] = claimed_unverified
    return figures


def run_pybullet(model: RobotModel, targets: Targets, options: IKOptions) -> dict:
    """PyBullet ``calculateInverseKinematics`` (its default damped-least-squares form).

    Seeded by ``resetJointState`` (passing ``currentPositions`` restarts every internal
    iteration). It has no time budget: it runs up to :data:`PYBULLET_MAX_ITERATIONS` internal
    iterations, stopping at ``residualThreshold`` = the position tolerance (it checks position
    only). Its null-space form (``lowerLimits``...) keeps more solutions within the limits but
    reaches the tolerance far less often here, so the plain form is measured; the limits are
    checked afterwards like everyone's. Its joint indices are not our q indices: joints are
    mapped by name.
    """
    from cell._pybullet import p

    client = p.connect(p.DIRECT)
    try:
        T_world_base = model.T_world_base
        body = p.loadURDF(
            str(model.config.urdf_path),
            basePosition=T_world_base[:3, 3].tolist(),
            baseOrientation=pin.Quaternion(T_world_base[:3, :3]).coeffs().tolist(),
            useFixedBase=True,
            flags=p.URDF_IGNORE_VISUAL_SHAPES,
            physicsClientId=client,
        )
        movable, tool_link = [], None
        for index in range(p.getNumJoints(body, physicsClientId=client)):
            info = p.getJointInfo(body, index, physicsClientId=client)
            if info[2] != p.JOINT_FIXED:
                movable.append((index, info[1].decode()))
            if info[12].decode() == model.tool_frame:
                tool_link = index
        if tool_link is None:
            return skipped(f"tool frame {model.tool_frame!r} is not a PyBullet link")
        q_mid = dict(zip(model.joint_names, model.mid_q(), strict=True))
        seed = [q_mid.get(name, model.config.locked_joints.get(name, 0.0)) for _, name in movable]
        model_index = [[name for _, name in movable].index(joint) for joint in model.joint_names]
        T_tool_flange = np.linalg.inv(model.config.T_flange_tool)
        times, cpu_times, solved = [], [], []
        warm_up = len(targets.T_world_tool[:WARM_UP])
        for T in [*targets.T_world_tool[:WARM_UP], *targets.T_world_tool]:
            T_flange = T @ T_tool_flange
            position = T_flange[:3, 3].tolist()
            orientation = pin.Quaternion(T_flange[:3, :3]).coeffs().tolist()  # x, y, z, w
            start, cpu_start = time.perf_counter(), time.process_time()
            for (index, _), value in zip(movable, seed, strict=True):
                p.resetJointState(body, index, value, physicsClientId=client)
            solution = p.calculateInverseKinematics(
                body,
                tool_link,
                position,
                orientation,
                maxNumIterations=PYBULLET_MAX_ITERATIONS,
                residualThreshold=options.position_tolerance,
                physicsClientId=client,
            )
            times.append(time.perf_counter() - start)
            cpu_times.append(time.process_time() - cpu_start)
            q = np.array(solution)[model_index]
            solved.append(verify(model, q, T, options.position_tolerance))
        figures = summarise(times[warm_up:], cpu_times[warm_up:], solved[warm_up:], None)
        figures["max_iterations"] = PYBULLET_MAX_ITERATIONS
        return figures
    finally:
        p.disconnect(client)


def run_tracik(model: RobotModel, targets: Targets, options: IKOptions) -> dict:
    """TRAC-IK (``pytracik``, solve type Speed) with its time budget = ours.

    pytracik reads ``<safety_controller>`` soft limits as 0, so the limits are set explicitly;
    its epsilon bounds each twist component, so ``tol / sqrt(3)`` bounds the norms.
    """
    try:
        import pytracik
    except ImportError:
        return skipped("pytracik is not installed (pip install 'robot-cell[bench]')")
    tolerance = min(options.position_tolerance, options.rotation_tolerance)
    with _quiet():  # KDL prints warnings about the root link's inertia
        solver = pytracik.TRAC_IK(
            urdf_root_link(model.config),
            model.tool_frame,
            model.config.urdf_path.read_text(),
            options.time_budget,
            tolerance / math.sqrt(3.0),
            pytracik.SolveType.Speed,
        )
    if pytracik.get_num_joints(solver) != model.nq:
        return skipped(
            f"TRAC-IK chain has {pytracik.get_num_joints(solver)} joints, the model {model.nq}"
        )
    pytracik.set_joint_limits(solver, list(model.q_min), list(model.q_max))
    T_base_world = np.linalg.inv(model.T_world_base)
    T_tool_flange = np.linalg.inv(model.config.T_flange_tool)
    q_seed = model.mid_q()
    times, cpu_times, solved = [], [], []
    for T in _warm_up_targets(model):
        T_base_flange = T_base_world @ T @ T_tool_flange
        quaternion = pin.Quaternion(T_base_flange[:3, :3])
        pytracik.ik(solver, q_seed, *T_base_flange[:3, 3], *quaternion.coeffs())
    for T in targets.T_world_tool:
        T_base_flange = T_base_world @ T @ T_tool_flange
        x, y, z = T_base_flange[:3, 3]
        quaternion = pin.Quaternion(T_base_flange[:3, :3])
        start, cpu_start = time.perf_counter(), time.process_time()
        result = pytracik.ik(
            solver, q_seed, x, y, z, quaternion.x, quaternion.y, quaternion.z, quaternion.w
        )
        times.append(time.perf_counter() - start)
        cpu_times.append(time.process_time() - cpu_start)
        solved.append(result[0] >= 0 and verify(model, result[1:], T, tolerance))
    return summarise(times, cpu_times, solved, None)


def run_rtb_lm(model: RobotModel, targets: Targets, options: IKOptions) -> dict:
    """Robotics Toolbox's C++ ``ik_LM`` (Chan damping, default 30 iterations x 100 searches).

    It loads the URDF with absolute mesh paths; its ``tol`` bounds ``E = |e|^2 / 2``, so
    ``tol = tolerance^2 / 2`` bounds the combined error norm by the tolerance. It has no time
    budget.
    """
    try:
        with _quiet():
            import roboticstoolbox as rtb
    except ImportError:
        return skipped("roboticstoolbox-python is not installed (pip install 'robot-cell[bench]')")
    tolerance = min(options.position_tolerance, options.rotation_tolerance)
    with tempfile.TemporaryDirectory() as directory:
        urdf = Path(directory) / f"{model.name}.urdf"
        urdf.write_text(urdf_with_absolute_meshes(model.config))
        with _quiet(), warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # Robot.URDF still works
            robot = rtb.Robot.URDF(str(urdf))
    start_link, end_link = urdf_root_link(model.config), model.tool_frame
    T_base_world = np.linalg.inv(model.T_world_base)
    T_tool_flange = np.linalg.inv(model.config.T_flange_tool)
    q_seed = model.mid_q()
    chain = robot.ets(start=start_link, end=end_link)
    if chain.n != model.nq:
        return skipped(f"Robotics Toolbox chain has {chain.n} joints, the model {model.nq}")
    for T in _warm_up_targets(model):
        chain.ik_LM(T_base_world @ T @ T_tool_flange, q0=q_seed, tol=0.5 * tolerance**2)
    times, cpu_times, solved, iterations = [], [], [], []
    for T in targets.T_world_tool:
        T_base_flange = T_base_world @ T @ T_tool_flange
        start, cpu_start = time.perf_counter(), time.process_time()
        result = chain.ik_LM(T_base_flange, q0=q_seed, tol=0.5 * tolerance**2, joint_limits=True)
        times.append(time.perf_counter() - start)
        cpu_times.append(time.process_time() - cpu_start)
        solved.append(bool(result.success) and verify(model, result.q, T, tolerance))
        iterations.append(int(result.iterations))
    return summarise(times, cpu_times, solved, iterations)


PEER_RUNNERS: dict[str, Callable[[RobotModel, Targets, IKOptions], dict]] = {
    "pybullet": run_pybullet,
    "tracik": run_tracik,
    "rtb_lm": run_rtb_lm,
}


def benchmark_ik(
    model: RobotModel,
    backend: str = "qp",
    n: int = 10_000,
    seed: int = 0,
    options: IKOptions | None = None,
    peers: tuple[str, ...] = PEERS,
    log: Callable[[str], None] | None = None,
) -> dict:
    """Run the protocol for our backend and the peers; the JSON object of the command."""
    options = options or IKOptions()
    log = log or (lambda message: None)
    targets = make_targets(model, n, seed)
    log(f"{model.name}: {n} targets, backend {backend}")
    report = {
        "arm": model.name,
        "backend": backend,
        "n": n,
        "seed": seed,
        "tolerance_m": options.position_tolerance,
        "tolerance_rad": options.rotation_tolerance,
        "time_budget_ms": options.time_budget * 1e3,
        "qp_solver": options.qp_solver,
        # Wall-clock figures depend on what else runs: the 1-minute load average and the
        # number of CPUs, at the start, say how busy the machine was.
        "load_average_start": round(os.getloadavg()[0], 2),
        "cpu_count": os.cpu_count(),
    }
    report.update(run_ours(model, backend, targets, options))
    report["peers"] = {}
    for name in peers:
        log(f"{model.name}: peer {name}")
        try:
            report["peers"][name] = PEER_RUNNERS[name](model, targets, options)
        except Exception as exc:  # a peer library's own failure must not hide our figures
            report["peers"][name] = skipped(f"{type(exc).__name__}: {exc}")
        note = report["peers"][name].get("note")
        if note:
            log(f"{model.name}: peer {name} skipped: {note}")
    report["load_average_end"] = round(os.getloadavg()[0], 2)
    return report


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Silence C-level stdout/stderr (KDL, URDF parsers) so JSON output stays clean."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = {fd: os.dup(fd) for fd in (1, 2)}
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in saved:
            os.dup2(devnull, fd)
        yield
    finally:
        ctypes.CDLL(None).fflush(None)
        for fd, copy in saved.items():
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)
