"""Peer methods (molloy2020, jin2021, batch): recovery, refusal, constraints, interface."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers_core import rel_err, sim_data, sim_problem

from sioc_core import Estimate, Normalization, batch
from sioc_core.baselines import BatchPMP, Jin2021, Molloy2020, solve_rows
from sioc_core.certificate import CertificateRule, error_bound
from sioc_core.errors import ConfigError, NotApplicableError
from sioc_core.linalg import inverse_column_norms
from sioc_core.models import FunctionModel, LinearModel
from sioc_core.paper import config_path
from sioc_core.problem import problem_from_params
from sioc_core.simulate import dlqr_gain, simulate_lqr

Q1 = np.array([1.0, 4.0, 2.0, 3.0, 1.0])
PEERS = ('molloy2020', 'jin2021', 'batch')


def identified(records: list[Estimate]) -> list[Estimate]:
    return [r for r in records if r.identified]


def random_system(n: int, m: int, seed: int) -> tuple[LinearModel, np.ndarray, np.ndarray]:
    """Random stable, invertible A; q uniform in [0.5, 5] with the last weight 1."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    A *= rng.uniform(0.6, 0.95) / np.max(np.abs(np.linalg.eigvals(A)))
    B = rng.normal(size=(n, m))
    q = rng.uniform(0.5, 5.0, n + m)
    q[-1] = 1.0
    return LinearModel(A, B), q, rng.normal(size=n)


class _JinCapture(Jin2021):
    """Jin2021 that keeps its recovery matrix ``H`` at each identification."""

    def _restart(self, M_top: np.ndarray, S_prev: np.ndarray, prev: bool | None,
                 label: int) -> None:
        self.captured = self.H.copy()
        super()._restart(M_top, S_prev, prev, label)


def jin_error_bounds(problem, xs, us) -> list[tuple[float, float]]:
    """``(error, bound)`` of each jin2021 identification on sim 1.

    The bound is the certificate's (:func:`sioc_core.certificate.error_bound`) for the
    null vector of Jin's equilibrated recovery matrix ``H``: the first-order move of
    ``q̂`` under rounding-level perturbations ``eps · ‖H‖`` (measured: error / bound
    <= 0.14 with OpenBLAS's Haswell and Sandybridge kernels).
    """
    est = problem.estimator('jin2021')
    capture = _JinCapture.__new__(_JinCapture)
    capture.__dict__.update(est.__dict__)
    n, out = problem.model.n, []
    for k, (x, u) in enumerate(zip(xs, us, strict=True)):
        rec = capture.update(x, u, step=k)
        if rec.identified:
            H = capture.captured
            d = inverse_column_norms(H)
            d /= d.max()
            _, sv, vt = np.linalg.svd(H * d, full_matrices=False)
            v = vt[-1] * d
            v /= np.linalg.norm(v)
            q = problem.normalization.apply(v[n:], problem.model.F(x, u))
            out.append((rel_err(rec.weights, Q1),
                        error_bound(sv, vt, d, v, q, problem.normalization, n)))
    return out


@pytest.mark.parametrize('method', PEERS)
@pytest.mark.parametrize('x0', [None, [0.3, -1.2, 0.8], [-2.0, 0.5, 1.5]])
def test_peers_recover_sim1_noiseless(method: str, x0: list[float] | None) -> None:
    problem, xs, us = sim_data('sim1', x0=x0)
    est = problem.estimator(method)
    records = est.batch(xs, us)
    ids = identified(records)
    assert ids, f'{method} never identified'
    errors = [rel_err(r.weights, Q1) for r in ids]
    if method == 'jin2021':
        # its conditioning: up to 1e-6 on sim 1 (kappa >= gamma = 45 admits weak gaps);
        # within the certificate's safety factor of its first-order bound
        safety = CertificateRule().safety
        pairs = jin_error_bounds(problem, xs, us)
        assert len(pairs) == len(ids)
        assert all(err <= safety * bound for err, bound in pairs), pairs
    else:  # measured at most 2e-8 (molloy2020), 4e-10 (batch): far inside
        assert max(errors) <= 1e-6, (method, max(errors))
    # one certificate rule for every method: the peers supply no error bound
    assert not any(r.certified for r in ids)
    assert est.certificate.reason.startswith('numerics:'), est.certificate.reason
    assert all(isinstance(r, Estimate) for r in records)
    json.dumps([r.to_dict() for r in records])  # the jsonl record, as for SIOC


def test_first_identification_steps_on_sim1() -> None:
    """SIOC uses pair k's stationarity at once; Jin's recovery matrix one pair later."""
    problem, xs, us = sim_data('sim1')
    first = {}
    for method in ('rows', *PEERS):
        recs = problem.estimator(method).batch(xs, us)
        first[method] = next(r.step for r in recs if r.identified)
    assert first['rows'] == 5 and first['batch'] == 5
    assert first['jin2021'] == 6
    assert first['molloy2020'] > 10  # its Gram matrix squares the conditioning
    jin = problem.estimator('jin2021').batch(xs, us)
    assert [r.action for r in jin[:3]] == ['reinit', 'intersect', 'intersect']
    assert [r.dim for r in jin[1:7]] == [6, 5, 4, 3, 2, 1]  # one rank per pair (B rank 1)
    assert all(r.steps_in_cycle == 6 for r in identified(jin))


def test_molloy_refuses_sim2_with_the_reason() -> None:
    problem = sim_problem('sim2')
    with pytest.raises(NotApplicableError, match=r'∂f/∂x invertible.*rank 2 of 3'):
        problem.estimator('molloy2020')
    assert issubclass(NotApplicableError, ValueError)


def test_molloy_refuses_a_singular_jacobian_at_the_pair() -> None:
    """A nonlinear model whose ∂f/∂x is singular at one state: refused there, state kept."""
    def f(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.array([0.9 * x[0] + 0.1 * u[0],
                         x[1] * min(1.0, abs(x[0]) * 10) + 0.1 * u[0]])

    def F(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return 0.5 * np.array([x[0] ** 2, x[1] ** 2, u[0] ** 2])

    model = FunctionModel(f, F, 2, 1)
    est = Molloy2020(model, Normalization(index=2))
    x0 = np.array([-0.1 / 9.0, 1.0])
    est.update(x0, [0.1])
    before = (est.k, est.G.copy(), est.L.copy())
    with pytest.raises(NotApplicableError, match='at step 1'):
        est.update(f(x0, np.array([0.1])), [0.1])  # x[0] = 0: ∂f/∂x = [[0.9, 0], [0, 0]]
    assert est.k == before[0]
    np.testing.assert_array_equal(est.G, before[1])
    np.testing.assert_array_equal(est.L, before[2])


def test_cli_method_peers(tmp_path: Path) -> None:
    cli = [sys.executable, '-m', 'sioc_ros.cli']
    data = tmp_path / 'sim2.csv'
    subprocess.run([*cli, 'simulate', str(config_path('sim2')), '--out', str(data)],
                   check=True, capture_output=True, timeout=120)
    proc = subprocess.run([*cli, 'estimate', str(config_path('sim2')), '--data', str(data),
                           '--method', 'molloy2020'], capture_output=True, text=True,
                          timeout=120, check=False)
    assert proc.returncode == 2
    assert proc.stderr.startswith('sioc: error: molloy2020 needs ∂f/∂x invertible')
    assert 'Traceback' not in proc.stderr
    proc = subprocess.run([*cli, 'estimate', str(config_path('sim2')), '--data', str(data),
                           '--method', 'batch'], capture_output=True, text=True,
                          timeout=120, check=True)
    records = [json.loads(line) for line in proc.stdout.splitlines()]
    ids = [r for r in records if r['identified']]
    assert len(records) == 50 and ids
    assert max(rel_err(np.array(r['weights']), Q1) for r in ids) < 1e-6
    assert {r['action'] for r in records} == {'intersect', 'skip'}


def test_constraints_end_the_segment_on_sim2() -> None:
    problem, xs, us = sim_data('sim2')
    active = [not problem.box.interior(u) for u in us]
    assert sum(active) >= 10
    for method in ('jin2021', 'batch'):
        recs = problem.estimator(method).batch(xs, us)
        assert all(r.action == 'skip' and not r.identified
                   for r, a in zip(recs, active, strict=True) if a)
    bat = problem.estimator('batch').batch(xs, us)
    after = [r for r, k in zip(bat, range(50), strict=True)
             if r.identified and k > max(i for i, a in enumerate(active) if a)]
    assert after and max(rel_err(r.weights, Q1) for r in after) < 1e-6
    # rank-2 A: every row of Jin's recovery matrix passes through M_k, whose kernel
    # [a; 0] (Aᵀa = 0) stays in null(H): rank H ≤ N - 2, never identified
    jin = problem.estimator('jin2021').batch(xs, us)
    assert not identified(jin)
    assert min(r.dim for r in jin if r.dim is not None) == 2


@pytest.mark.parametrize('method', ['jin2021', 'batch'])
def test_random_systems_and_known_norm(method: str) -> None:
    for seed in range(3):
        model, q, x0 = random_system(5, 2, seed)
        xs, us = simulate_lqr(model, dlqr_gain(model, q), x0, 40)
        for norm in (Normalization(index=6), Normalization(norm=float(np.linalg.norm(q)))):
            est = (Jin2021(model, norm) if method == 'jin2021' else
                   BatchPMP(model, norm, window=20))
            ids = identified(est.batch(xs, us))
            assert ids
            assert max(rel_err(r.weights, q) for r in ids[:3]) < 1e-6


def test_batch_window_and_interface() -> None:
    problem, xs, us = sim_data('sim1')
    est = BatchPMP(problem.model, problem.normalization, window=8)
    recs = est.batch(xs, us)
    assert max(r.steps_in_cycle for r in recs) == 8
    assert est.R.shape[0] <= 8 * problem.model.m  # only the last W pairs are held
    # module batch == update loop, and a hole in the labels starts a new window
    again = BatchPMP(problem.model, problem.normalization, window=8)
    steps = [*range(20), *range(25, 55)]
    recs2 = batch(again, xs, us, steps)
    assert recs2[20].steps_in_cycle == 1 and not recs2[20].identified
    assert [r.step for r in recs2] == steps
    fresh = BatchPMP(problem.model, problem.normalization, window=8)
    loop = [fresh.update(x, u) for x, u in zip(xs, us, strict=True)]
    assert [r.to_dict() for r in loop] == [r.to_dict() for r in recs]


@pytest.mark.parametrize('cls', [Molloy2020, Jin2021, BatchPMP])
def test_bad_pairs_are_refused_without_changing_state(cls: type) -> None:
    problem, xs, us = sim_data('sim1')
    est = cls(problem.model, problem.normalization)
    est.batch(xs[:3], us[:3])
    k = est.k
    with pytest.raises(ValueError, match='expected 3 and 2'):
        est.update(xs[3][:2], us[3])
    with pytest.raises(ValueError, match='NaN'):
        est.update([np.nan, 0.0, 0.0], us[3])
    assert est.k == k
    est.reset()
    assert est.k == 0 and est.q is None


def test_problem_file_keys_select_and_tune_the_peers() -> None:
    base = {'system.n': 3, 'system.m': 2, 'system.A': sim_problem('sim1').params['system.A'],
            'system.B': sim_problem('sim1').params['system.B'], 'normalization.index': 4}
    jin = problem_from_params({**base, 'estimator.method': 'jin2021',
                               'estimator.gamma': 100.0}).estimator()
    assert isinstance(jin, Jin2021) and jin.gamma == 100.0
    bat = problem_from_params({**base, 'estimator.window': 7}).estimator('batch')
    assert isinstance(bat, BatchPMP) and bat.window == 7
    mol = problem_from_params({**base, 'estimator.pd_tol': 1e-10}).estimator('molloy2020')
    assert isinstance(mol, Molloy2020) and mol.pd_tol == 1e-10
    with pytest.raises(ConfigError, match='estimator.gamma'):
        problem_from_params({**base, 'estimator.gamma': 1.0})
    with pytest.raises(ConfigError, match='estimator.method.*molloy2020'):
        problem_from_params({**base, 'estimator.method': 'molloy'})
    with pytest.raises(ConfigError, match='estimator.method.*unknown method'):
        problem_from_params(base).estimator('nope')


def test_solve_rows_on_a_recovery_matrix() -> None:
    problem, xs, us = sim_data('sim1')
    jin = Jin2021(problem.model, problem.normalization, gamma=1e300)  # never stops
    jin.batch(xs[:7], us[:7])
    assert jin.H.shape == (12, 8)
    F = problem.model.F(xs[6], us[6])
    q, s, ratio = solve_rows(jin.H, 3, problem.normalization, F, 1e-13)
    assert q is not None and s is not None and ratio > 1e-13
    assert rel_err(q, Q1) < 1e-8
    np.testing.assert_allclose(s[3:], q)
    # known norm: the smallest singular vector, signed so that the cost is non-negative
    qn, _s, _r = solve_rows(jin.H, 3, Normalization(norm=float(np.linalg.norm(Q1))), F,
                            1e-13)
    assert qn is not None and rel_err(qn, Q1) < 1e-8
    # too few rows: no unique minimiser
    short = Jin2021(problem.model, problem.normalization, gamma=1e300)
    short.batch(xs[:4], us[:4])
    assert solve_rows(short.H, 3, problem.normalization, F, 1e-13)[0] is None
