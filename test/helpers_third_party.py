"""Optimal data made by other people's software, for the certificate's tests.

python-control's optimal module (``control.optimal.solve_ocp``: one finite-horizon
problem, or a receding-horizon MPC loop that re-solves it at every step) and Crocoddyl's
own API (``ActionModel`` / ``ShootingProblem`` / ``SolverFDDP``), each with the knobs a
user turns: the solver's tolerance, the horizon, the integrator, the robot.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import ArrayLike, NDArray

    Array = NDArray[np.float64]

#: Paper simulation 1 (config/sim1.yaml): B has rank 1.
SIM1_A = np.array([[0.9654, 5.4572, 0.0], [-0.0013, 0.9545, 0.0], [-0.0038, 5.5437, 1.0]])
SIM1_B = np.array([[0.0284, 0.0142], [0.020, 0.010], [0.056, 0.028]])
SIM1_Q = np.array([1.0, 4.0, 2.0, 3.0, 1.0])


def solve_ocp(A: ArrayLike, B: ArrayLike, q: ArrayLike, x0: ArrayLike, horizon: int, *,
              terminal: ArrayLike | None = None, u_max: float | None = None,
              options: dict[str, Any] | None = None, method: str = 'SLSQP') -> tuple[Array, Array]:
    """``control.optimal.solve_ocp`` on ``x⁺ = A x + B u``, cost ``Σ ½(xᵀQx + uᵀRu)``.

    ``q = [diag Q, diag R]`` (sioc's diagonal features ``½x_i²``, ``½u_j²``); ``terminal``
    a terminal cost matrix ``½ xᵀ P x``; ``u_max`` a symmetric input box. Returns the
    pairs ``(x_k, u_k)``, ``k < horizon`` (states re-simulated from the inputs, as a
    shooting method does).
    """
    import control
    import control.optimal as opt

    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    n, m = B.shape
    qa = np.asarray(q, dtype=float)
    sys = control.ss(A, B, np.eye(n), np.zeros((n, m)), dt=1)
    cost = opt.quadratic_cost(sys, np.diag(qa[:n]) / 2.0, np.diag(qa[n:]) / 2.0)
    term = None if terminal is None else opt.quadratic_cost(sys, np.asarray(terminal) / 2.0,
                                                            None)
    constraints = [] if u_max is None else [opt.input_range_constraint(
        sys, -u_max * np.ones(m), u_max * np.ones(m))]
    timepts = np.arange(horizon + 1)
    res = opt.solve_ocp(sys, timepts, np.asarray(x0, dtype=float), cost, constraints,
                        terminal_cost=term, minimize_method=method,
                        minimize_options=options or {})
    us = np.asarray(res.inputs, dtype=float).T[:horizon]
    xs = [np.asarray(x0, dtype=float)]
    for u in us[:-1]:
        xs.append(A @ xs[-1] + B @ u)
    return np.array(xs), us


def mpc_loop(A: ArrayLike, B: ArrayLike, q: ArrayLike, x0: ArrayLike, horizon: int,
             steps: int, *, terminal: ArrayLike | None = None,
             options: dict[str, Any] | None = None) -> tuple[Array, Array]:
    """A receding-horizon loop: at each step ``solve_ocp`` over ``horizon``, apply ``u_0``."""
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    x = np.asarray(x0, dtype=float)
    xs, us = [], []
    for _ in range(steps):
        _x, u = solve_ocp(A, B, q, x, horizon, terminal=terminal, options=options)
        xs.append(x)
        us.append(u[0])
        x = A @ x + B @ u[0]
    return np.array(xs), np.array(us)


def lqr_cost_to_go(A: ArrayLike, B: ArrayLike, q: ArrayLike) -> Array:
    """``P`` of the infinite-horizon LQR of ``½(xᵀQx + uᵀRu)`` (``½ xᵀPx``): the MPC
    terminal cost that makes any horizon the LQR law."""
    from scipy.linalg import solve_discrete_are

    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    n = A.shape[0]
    qa = np.asarray(q, dtype=float)
    return np.asarray(solve_discrete_are(A, B, np.diag(qa[:n]), np.diag(qa[n:])))


def crocoddyl_episode(robot: str, q: ArrayLike, x0: ArrayLike, steps: int, *,
                      dt: float = 0.01, frame: str | None = None,
                      target: ArrayLike | None = None, q_ref: ArrayLike | None = None,
                      integrator: str = 'euler', th_stop: float = 1e-20,
                      maxiter: int = 400) -> tuple[Array, Array]:
    """An FDDP episode of ``example_robot_data.load(robot)`` built with Crocoddyl's API.

    Running cost ``Σ_i q_i F_i`` in sioc's ``joint_quadratic`` order, written the way a
    Crocoddyl user writes it: ``ResidualModelState`` (reference ``[q_ref; 0]``) and
    ``ResidualModelControl`` weighted by ``ActivationModelWeightedQuad``, and
    ``ResidualModelFrameTranslation``; each sioc weight is ``dt · w_c · a_ci``. The
    terminal node weighs the state and frame terms as the running ones (no ``dt``).
    ``integrator``: ``euler`` (``IntegratedActionModelEuler``) or ``rk4``
    (``IntegratedActionModelRK``). Returns ``K = steps`` pairs.
    """
    import crocoddyl
    import example_robot_data

    rmodel = example_robot_data.load(robot).model
    nv = int(rmodel.nv)
    qa = np.asarray(q, dtype=float)
    state = crocoddyl.StateMultibody(rmodel)
    actuation = crocoddyl.ActuationModelFull(state)
    ref = np.concatenate((np.zeros(nv) if q_ref is None else np.asarray(q_ref), np.zeros(nv)))
    fid = None if frame is None else rmodel.getFrameId(frame)

    def costs(scale: float, control: bool) -> Any:
        total = crocoddyl.CostModelSum(state, nv)
        total.addCost('x', crocoddyl.CostModelResidual(
            state, crocoddyl.ActivationModelWeightedQuad(qa[:2 * nv] * scale),
            crocoddyl.ResidualModelState(state, ref, nv)), 1.0)
        if control:
            total.addCost('u', crocoddyl.CostModelResidual(
                state, crocoddyl.ActivationModelWeightedQuad(qa[2 * nv:3 * nv] * scale),
                crocoddyl.ResidualModelControl(state, nv)), 1.0)
        if fid is not None:
            total.addCost('ee', crocoddyl.CostModelResidual(
                state, crocoddyl.ResidualModelFrameTranslation(
                    state, fid, np.asarray(target, dtype=float), nv)), float(qa[3 * nv]) * scale)
        return total

    def integrated(dam: Any, step: float) -> Any:
        if integrator == 'rk4':
            return crocoddyl.IntegratedActionModelRK(dam, crocoddyl.RKType.four, step)
        return crocoddyl.IntegratedActionModelEuler(dam, step)

    running = integrated(crocoddyl.DifferentialActionModelFreeFwdDynamics(
        state, actuation, costs(1.0 / dt, True)), dt)
    terminal = integrated(crocoddyl.DifferentialActionModelFreeFwdDynamics(
        state, actuation, costs(1.0, False)), 0.0)
    start = np.asarray(x0, dtype=float)
    problem = crocoddyl.ShootingProblem(start, [running] * steps, terminal)
    problem.nthreads = 1
    solver = crocoddyl.SolverFDDP(problem)
    solver.th_stop = th_stop
    xs_init = [start.copy() for _ in range(steps + 1)]
    solver.solve(xs_init, problem.quasiStatic(xs_init[:-1]), maxiter, False)
    return np.array(solver.xs, dtype=float)[:-1], np.array(solver.us, dtype=float)


def mpc_gain(A: ArrayLike, B: ArrayLike, q: ArrayLike, horizon: int,
             terminal: ArrayLike | None = None) -> Array:
    """The exact receding-horizon gain (``u = −K x``): ``horizon`` Riccati steps from
    ``P_T = terminal`` (0 by default), the law an exact MPC solver applies."""
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    n = A.shape[0]
    qa = np.asarray(q, dtype=float)
    Q, R = np.diag(qa[:n]), np.diag(qa[n:])
    P = np.zeros((n, n)) if terminal is None else np.asarray(terminal, dtype=float)
    K = np.zeros((B.shape[1], n))
    for _ in range(horizon):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ (A - B @ K)
    return K


def closed_loop(A: ArrayLike, B: ArrayLike, K: ArrayLike, x0: ArrayLike,
                steps: int, u_max: float | None = None) -> tuple[Array, Array]:
    """``u = clip(−K x)``, ``x⁺ = A x + B u``: the pairs of ``steps`` steps."""
    A, B, K = (np.asarray(a, dtype=float) for a in (A, B, K))
    x = np.asarray(x0, dtype=float)
    xs, us = [], []
    for _ in range(steps):
        u = -K @ x
        if u_max is not None:
            u = np.clip(u, -u_max, u_max)
        xs.append(x)
        us.append(u)
        x = A @ x + B @ u
    return np.array(xs), np.array(us)
