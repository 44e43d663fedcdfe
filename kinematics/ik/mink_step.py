"""The bounded step of the ``mink`` IK backend: ``mink.solve_ik``'s QP, solved the cheapest exact
way (:mod:`kinematics.ik.mink_backend`).

The QP is mink's own (``H, c`` from the tasks' weighted residuals and Levenberg-Marquardt
terms, ``G dq <= h`` from :class:`mink.ConfigurationLimit`) integrated over ``dt = 1``. Most
steps meet the limits unconstrained, so the QP solver runs only when a limit binds, and the
held-joint step certified by its KKT conditions is tried before it. ``tests/test_ik.py`` checks
the result against ``mink.solve_ik`` itself.
"""

from __future__ import annotations

import warnings

import mink
import numpy as np
import qpsolvers
from scipy.linalg.lapack import dposv

from kinematics.ik.base import IKOptions
from kinematics.ik.bounded import _within

__all__ = ["BoundedMinkStep"]


class BoundedMinkStep:
    """``mink.solve_ik``'s displacement for a configuration and its joint limits.

    Args:
        configuration: The backend's mink configuration (the step reads its current ``q``).
        limit: The arm's :class:`mink.ConfigurationLimit` (hinge and slide joints only).
    """

    def __init__(self, configuration: mink.Configuration, limit: mink.ConfigurationLimit) -> None:
        mj = configuration.model
        self.configuration = configuration
        self.limit = limit
        self._limit_dof = np.array(limit.indices, dtype=int)
        limited_joints = [j for j in range(mj.njnt) if mj.jnt_limited[j]]
        self._limit_qpos = np.array([mj.jnt_qposadr[j] for j in limited_joints], dtype=int)
        self._limit_lower = limit.lower[self._limit_qpos]
        self._limit_upper = limit.upper[self._limit_qpos]
        self._limit_gain = limit.gain
        self._limit_lower_list = self._limit_lower.tolist()
        self._limit_upper_list = self._limit_upper.tolist()
        self._every_dof_limited_at_full_gain = limit.gain == 1.0 and np.array_equal(
            self._limit_dof, np.arange(mj.nv)
        )

    def __call__(
        self, tasks: list, options: IKOptions, first_residual: tuple | None = None
    ) -> np.ndarray | None:
        """The displacement ``dq`` of ``mink.solve_ik(configuration, tasks, dt=1, ...)``.

        The QP is mink's own (``H, c`` from the tasks' weighted residuals and LM terms,
        ``G dq <= h`` from :class:`mink.ConfigurationLimit`), assembled as ``mink.build_ik``
        does. Its unconstrained minimiser ``-H^-1 c`` is the QP solution whenever it meets
        ``G dq <= h``, which is most steps, so the QP solver (qpsolvers, ``options.qp_solver``)
        only runs when a limit binds. ``tests/test_ik.py`` checks this against ``mink.solve_ik``.
        ``first_residual`` is ``tasks[0].compute_qp_residual(configuration)`` when the caller
        already has it.
        """
        configuration = self.configuration
        jacobians, errors = [], []
        mu = options.damping
        for index, task in enumerate(tasks):
            if index == 0 and first_residual is not None:
                weighted_jacobian, weighted_error, task_mu = first_residual
            else:
                weighted_jacobian, weighted_error, task_mu = task.compute_qp_residual(configuration)
            jacobians.append(weighted_jacobian)
            errors.append(weighted_error)
            mu += task_mu
        W = jacobians[0] if len(jacobians) == 1 else np.vstack(jacobians)
        w = errors[0] if len(errors) == 1 else np.concatenate(errors)
        H = W.T @ W
        H.flat[:: H.shape[0] + 1] += mu
        g = w @ W
        c = -g
        _, dq, info = dposv(H, g)
        if info == 0:
            # mink's G dq <= h for hinge/slide joints, evaluated without building G and h.
            q = configuration.data.qpos
            if self._every_dof_limited_at_full_gain:
                if _within((q + dq).tolist(), self._limit_lower_list, self._limit_upper_list):
                    return dq
            else:
                q_limited = q[self._limit_qpos]
                step = dq[self._limit_dof]
                gain = self._limit_gain
                if (
                    (gain * (self._limit_lower - q_limited) <= step)
                    & (step <= gain * (self._limit_upper - q_limited))
                ).all():
                    return dq
        if self._every_dof_limited_at_full_gain:
            q = configuration.data.qpos
            if info == 0:
                held_step = self.held_step(q, W, w, mu)
                if held_step is not None:
                    return held_step
            # G = [I; -I] and h = [q_max - q; q - q_min]: the same QP with box bounds, which
            # the QP solvers handle natively.
            problem = qpsolvers.Problem(H, c, lb=self._limit_lower - q, ub=self._limit_upper - q)
        else:
            inequality = self.limit.compute_qp_inequalities(configuration, 1.0)
            problem = qpsolvers.Problem(H, c, inequality.G, inequality.h)
        if options.qp_solver == "osqp":
            import scipy.sparse as sp

            problem.P = sp.csc_matrix(problem.P)  # OSQP takes sparse matrices only
            with warnings.catch_warnings():
                # qpsolvers calls OSQP 1.1 in ways it warns about on every call; an unsolved
                # QP still shows as solution.found == False.
                warnings.simplefilter("ignore")
                solution = qpsolvers.solve_problem(
                    problem,
                    solver="osqp",
                    verbose=False,
                    polishing=False,
                    eps_abs=1e-10,
                    eps_rel=1e-10,
                    max_iter=4000,
                )
        else:
            solution = qpsolvers.solve_problem(problem, solver=options.qp_solver)
        return solution.x if solution.found else None

    def held_step(
        self, q: np.ndarray, W: np.ndarray, w: np.ndarray, mu: float
    ) -> np.ndarray | None:
        """The QP solution with the joints on a limit held there, if the KKT conditions hold.

        Zeroed Jacobian columns give ``dq_j = 0`` for the held joints and the reduced
        least-squares step for the others; it is the QP's solution when the others stay within
        their bounds and each held joint's multiplier ``r_j = W_j^T (w - W dq)`` pushes it
        outwards. ``None`` when no joint is on a limit or the conditions fail.
        """
        at_lower = q <= self._limit_lower
        at_upper = q >= self._limit_upper
        held = np.flatnonzero(at_lower | at_upper)
        if held.size == 0:
            return None
        W_reduced = W.copy()
        W_reduced[:, held] = 0.0
        H = W_reduced.T @ W_reduced
        H.flat[:: H.shape[0] + 1] += mu
        _, dq, info = dposv(H, w @ W_reduced)
        if info != 0:
            return None
        if not _within((q + dq).tolist(), self._limit_lower_list, self._limit_upper_list):
            return None
        multipliers = W[:, held].T @ (w - W @ dq)
        sides = np.where(at_upper[held], 1.0, -1.0)
        return dq if (sides * multipliers >= 0.0).all() else None
