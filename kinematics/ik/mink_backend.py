"""Backend ``mink``: differential IK by mink over a MuJoCo model built from the same URDF.

Same interface and error measure as the ``qp`` backend (:mod:`kinematics.ik.qp`), a different
kinematics engine: a second, independent implementation that the tests compare against the
first. The MuJoCo model is compiled from the arm config's URDF once per solver:

* ``package://`` and relative mesh paths are rewritten to absolute paths (MuJoCo resolves
  neither), and a ``<mujoco><compiler discardvisual="true" fusestatic="false"
  strippath="false"/></mujoco>`` block is added: ``fusestatic="false"`` keeps the bodies of
  links on fixed joints (``panda_hand_tcp``, ``tool0``), so the tool frame exists;
* locked joints become fixed joints at their locked value, so the MuJoCo model has exactly the
  arm's joints;
* a site :data:`kinematics.model.TOOL_FRAME` is attached to the tool body at
  ``T_flange_tool``, and the root body is placed at ``T_world_base``.

A solve is the ``qp`` backend's scheme (:mod:`kinematics.ik.qp`) with mink's step:

* descents of unconstrained mink steps: the Gauss-Newton step of mink's ``FrameTask``
  residual with its Levenberg-Marquardt damping (``mink.solve_ik`` at ``dt = 1`` without the
  limit rows), from the seed and then from the rows of the same restart table as the ``qp``
  backend (:meth:`kinematics.ik.base.IKSolver.restarts`, uniform in the whole joint box);
* a converged descent has its hinge joints wrapped by whole turns into the limits; within them
  it is the solution (if ``accept`` takes it); just outside them, the joints beyond are held on
  their limits while the others descend again, then a bounded descent polishes it; further
  outside, it is rejected and the next restart runs, until the budget or ``max_restarts`` ends.

Why: bounded at every step, mink's descents stalled at limit-bound local optima (98.5% of 200
Panda targets in 5 ms); unconstrained and sorted afterwards, 99.85% of 2000 (CPU clock, load
11), at 17 us an iteration: the residual is mink's own, computed with mink's compiled Lie-group
operations without its Python layers (:meth:`MinkIK._residual`, checked against
``FrameTask.compute_qp_residual``), and the normal equations are solved by one compiled call
(:func:`kinematics.ik.search.damped_step`).

The bounded step (the polish, and every step when a posture task is set) is the step of
``mink.solve_ik`` (FrameTask with Levenberg-Marquardt damping, ConfigurationLimit as inequality
constraints) integrated over ``dt = 1``. The QP is mink's own, solved the cheapest exact way,
as in the ``qp`` backend: its unconstrained minimiser when that meets the limits; the reduced
step with the joints on a limit held there when the KKT conditions certify it; otherwise
qpsolvers (daqp or osqp) on the same QP, with the limits as box bounds when every joint is
limited at gain 1 (then mink's ``G dq <= h`` is exactly a box). ``tests/test_ik.py`` checks the
step against ``mink.solve_ik`` itself.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import mink
import mujoco
import numpy as np
import pinocchio as pin

try:  # mink's compiled Lie-group operations (mink >= 1.3), else its Python residual
    from mink.lie import _lie_ops_c as _lie
except ImportError:  # pragma: no cover (the pinned mink has them)
    _lie = None

from kinematics.exceptions import ConfigError
from kinematics.ik.base import Accept, IKOptions, IKResult, IKSolver, budget_clock, clock
from kinematics.ik.bounded import _ON_LIMIT
from kinematics.ik.mink_model import build_mujoco_model
from kinematics.ik.mink_step import BoundedMinkStep
from kinematics.ik.search import damped_step, into_limits
from kinematics.model import TOOL_FRAME, RobotModel

_STALL_WINDOW = 4  # iterations over which the error must halve, or the descent restarts
_STALL_RATIO = 0.5
# The unconstrained descents' stall window: they are restarted sooner, as each iteration costs
# 25-30 us here; on 600 Panda targets 3 took the 99.5th percentile of iterations a solve from
# 154 to 114 against 4 (2: 217, good descents cut short).
_FREE_STALL_WINDOW = 3
_LM_DAMPING = 0.05  # mink FrameTask lm_damping: mu = 0.05 |e|^2 (the qp backend's 0.1 E)
_LIMIT_GAIN = 1.0  # mink ConfigurationLimit gain: a step may close the whole gap to a limit
FREE_POLISH_MARGIN = 0.2  # [rad or m] a free descent this far outside the limits is polished
POLISH_ITERATIONS = 20  # bounded iterations of one polish
HOLD_ROUNDS = 2  # descents with the joints beyond their limits held, after convergence


class MinkIK(IKSolver):
    """mink differential IK on a MuJoCo model of the arm, with random restarts.

    Args:
        model: The arm.
    """

    name = "mink"

    def __init__(self, model: RobotModel) -> None:
        super().__init__(model)
        self.mj_model = build_mujoco_model(model)
        mj = self.mj_model
        joint_names = [mj.joint(i).name for i in range(mj.njnt)]
        missing = [name for name in model.joint_names if name not in joint_names]
        if missing or mj.nq != model.nq or mj.nv != model.nq:
            raise ConfigError(
                f"MuJoCo model joints {joint_names} do not match the arm's "
                f"{list(model.joint_names)}",
                file=model.config.file,
                field="urdf",
            )
        # The model's q is MuJoCo's qpos as is: check that the joint orders agree.
        qpos_index = [int(mj.joint(name).qposadr[0]) for name in model.joint_names]
        if qpos_index != list(range(model.nq)):
            # Both parse the URDF tree depth-first; a serial arm gives the same order.
            raise ConfigError(
                f"MuJoCo joint order {joint_names} differs from the model's "
                f"{list(model.joint_names)}",
                file=model.config.file,
                field="urdf",
            )
        self._q_min = np.array(model.q_min)
        self._q_max = np.array(model.q_max)
        self.configuration = mink.Configuration(mj)
        self._task = mink.FrameTask(
            TOOL_FRAME,
            "site",
            position_cost=1.0,
            orientation_cost=1.0,
            gain=1.0,
            lm_damping=_LM_DAMPING,
        )
        if mj.neq:
            raise ConfigError(
                "the mink backend needs an arm without equality constraints",
                file=model.config.file,
                field="urdf",
            )
        limit = mink.ConfigurationLimit(mj, gain=_LIMIT_GAIN)
        self._limits = [limit]
        hinge_or_slide = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        if any(int(mj.jnt_type[j]) not in hinge_or_slide for j in range(mj.njnt)):
            raise ConfigError(
                "the mink backend supports hinge and slide joints only",
                file=model.config.file,
                field="urdf",
            )
        self._bounded = BoundedMinkStep(self.configuration, limit)
        self._site_id = mj.site(TOOL_FRAME).id
        self._jacobian = np.empty((6, mj.nv))
        self._step_work = (np.empty((mj.nv, mj.nv)), np.empty((mj.nv, mj.nv)), np.empty(mj.nv),
                           np.empty(mj.nv))  # fmt: skip
        hinge = int(mujoco.mjtJoint.mjJNT_HINGE)
        self._revolute_q = np.array(
            [int(mj.jnt_type[j]) == hinge for j in range(mj.njnt)], dtype=np.int64
        )
        self._default_options = IKOptions()

    def _to_mujoco(self, q: np.ndarray) -> np.ndarray:
        """MuJoCo ``qpos`` of a model configuration (same order, checked at construction)."""
        return np.array(q, dtype=float)

    def solve(
        self,
        T_world_target: np.ndarray,
        q_seed: np.ndarray,
        options: IKOptions | None = None,
        accept: Accept | None = None,
    ) -> IKResult:
        t_start = clock()
        options = options or self._default_options
        T = self.check_target(T_world_target)
        q = self.check_seed(q_seed)
        tick = budget_clock(options)  # the clock the budget is counted on
        deadline = tick() + options.time_budget
        self._task.set_target(self.se3(T))
        tasks = [self._task]
        if options.posture_weight > 0.0:
            posture = mink.PostureTask(self.mj_model, cost=0.0)  # cost set per iteration
            q_posture = self.posture(options)
            posture.set_target(self._to_mujoco(q_posture))
            tasks.append(posture)

        if options.posture_weight > 0.0:  # every step bounded, as the qp backend does then
            descend = lambda q: self._descend(q, T, tasks, options, deadline, tick)  # noqa: E731
        else:
            descend = lambda q: self._descend_free(q, T, tasks, options, deadline, tick)  # noqa: E731
        q, success, iterations, _ = self._descents_with_restarts(
            q, descend, options, deadline, tick, accept, from_table=options.posture_weight == 0.0
        )
        # Measured by Pinocchio like every backend (MuJoCo's FK agrees to ~1e-15).
        result = self._result(q, T, options, iterations, t_start)
        if accept is not None and not success:
            # Every solution found was refused (the seed, kept as the best q, may be one).
            result = result._replace(success=False)
        return result

    def _descend(
        self,
        q: np.ndarray,
        T: np.ndarray,
        tasks: list,
        options: IKOptions,
        deadline: float,
        tick: Callable[[], float],
        max_iterations: int | None = None,
    ) -> tuple[np.ndarray, bool, int, float, tuple[float, float] | None]:
        """One mink descent from ``q``, every step bounded by the limits, of at most
        ``max_iterations`` (default ``options.max_iterations``): as
        :meth:`kinematics.ik.qp.QPIK._descend`."""
        max_iterations = max_iterations or options.max_iterations
        configuration = self.configuration
        p_target, R_target = T[:3, 3], T[:3, :3]
        position_tolerance_sq = options.position_tolerance**2
        rotation_tolerance_sq = options.rotation_tolerance**2
        check_sq = 4.0 * (position_tolerance_sq + rotation_tolerance_sq)
        q_min, q_max = self._q_min, self._q_max
        configuration.update(self._to_mujoco(q))
        best_sq, best_q = math.inf, q
        window_sq = math.inf
        used = max_iterations
        frame_task = tasks[0]
        posture_task = tasks[1] if len(tasks) > 1 else None
        posture_scale = 0.5 * options.posture_weight
        for iteration in range(max_iterations):
            q = configuration.q  # a copy of data.qpos
            # mink's frame residual is -log6(T_target^-1 T): its norm is the rotation angle and,
            # to second order in that angle, the position error. It drives best-q tracking and
            # stall detection; success is decided on the exact errors.
            residual = frame_task.compute_qp_residual(configuration)
            error_sq = residual[1].dot(residual[1])
            if posture_task is not None:
                # Scaled by the error, as in the qp backend: it picks the branch far from the
                # target and fades out near it, so the tolerance is still reached.
                posture_task.set_cost(math.sqrt(posture_scale * error_sq))
            if error_sq < best_sq:
                best_sq, best_q = error_sq, q
            if error_sq <= check_sq:
                position_sq, rotation_sq = self._tool_errors_sq(p_target, R_target)
                if position_sq <= position_tolerance_sq and rotation_sq <= rotation_tolerance_sq:
                    return q, True, iteration + 1, error_sq, (position_sq, rotation_sq)
            if iteration % _STALL_WINDOW == 0:
                if iteration and error_sq > _STALL_RATIO * window_sq:
                    used = iteration + 1
                    break
                window_sq = error_sq
            if tick() >= deadline:
                used = iteration + 1
                break
            dq = self.step(tasks, options, residual)
            if dq is None:
                used = iteration + 1
                break
            # Hinge and slide joints only (checked at construction): integration is addition.
            # The QP keeps q inside its limits; the clamp removes the last rounding error.
            q_next = np.minimum(np.maximum(q + dq, q_min), q_max)
            # A bounded step ends on its limits up to rounding: put it exactly on them, so the
            # next step can hold those joints (MinkIK._held_step).
            q_next[q_next <= q_min + _ON_LIMIT] = q_min[q_next <= q_min + _ON_LIMIT]
            q_next[q_next >= q_max - _ON_LIMIT] = q_max[q_next >= q_max - _ON_LIMIT]
            configuration.update(q_next)
        return best_q, False, used, best_sq, None

    def _descend_free(
        self,
        q: np.ndarray,
        T: np.ndarray,
        tasks: list,
        options: IKOptions,
        deadline: float,
        tick: Callable[[], float],
        held: np.ndarray | None = None,
        hold_rounds: int | None = None,
    ) -> tuple[np.ndarray, bool, int, float, tuple[float, float] | None]:
        """One descent of unconstrained mink steps (the QP without its limit rows), with the
        limits handled on convergence as the ``qp`` backend handles them: hinge joints wrapped
        by whole turns into their limits; within them it is the solution; just outside them
        (by at most :data:`FREE_POLISH_MARGIN`), a bounded descent (:meth:`_descend`) from the
        clamped configuration polishes it into the box; else it is rejected (the next restart
        runs). Bounded at every step, descents stall at limit-bound local optima (the panda's
        misses, measured); unconstrained, they converge and are sorted afterwards. Before the
        polish, as in :func:`kinematics.ik.search.search`, the joints beyond their limits are
        put on them and ``held`` (their Jacobian columns zeroed) while the others descend
        again, up to ``hold_rounds`` times: a redundant arm slides along its self-motion into
        the box.

        Returns:
            As :meth:`_descend`; the q returned is within the limits.
        """
        configuration = self.configuration
        data = configuration.data
        p_target, R_target = T[:3, 3], T[:3, :3]
        position_tolerance_sq = options.position_tolerance**2
        rotation_tolerance_sq = options.rotation_tolerance**2
        check_sq = 4.0 * (position_tolerance_sq + rotation_tolerance_sq)
        frame_task = tasks[0]
        mj_model = self.mj_model
        residual = self._residual if _lie is not None else None
        target = frame_task.transform_target_to_world.wxyz_xyz
        lm_damping = frame_task.lm_damping
        configuration.update(self._to_mujoco(q))
        window_sq = math.inf
        max_iterations = options.max_iterations
        used = max_iterations
        mu_constant = options.damping
        H, L, y, dq = self._step_work
        hold_rounds = HOLD_ROUNDS if hold_rounds is None else hold_rounds
        for iteration in range(max_iterations):
            if residual is not None:
                W, w = residual(target)
                task_mu = lm_damping * w.dot(w)
            else:
                W, w, task_mu = frame_task.compute_qp_residual(configuration)
            if held is not None:
                W[:, held] = 0.0
            error_sq = w.dot(w)
            if error_sq <= check_sq:
                position_sq, rotation_sq = self._tool_errors_sq(p_target, R_target)
                if position_sq <= position_tolerance_sq and rotation_sq <= rotation_tolerance_sq:
                    return self._into_box(
                        configuration.q, T, tasks, options, deadline, tick, iteration + 1,
                        error_sq, (position_sq, rotation_sq), held, hold_rounds,
                    )  # fmt: skip
            if iteration % _FREE_STALL_WINDOW == 0:
                if iteration and error_sq > _STALL_RATIO * window_sq:
                    used = iteration + 1
                    break
                window_sq = error_sq
            if tick() >= deadline:
                used = iteration + 1
                break
            if not damped_step(W, w, mu_constant + task_mu, H, L, y, dq):
                used = iteration + 1
                break
            # Hinge and slide joints: integration is addition. What configuration.update
            # runs, without its Python layers (the arm has no equality constraints).
            data.qpos += dq
            mujoco.mj_kinematics(mj_model, data)
            mujoco.mj_comPos(mj_model, data)
        return self._clamped(configuration.q), False, used, math.inf, None

    def _tool_errors_sq(self, p_target: np.ndarray, R_target: np.ndarray) -> tuple[float, float]:
        """The tool site's exact squared position [m^2] and rotation [rad^2] errors at the
        current configuration (success is decided on these, not on mink's residual)."""
        data, site_id = self.configuration.data, self._site_id
        d = p_target - data.site_xpos[site_id]
        r = pin.log3(R_target.dot(data.site_xmat[site_id].reshape(3, 3).T))
        return float(d.dot(d)), float(r.dot(r))

    @staticmethod
    def se3(T: np.ndarray) -> mink.SE3:
        """``mink.SE3.from_matrix(T)``, through mink's compiled conversion where it has one
        (5 us against 10-15 us; the same ``wxyz_xyz`` to 1e-15, tested)."""
        if _lie is None:  # pragma: no cover (the pinned mink has it)
            return mink.SE3.from_matrix(T)
        R = np.ascontiguousarray(T[:3, :3]).reshape(9)
        return mink.SE3(wxyz_xyz=_lie.xmat_xpos_to_wxyz_xyz(R, np.ascontiguousarray(T[:3, 3])))

    def _residual(self, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """mink's ``FrameTask`` residual at the current configuration, as
        ``compute_qp_residual`` computes it with mink's own compiled Lie-group operations
        (``mink.lie._lie_ops_c``), without its Python layers: 8 us against 22 us an iteration.
        Returned negated, ``(-W, -w)`` (the same normal equations); unit costs and gain, as
        this backend's task has them. ``tests/test_ik.py`` checks it against mink's.

        Args:
            target: The task's target pose, mink's ``wxyz_xyz``.
        """
        data, site_id, jacobian = self.configuration.data, self._site_id, self._jacobian
        mujoco.mj_jacSite(self.mj_model, data, jacobian[:3], jacobian[3:], site_id)
        xmat = data.site_xmat[site_id]
        frame = _lie.xmat_xpos_to_wxyz_xyz(xmat, data.site_xpos[site_id])
        # MuJoCo's Jacobian is world-aligned at the site; A_fw turns it into the body one.
        body_jacobian = _lie.se3_rotation_adjoint_from_xmat(xmat) @ jacobian
        T_target_frame = _lie.se3_inverse_multiply(target, frame)
        return _lie.se3_jlog(T_target_frame) @ body_jacobian, _lie.se3_rminus(target, frame)

    def _into_box(
        self,
        q: np.ndarray,
        T: np.ndarray,
        tasks: list,
        options: IKOptions,
        deadline: float,
        tick: Callable[[], float],
        used: int,
        error_sq: float,
        errors_sq: tuple[float, float],
        held: np.ndarray | None,
        hold_rounds: int,
    ) -> tuple[np.ndarray, bool, int, float, tuple[float, float] | None]:
        """A converged unconstrained descent's ``q`` sorted against the limits (see
        :meth:`_descend_free`); ``held`` the joints it held."""
        excess = into_limits(q, self._q_min, self._q_max, self._revolute_q)
        if excess == 0.0:
            return q, True, used, error_sq, errors_sq
        if excess > FREE_POLISH_MARGIN:
            # Rejected at once: holding such a q rescued 35 of 171 on 500 Panda targets, at 88
            # iterations each, where a restart finds a solution every 17 iterations or so.
            return self._clamped(q), False, used, math.inf, None
        if hold_rounds > 0:
            # Those held stay held: the joints that leave the box in a round join them.
            outside = np.flatnonzero((q < self._q_min) | (q > self._q_max))
            held = outside if held is None else np.union1d(held, outside)
            q_held, success, more, held_sq, held_errors = self._descend_free(
                self._clamped(q), T, tasks, options, deadline, tick, held, hold_rounds - 1
            )
            if success:
                return q_held, True, used + more, held_sq, held_errors
            used += more  # and polish the first converged q, as the qp backend does
        q, success, polish_used, polish_sq, errors_sq = self._descend(
            self._clamped(q), T, tasks, options, deadline, tick, POLISH_ITERATIONS
        )
        return q, success, used + polish_used, polish_sq if success else math.inf, errors_sq

    def _clamped(self, q: np.ndarray) -> np.ndarray:
        return np.minimum(np.maximum(q, self._q_min), self._q_max)

    def step(
        self, tasks: list, options: IKOptions, first_residual: tuple | None = None
    ) -> np.ndarray | None:
        """The displacement ``dq`` of ``mink.solve_ik(configuration, tasks, dt=1, ...)``
        (:class:`kinematics.ik.mink_step.BoundedMinkStep`)."""
        return self._bounded(tasks, options, first_residual)
