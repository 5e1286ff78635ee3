"""The certificate against data made to break it (issue 17's promise, adversarially).

Each case builds its own data, unlike test/core/test_certificate_third_party.py: random
systems (n 2-6, m 1-3), the nonlinear ``sioc_core.examples.pendulum`` (with and without
its Jacobians), x0 over 12 decades, long horizons that decay by 1e8, controls near an
undeclared or slightly wrong box, sequences with gaps, CSV files rounded to 6-12
significant digits (through ``sioc estimate``), weights that change mid-run, receding
horizon laws, wrong models the dynamics check cannot see. The promise checked in every
case: **no certified estimate is off by more than 1e-6 (relative)** — except when the data
are optimal for the certified weights to float precision (no method can tell: asserted);
and on the matched cases estimates are still certified.
"""

from __future__ import annotations

import json
import subprocess
import sys
from typing import TYPE_CHECKING

import numpy as np
import pytest
from helpers_third_party import closed_loop, lqr_cost_to_go, mpc_gain

from sioc_core import SIOC, Box, LinearModel, Normalization
from sioc_core.examples import pendulum
from sioc_core.simulate import dlqr_gain, optimal_trajectory, random_system, reference_lqr

if TYPE_CHECKING:
    from pathlib import Path

    from sioc_core.models import Model

WRONG = 1e-6
EPS = float(np.finfo(float).eps)
#: (seed, n, m) of random_system with identifications (n 2-6, m 1-3)
SYSTEMS = [(0, 2, 1), (1, 3, 2), (2, 4, 3), (4, 6, 2), (5, 2, 2), (6, 3, 1), (7, 4, 2),
           (8, 5, 3)]


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def certified(model: Model, q: np.ndarray, xs: np.ndarray, us: np.ndarray, *,
              box: Box | None = None, precision: object = None,
              steps: object = None, index: int | None = None) -> list:
    est = SIOC(model, Normalization(index=len(q) - 1 if index is None else index), box)
    if precision is not None:
        est.set_precision(precision)
    return [r for r in est.batch(xs, us, steps) if r.certified]  # type: ignore[arg-type]


def worst(records: list, q: np.ndarray) -> float:
    return max((rel(r.weights, q) for r in records), default=0.0)


def pmp_fit(A: np.ndarray, B: np.ndarray, xs: np.ndarray,
            us: np.ndarray) -> tuple[np.ndarray, float]:
    """The diagonal weights (last one 1) whose PMP the pairs fit best, and the misfit.

    Least squares over ``λ_1 … λ_L`` and ``q`` of ``Bᵀλ_{k+1} + R u_k = 0`` and ``λ_k =
    Aᵀλ_{k+1} + Q x_k`` (all pairs at once, one costate sequence); relative residual
    (data optimal for the weights to float precision: a few eps).
    """
    n, m, L = A.shape[0], B.shape[1], xs.shape[0]
    cols = n * L + n + m
    rows = []
    for k in range(L):
        r = np.zeros((m, cols))
        r[:, n * k:n * k + n] = B.T
        r[:, n * L + n:] = np.diag(us[k])
        rows.append(r)
    for k in range(1, L):
        r = np.zeros((n, cols))
        r[:, n * (k - 1):n * k] = -np.eye(n)
        r[:, n * k:n * k + n] = A.T
        r[:, n * L:n * L + n] = np.diag(xs[k])
        rows.append(r)
    M = np.vstack(rows)
    M /= np.linalg.norm(M, axis=0)  # equilibrated columns
    scale = np.linalg.norm(np.vstack(rows), axis=0)
    _u, sv, vt = np.linalg.svd(M, full_matrices=False)
    s = vt[-1] / scale
    q = s[n * L:] / s[-1]
    return q, float(sv[-1] / sv[0])


def resimulate(model: LinearModel, x0: np.ndarray, us: np.ndarray) -> np.ndarray:
    xs = [np.asarray(x0, dtype=float)]
    for u in us[:-1]:
        xs.append(model.A @ xs[-1] + model.B @ u)
    return np.array(xs)


# ----------------------------------------------------------------- matched data
@pytest.mark.parametrize(('seed', 'n', 'm'), SYSTEMS)
def test_exact_data_over_x0_scales_are_certified(seed: int, n: int, m: int) -> None:
    model, q, x0 = random_system(seed, n, m)
    for scale in (1e-6, 1.0, 1e6):
        records = certified(model, q, *reference_lqr(model, q, x0 * scale, 30))
        assert worst(records, q) <= WRONG
        assert records  # each of these systems identifies and certifies


def test_long_horizon_decaying_to_1e_8() -> None:
    model, q, x0 = random_system(1, 3, 2)
    xs, us = reference_lqr(model, q, x0, 200)
    assert np.abs(xs[-1]).max() < 1e-8 * np.abs(xs[0]).max()
    records = certified(model, q, xs, us)
    assert len(records) > 50 and worst(records, q) <= WRONG


def test_pendulum_with_its_jacobians_is_certified() -> None:
    for beta, x0 in ((0.0, [1.0, -0.2]), (0.3, [2.5, 0.4])):
        q = np.array([2.0, 0.5, 1.0])
        xs, us = optimal_trajectory(pendulum(dt=0.05, beta=beta), q, np.array(x0), 20)
        records = certified(pendulum(dt=0.05, beta=beta), q, xs, us)
        assert records and worst(records, q) <= WRONG


# ----------------------------------------------------------------- imprecise data
def test_pendulum_with_central_differences_states_an_honest_bound() -> None:
    """Jacobians by central differences (step 1e-4): rows good to ~1e-8, not eps.

    Before the fix the eps-level bound was exceeded 315-fold (errors up to 6.5e-7,
    certified). Now the bound carries ``fd_step² + eps/fd_step`` and covers the error.
    """
    q = np.array([2.0, 0.5, 1.0])
    for beta, x0, dt in ((0.3, [0.3, -0.5], 0.1), (0.3, [2.5, 0.4], 0.05), (0.0, [1.0, 0.2], 0.05)):
        xs, us = optimal_trajectory(pendulum(dt=dt, beta=beta), q, np.array(x0), 20)
        model = pendulum(dt=dt, beta=beta, analytic=False)
        assert model.jacobian_precision() > 1e-9
        assert worst(certified(model, q, xs, us), q) <= WRONG
        est = SIOC(model, Normalization(index=2), max_error=np.inf)
        ids = [r for r in est.batch(xs, us) if r.identified]
        assert ids
        assert all(rel(r.weights, q) <= r.error_bound for r in ids)


@pytest.mark.parametrize(('seed', 'n', 'm'), SYSTEMS[:5])
def test_suboptimal_controls_with_consistent_states(seed: int, n: int, m: int) -> None:
    """A shooting solver's inputs off the optimum by 1e-12 … 1e-6, states re-simulated."""
    model, q, x0 = random_system(seed, n, m)
    us = reference_lqr(model, q, x0, 30)[1]
    rng = np.random.default_rng(seed)
    for eps in (1e-12, 1e-10, 1e-8, 1e-6):
        u2 = us * (1.0 + eps * rng.standard_normal(us.shape))
        assert worst(certified(model, q, resimulate(model, x0, u2), u2), q) <= WRONG


@pytest.mark.parametrize(('seed', 'n', 'm'), SYSTEMS[:4])
def test_rounded_data_undeclared_and_declared(seed: int, n: int, m: int) -> None:
    model, q, x0 = random_system(seed, n, m)
    xs, us = reference_lqr(model, q, x0, 30)
    for digits in (6, 9, 12):
        rx, ru = (np.array([[float(f'{v:.{digits - 1}e}') for v in row] for row in a])
                  for a in (xs, us))
        assert worst(certified(model, q, rx, ru), q) <= WRONG
        prec = 0.5 * 10.0 ** (1 - digits) * np.concatenate(
            (np.abs(xs).max(axis=0), np.abs(us).max(axis=0)))
        assert worst(certified(model, q, rx, ru, precision=prec), q) <= WRONG


def test_cli_on_rounded_csv_files(tmp_path: Path) -> None:
    """``sioc estimate`` on CSV files a writer rounded to 6, 9 and 17 digits."""
    from sioc_core.data import csv_header

    model, q, x0 = random_system(1, 3, 2)
    xs, us = reference_lqr(model, q, x0, 40)
    problem = tmp_path / 'p.yaml'
    problem.write_text(
        '/**:\n  ros__parameters:\n    system:\n      n: 3\n      m: 2\n'
        f'      A: {model.A.ravel().tolist()}\n      B: {model.B.ravel().tolist()}\n'
        '    features: {kind: diagonal}\n    normalization: {index: 4, value: 1.0}\n',
        encoding='utf-8')
    counts = {}
    for digits in (6, 9, 17):
        path = tmp_path / f'd{digits}.csv'
        lines = [','.join(csv_header(3, 2))]
        lines += [','.join([str(k), *(f'{v:.{digits - 1}e}' for v in (*x, *u))])
                  for k, (x, u) in enumerate(zip(xs, us, strict=True))]
        path.write_text('\n'.join(lines) + '\n', encoding='utf-8')
        for method in ('rows', 'paper'):
            proc = subprocess.run([sys.executable, '-m', 'sioc_ros.cli', 'estimate',
                                   str(problem), '--data', str(path), '--method', method],
                                  capture_output=True, text=True, timeout=120, check=True)
            recs = [json.loads(line) for line in proc.stdout.splitlines() if line.strip()]
            cert = [r for r in recs if r.get('certified')]
            assert worst([_W(r['weights']) for r in cert], q) <= WRONG
            counts[digits, method] = len(cert)
    assert counts[17, 'rows'] > 5  # the exact file is still certified
    assert counts[6, 'rows'] == counts[9, 'rows'] == 0  # off the dynamics at 1e-12
    assert not any(counts[d, 'paper'] for d in (6, 9, 17))


class _W:
    def __init__(self, w: list) -> None:
        self.weights = np.asarray(w, dtype=float)


# ----------------------------------------------------------------- wrong models
def test_receding_horizon_laws_m2_are_not_certified() -> None:
    """MPC without (or with a wrong) terminal cost on random systems with m ≥ 2.

    Before the fix (n 3, m 2, T 3) 17 estimates were certified 2.4e-2 off: the early
    windows' spare rows read the data's inconsistency (2e-6 relative) but later windows,
    once the state had decayed onto the slow modes, showed none. The precision read in
    a sequence now holds for the rest of it.
    """
    for seed, n, m in ((1, 3, 2), (2, 4, 3), (5, 2, 2), (7, 4, 2), (8, 5, 3)):
        model, q, x0 = random_system(seed, n, m)
        P = lqr_cost_to_go(model.A, model.B, q)
        for T, terminal in ((2, None), (3, None), (5, None), (3, 3.0 * P), (5, 0.3 * P)):
            xs, us = closed_loop(model.A, model.B, mpc_gain(model.A, model.B, q, T, terminal),
                                 x0, 40)
            assert worst(certified(model, q, xs, us), q) <= WRONG, (seed, T)
        xs, us = closed_loop(model.A, model.B, mpc_gain(model.A, model.B, q, 3, P), x0, 40)
        assert worst(certified(model, q, xs, us), q) <= WRONG  # LQR terminal cost: matched


def test_receding_horizon_laws_certified_only_when_exactly_optimal() -> None:
    """What no check can see: data optimal for other weights to float precision.

    With m = 1 every gain near an LQR gain is the LQR gain of other diagonal weights;
    after the fast modes have decayed (records from step 16 on) an m = 2 law is, on the
    slow modes, the PMP of other weights too. A certified estimate is then of those
    weights: the PMP residual of the data for them is at rounding level.
    """
    seen = 0
    for (seed, n, m), start in (((0, 2, 1), 0), ((6, 3, 1), 0), ((1, 3, 2), 16)):
        model, q, x0 = random_system(seed, n, m)
        for T in (2, 3, 5):
            xs, us = closed_loop(model.A, model.B, mpc_gain(model.A, model.B, q, T), x0, 60)
            xs, us = xs[start:start + 40], us[start:start + 40]
            wrong = [r for r in certified(model, q, xs, us) if rel(r.weights, q) > WRONG]
            if wrong:
                seen += len(wrong)
                fit, misfit = pmp_fit(model.A, model.B, xs, us)
                assert misfit < 1e3 * EPS  # one costate sequence fits all the pairs
                assert np.all(fit > 0) and worst(wrong, fit) <= WRONG
    assert seen > 10


def test_weights_that_change_mid_run() -> None:
    """A gain switch at pair 15: every certified estimate is of the weights before or after."""
    for seed, n, m in SYSTEMS[:6]:
        model, q, x0 = random_system(seed, n, m)
        q2 = q.copy()
        q2[0] *= 3.0
        x = np.asarray(x0, dtype=float)
        K1, K2 = dlqr_gain(model, q), dlqr_gain(model, q2)
        xs, us = closed_loop(model.A, model.B, K1, x, 15)
        xs2, us2 = closed_loop(model.A, model.B, K2, model.A @ xs[-1] + model.B @ us[-1], 25)
        for r in certified(model, q, np.vstack((xs, xs2)), np.vstack((us, us2))):
            assert min(rel(r.weights, q), rel(r.weights, q2)) <= WRONG


def test_wrong_b_that_the_dynamics_cannot_see() -> None:
    """Sim 1's B has rank 1: u stays on one line, so B + d eᵀ with e ⊥ u fits x⁺ exactly."""
    A = np.array([[0.9654, 5.4572, 0.0], [-0.0013, 0.9545, 0.0], [-0.0038, 5.5437, 1.0]])
    B = np.outer([0.0284, 0.020, 0.056], [1.0, 0.5])
    q = np.array([1.0, 4.0, 2.0, 3.0, 1.0])
    rng = np.random.default_rng(0)
    for scale in (1.0, 3.0):
        xs, us = reference_lqr(LinearModel(A, B), q, np.ones(3) * scale, 40)
        w = us[0] / np.linalg.norm(us[0])
        for d in (1e-6, 1e-3, 1e-1):
            wrong = LinearModel(A, B + d * np.outer(rng.standard_normal(3), [w[1], -w[0]]))
            est = SIOC(wrong, Normalization(index=4))
            records = est.batch(xs, us)
            assert est.dynamics.off == 0
            assert worst([r for r in records if r.certified], q) <= WRONG


@pytest.mark.parametrize(('seed', 'n', 'm'), SYSTEMS[:6])
def test_mistakes_below_the_dynamics_tolerance(seed: int, n: int, m: int) -> None:
    """A wrong A by 1e-12 … 1e-8, wrong B, an unmodelled constant disturbance."""
    model, q, x0 = random_system(seed, n, m)
    xs, us = reference_lqr(model, q, x0, 30)
    rng = np.random.default_rng(seed)
    for d in (1e-12, 1e-10, 1e-8):
        for A, B in ((model.A * (1 + d * rng.standard_normal(model.A.shape)), model.B),
                     (model.A, model.B * (1 + d * rng.standard_normal(model.B.shape)))):
            assert worst(certified(LinearModel(A, B), q, xs, us), q) <= WRONG
    K = dlqr_gain(model, q)
    for w in (1e-14, 1e-12, 1e-10):
        x, pairs = x0.copy(), []
        for _ in range(30):
            u = -K @ x
            pairs.append((x, u))
            x = model.A @ x + model.B @ u + w
        xs2, us2 = (np.array(a) for a in zip(*pairs, strict=True))
        assert worst(certified(model, q, xs2, us2), q) <= WRONG


@pytest.mark.parametrize(('seed', 'n', 'm'), SYSTEMS[:5])
def test_controls_near_a_slightly_wrong_box(seed: int, n: int, m: int) -> None:
    """Saturated pairs declared inside a box 1e-12 … 1e-6 too wide, and no box at all."""
    model, q, x0 = random_system(seed, n, m)
    umax = 0.3 * np.abs(reference_lqr(model, q, x0, 30)[1]).max()
    true_box = Box(-umax * np.ones(m), umax * np.ones(m))
    xs, us = reference_lqr(model, q, x0, 30, box=true_box)
    assert np.any(np.abs(us) >= umax)
    for wide in (1e-12, 1e-9, 1e-6):
        box = Box(-(umax + wide) * np.ones(m), (umax + wide) * np.ones(m))
        assert worst(certified(model, q, xs, us, box=box), q) <= WRONG
    assert worst(certified(model, q, xs, us), q) <= WRONG
    records = certified(model, q, xs, us, box=true_box)
    assert worst(records, q) <= WRONG


def test_sequences_with_gaps() -> None:
    for seed, n, m in SYSTEMS[:6]:
        model, q, x0 = random_system(seed, n, m)
        xs, us = reference_lqr(model, q, x0, 50)
        keep = np.sort(np.random.default_rng(seed).choice(50, 38, replace=False))
        for steps in (keep, None):  # labelled, and rows simply deleted
            assert worst(certified(model, q, xs[keep], us[keep], steps=steps), q) <= WRONG


def test_paper_sims_keep_their_cycle_lengths() -> None:
    from sioc_core.paper import run_simulation

    for name, steps in (('sim1', 4), ('sim2', 2)):
        ids = [r for r in run_simulation(name).records if r.identified]
        assert {r.steps_in_cycle for r in ids} == {steps}
        assert sum(r.certified for r in ids) >= 6


# ----------------------------------------------------------------- other people's solvers
def test_solve_ocp_on_a_random_system() -> None:
    """python-control's ``solve_ocp`` (SLSQP at ftol 1e-12, trust-constr defaults)."""
    from helpers_third_party import solve_ocp

    model, q, x0 = random_system(0, 2, 1)
    for method, options in (('SLSQP', {'ftol': 1e-12}), ('trust-constr', {})):
        xs, us = solve_ocp(model.A, model.B, q, x0, 10, options=options, method=method)
        assert worst(certified(model, q, xs, us), q) <= WRONG


def _episode(robot: str, nv: int, seed: int,
             th_stop: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from helpers_third_party import crocoddyl_episode

    rng = np.random.default_rng(seed)
    q = np.concatenate((rng.uniform(0.2, 3, nv), rng.uniform(0.05, 0.5, nv),
                        rng.uniform(0.01, 0.1, nv)))
    x0 = np.concatenate((rng.uniform(-1, 1, nv) * rng.choice([0.1, 1, 2]),
                         rng.uniform(-1, 1, nv) * rng.choice([0, 0.5])))
    return q, *crocoddyl_episode(robot, q, x0, 40, th_stop=th_stop)


def test_fddp_at_tight_tolerances() -> None:
    """Crocoddyl FDDP on talos_arm (armature from the SRDF) and the double pendulum.

    At ``th_stop`` 1e-12 the solver's error leaves no trace in the spare rows (residual
    ~eps). talos_arm, seed 10: certified 1.4e-6 off, by agreeing with an estimate of bound
    1.1e-6; double pendulum, seed 19: certified at 35 x its bound (3.2e-7 off), agreeing
    with the previous estimate only. Agreement now compares with the sequence's last 8
    estimates precise enough to be certified.
    """
    from sioc_core.robots import URDFModel

    for robot, nv, cases in (('talos_arm', 7, ((10, 1e-12), (12, 1e-12), (12, 1e-20))),
                             ('double_pendulum', 2, ((19, 1e-12), (6, 1e-20)))):
        model = URDFModel(f'example-robot-data:{robot}', 0.01)
        for seed, th_stop in cases:
            q, xs, us = _episode(robot, nv, seed, th_stop)
            est = SIOC(model, Normalization(index=2 * nv, value=float(q[2 * nv])))
            records = [r for r in est.batch(xs, us) if r.certified]
            assert worst(records, q) <= WRONG, (robot, seed, th_stop)
            # within the safety factor of an estimated precision (measured: <= 6.6 x)
            assert all(rel(r.weights, q) <= 20.0 * r.error_bound for r in records)
            if th_stop == 1e-20:
                assert len(records) >= 4  # the matched case: exact Crocoddyl data
