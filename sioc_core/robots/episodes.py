"""Optimal episodes of a URDF model from Crocoddyl's FDDP (data for tests and demos)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from sioc_core.errors import ModelError
from sioc_core.robots.optional import INSTALL_HINT, as_vector, optional_module
from sioc_core.robots.urdf_model import URDFModel

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import ArrayLike, NDArray

    Array = NDArray[np.float64]

__all__ = ['Episode', 'plan_episode']


class Episode(NamedTuple):
    """One optimal episode from :func:`plan_episode`.

    Attributes
    ----------
    xs : ndarray (K, n)
        States ``x_0 … x_{K-1}`` of the pairs.
    us : ndarray (K, m)
        Torques ``u_0 … u_{K-1}``.
    x_end : ndarray (n,)
        Final state ``x_K = f(x_{K-1}, u_{K-1})`` (the terminal cost's argument).
    Vx : ndarray (K + 1, n)
        FDDP's value-function gradients ``V_x(x_k)``; at the optimum they are the
        costates ``λ_k`` of the PMP (eq. 6).
    iterations : int
        FDDP iterations.
    stop : float
        Crocoddyl's stopping criterion at the solution.
    converged : bool
        FDDP's own verdict.
    """

    xs: Array
    us: Array
    x_end: Array
    Vx: Array
    iterations: int
    stop: float
    converged: bool


def plan_episode(model: URDFModel, q_true: ArrayLike, x0: ArrayLike, steps: int, *,
                 terminal_weight: float = 1.0, maxiter: int = 1000, tol: float = 1e-22,
                 us_init: Sequence[ArrayLike] | None = None, nthreads: int = 1) -> Episode:
    """Optimal pairs of ``min Σ_{k<K} q_trueᵀF(x_k, u_k) + w_T·q_trueᵀF(x_K, 0)`` by FDDP.

    The problem is built in Crocoddyl on the model's own Pinocchio model, with
    ``IntegratedActionModelEuler`` at the model's ``dt`` (the same discrete dynamics as
    :meth:`URDFModel.f`) and full actuation. Weight mapping: a running Euler node costs
    ``dt · Σ_c w_c · ½ Σ_i a_ci r_ci²`` (cost weight ``w_c``, activation weights
    ``a_ci``), so with ``w_c = 1``:

    - ``ResidualModelState`` (``r = [q − q_ref; v]``), ``ActivationModelWeightedQuad``
      with ``a = q_true[:2nv] / dt``;
    - ``ResidualModelControl`` (``r = τ``), weighted with ``a = q_true[2nv:3nv] / dt``;
    - ``ResidualModelFrameTranslation`` (``r = p − target``), cost weight
      ``w = q_true[3nv] / dt`` (plain ``½‖r‖²``);

    and each feature's weight is ``dt·w_c·a_ci = q_true_i`` exactly. The terminal node
    (no ``dt``, no torque term) weighs the state and frame residuals by
    ``terminal_weight · q_true``, so ``λ_K = terminal_weight · Fx(x_K, 0)ᵀ q_true``.

    Parameters
    ----------
    model : URDFModel
    q_true : array_like, shape (n_f,)
        Weights in the model's feature order.
    x0 : array_like, shape (n,)
    steps : int
        Number of pairs ``K``.
    terminal_weight : float
        Scale of the terminal cost (0: none).
    maxiter, tol : int, float
        FDDP's iteration limit and ``th_stop``.
    us_init : sequence of array_like, optional
        Initial torques (default: quasi-static, gravity compensation at ``x0``).
    nthreads : int
        Crocoddyl's threads for the nodes' ``calc``/``calcDiff`` (its default is every
        core). One by default: its OpenMP threads spin, and on a machine shared with
        other work that made FDDP several times slower (benchmarks/RESULTS.md).

    Returns
    -------
    Episode

    Raises
    ------
    ModelError
        Crocoddyl missing, or ``q_true``/``x0`` of the wrong length.
    """
    croc = optional_module('crocoddyl', 'plan_episode')
    q = as_vector(q_true, model.n_f, 'q_true', f'one per feature, n_f={model.n_f}')
    x_start = as_vector(x0, model.n, 'x0', f'the state dimension n={model.n}')
    if steps < 1:
        msg = f'steps must be 1 or more, got {steps}'
        raise ModelError(msg)
    problem, running = _shooting_problem(croc, model, q, x_start, steps,
                                         float(terminal_weight), nthreads)
    solver = croc.SolverFDDP(problem)
    solver.th_stop = float(tol)
    xs_init = [x_start.copy() for _ in range(steps + 1)]
    init = (problem.quasiStatic(xs_init[:-1]) if us_init is None
            else [np.asarray(u, dtype=float) for u in us_init])
    _check_binaries(croc, running, model, x_start, np.asarray(init[0], dtype=float))
    converged = bool(solver.solve(xs_init, init, int(maxiter), False))
    xs = np.array(solver.xs, dtype=float)
    us = np.array(solver.us, dtype=float)
    return Episode(xs[:-1], us, xs[-1], np.array(solver.Vx, dtype=float), int(solver.iter),
                   float(solver.stop), converged)


def _costs(croc: Any, state: Any, model: URDFModel, q: Array, scale: float,
           with_control: bool) -> Any:
    """The cost sum of one node: ``scale·q`` on the state, torque and frame residuals."""
    nv = model.nv
    x_ref = np.concatenate((model.q_ref, np.zeros(nv)))
    total = croc.CostModelSum(state, nv)
    total.addCost('state', croc.CostModelResidual(
        state, croc.ActivationModelWeightedQuad(q[:2 * nv] * scale),
        croc.ResidualModelState(state, x_ref, nv)), 1.0)
    if with_control:
        total.addCost('control', croc.CostModelResidual(
            state, croc.ActivationModelWeightedQuad(q[2 * nv:3 * nv] * scale),
            croc.ResidualModelControl(state, nv)), 1.0)
    if model.frame_id is not None:
        total.addCost('frame', croc.CostModelResidual(
            state, croc.ResidualModelFrameTranslation(state, model.frame_id,
                                                      model.target, nv)),
            float(q[3 * nv]) * scale)
    return total


def _shooting_problem(croc: Any, model: URDFModel, q: Array, x_start: Array, steps: int,
                      terminal_weight: float, nthreads: int) -> tuple[Any, Any]:
    """Crocoddyl's shooting problem of :func:`plan_episode`, and its running node."""
    state = croc.StateMultibody(model.pin_model)
    actuation = croc.ActuationModelFull(state)
    running = croc.IntegratedActionModelEuler(
        croc.DifferentialActionModelFreeFwdDynamics(
            state, actuation, _costs(croc, state, model, q, 1.0 / model.dt, True)),
        model.dt)
    terminal = croc.IntegratedActionModelEuler(
        croc.DifferentialActionModelFreeFwdDynamics(
            state, actuation, _costs(croc, state, model, q, terminal_weight, False)), 0.0)
    problem = croc.ShootingProblem(x_start, [running] * steps, terminal)
    problem.nthreads = max(1, int(nthreads))
    return problem, running


def _check_binaries(croc: Any, running: Any, model: URDFModel, x: Array, u: Array) -> None:
    """Refuse a Crocoddyl whose compiled Pinocchio differs from the one imported.

    Crocoddyl's wheels link the libpinocchio they were built with; beside another one
    they read its models wrongly (measured: crocoddyl 3.2.1 with pin 4.1.0 gives other
    accelerations than Pinocchio's own ABA, or crashes), so one step is compared first.
    """
    data = running.createData()
    running.calc(data, x, u)
    mine = model.f(x, u)
    if not np.allclose(np.asarray(data.xnext, dtype=float), mine, rtol=1e-9, atol=1e-12):
        pin = model._pin
        msg = (f'crocoddyl {getattr(croc, "__version__", "?")} and pinocchio '
               f'{getattr(pin, "__version__", "?")} disagree on the dynamics (binary '
               f'mismatch); {INSTALL_HINT} (it pins compatible versions)')
        raise ModelError(msg)
