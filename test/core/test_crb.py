"""The Cramér–Rao bound (sioc_core.crb) and ``sioc crb``: sim 1's floor, the models, exit codes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers_core import sim_problem

from sioc_core import crb
from sioc_core.constraints import Normalization
from sioc_core.data import write_csv
from sioc_core.errors import NotApplicableError, SiocError
from sioc_core.examples import pendulum
from sioc_core.models import LinearModel
from sioc_core.paper import config_path
from sioc_core.simulate import dlqr_gain, optimal_trajectory, simulate_lqr

SIOC = [sys.executable, '-m', 'sioc_ros.cli']
Q1 = np.array([1.0, 4.0, 2.0, 3.0, 1.0])


def sim1_clean(x0: tuple[float, ...] = (1.0, 1.0, 1.0),
               steps: int = 50) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sim 1's clean run: ``steps + 1`` states (for the noise convention), ``steps`` pairs."""
    problem = sim_problem('sim1')
    assert problem.linear is not None
    xs, us = simulate_lqr(problem.linear, dlqr_gain(problem.linear, Q1), np.array(x0),
                          steps + 1)
    return xs, xs[:steps], us[:steps]


def sim1_bounds(sigma: float) -> tuple[crb.CramerRaoBound, crb.CramerRaoBound]:
    problem = sim_problem('sim1')
    xs_all, xs, us = sim1_clean()
    sx, su = crb.relative_noise(xs_all, us, sigma)
    pmp = crb.crb_pmp(problem.model, Q1, xs, us, sx, su, problem.normalization)
    lqr = crb.crb_lqr(problem.model, Q1, xs[0], 50, sx, su, problem.normalization)
    return pmp, lqr


# ----------------------------------------------------------------------------- the floor
@pytest.mark.parametrize(('sigma', 'pmp_rms', 'lqr_rms'),
                         [(1e-4, 6.6e-3, 5.5e-3), (1e-3, 6.6e-2, 5.5e-2), (1e-2, 0.66, 0.55)])
def test_sim1_relative_rms(sigma: float, pmp_rms: float, lqr_rms: float) -> None:
    pmp, lqr = sim1_bounds(sigma)
    assert pmp.rms == pytest.approx(pmp_rms, rel=0.015)
    assert lqr.rms == pytest.approx(lqr_rms, rel=0.015)
    assert lqr.rms < pmp.rms  # knowing the horizon is worth something


def test_sim1_per_weight_std_and_efficient_error() -> None:
    pmp, lqr = sim1_bounds(1e-3)
    assert lqr.std[:4] == pytest.approx([0.016, 0.31, 0.015, 0.0006], rel=0.04)
    assert lqr.std[4] == 0.0 and pmp.std[4] == 0.0  # the known element
    assert np.all(lqr.covariance[4] == 0.0)
    median, p90 = pmp.efficient_error()
    assert median == pytest.approx(0.045, rel=0.02)
    assert p90 == pytest.approx(0.108, rel=0.02)
    # q2 dominates the weakest direction, and the std along it is most of the rms
    assert pmp.dominant(0, 1)[0][0] == 'x2^2'
    assert pmp.direction_std[0] == pytest.approx(pmp.std[1], rel=0.01)
    assert np.all(np.diff(pmp.direction_std) <= 0.0)
    # a bound is a variance: it scales with sigma squared
    pmp4, _ = sim1_bounds(1e-4)
    assert np.allclose(pmp4.covariance, pmp.covariance * 1e-2, rtol=1e-6, atol=1e-20)


def test_efficient_error_of_one_direction() -> None:
    # e = z·s·v with z standard normal: |e|/|q| = |z| s/|q|, median 0.6745 s/|q|
    q = np.array([3.0, 4.0])
    cov = np.outer([0.6, 0.8], [0.6, 0.8]) * 0.5 ** 2
    median, p90 = crb.efficient_error(cov, q)
    assert median == pytest.approx(0.6745 * 0.5 / 5.0, rel=0.01)
    assert p90 == pytest.approx(1.6449 * 0.5 / 5.0, rel=0.01)


def test_relative_noise_convention_and_refusals() -> None:
    xs_all, _xs, us = sim1_clean()
    sx, su = crb.relative_noise(xs_all, us, 1e-3)
    assert np.allclose(sx, 1e-3 * xs_all.std(axis=0)) and np.allclose(su, 1e-3 * us.std(axis=0))
    with pytest.raises(SiocError, match='positive'):
        crb.relative_noise(xs_all, us, 0.0)
    flat = xs_all.copy()
    flat[:, 1] = 2.0
    with pytest.raises(SiocError, match='x2 does not vary'):
        crb.relative_noise(flat, us, 1e-3)


# ----------------------------------------------------------------------------- PMP model
def test_pmp_prediction_reproduces_the_lqr_closed_loop() -> None:
    from scipy.linalg import solve_discrete_are

    problem = sim_problem('sim1')
    model = problem.linear
    assert model is not None
    xs_all, xs, us = sim1_clean()
    P = solve_discrete_are(model.A, model.B, np.diag(Q1[:3]), np.diag(Q1[3:]))
    sol = crb.pmp_prediction(model, Q1, xs[0], P @ xs_all[50], 50)
    assert np.max(np.abs(sol.xs - xs)) < 1e-12 and np.max(np.abs(sol.us - us)) < 1e-12
    assert sol.iterations <= 2  # linear: one Newton step (and a check)
    # λ_k = P x_k along the way
    assert np.max(np.abs(sol.lams[:-1] - xs_all[1:50] @ P)) < 1e-11


def test_pmp_singular_dynamics_and_active_box_segments() -> None:
    problem = sim_problem('sim2')  # rank-2 A, u_min = -0.2 active on steps 16-34
    model = problem.linear
    assert model is not None
    demo = problem.demo()
    xs, us = simulate_lqr(model, dlqr_gain(model, Q1), demo.x0, 51, problem.box)
    sx, su = crb.relative_noise(xs, us[:50], 1e-3)
    bound = crb.crb_pmp(model, Q1, xs[:50], us[:50], sx, su, problem.normalization, problem.box)
    assert bound.segments == [(0, 16), (35, 50)]
    assert bound.measurements == 31 * 5  # the active steps carry no information
    assert np.all(np.isfinite(bound.std))
    assert bound.std[4] == 0.0
    # x1 and x2 enter A only as x1 + 2 x2: their weights are the weak ones
    assert {lab for lab, _ in bound.dominant(0, 1) + bound.dominant(1, 1)} == {'x1^2', 'x2^2'}
    lqr = crb.crb_lqr(model, Q1, demo.x0, 50, sx, su, problem.normalization, problem.box)
    assert lqr.rms < bound.rms


def _fd_jacobian(fun, theta: np.ndarray, h: float = 1e-6) -> np.ndarray:
    cols = []
    for j in range(theta.shape[0]):
        e = np.zeros_like(theta)
        e[j] = h
        cols.append((fun(theta + e) - fun(theta - e)) / (2 * h))
    return np.stack(cols, axis=1)


def test_pmp_sensitivities_of_a_nonlinear_model_match_central_differences() -> None:
    model = pendulum()
    q = np.array([2.0, 0.5, 1.0])
    xs, us = optimal_trajectory(model, q, np.array([1.5, 0.0]), 30)
    theta = np.concatenate((q, xs[0], [0.3, -0.2]))
    sol = crb.pmp_prediction(model, q, xs[0], theta[5:], 30, guess=(xs, us))
    assert sol.dxs is not None and sol.dus is not None

    def pred(t: np.ndarray) -> np.ndarray:
        s = crb.pmp_prediction(model, t[:3], t[3:5], t[5:], 30, guess=(xs, us),
                               derivatives=False)
        return np.concatenate((s.xs.ravel(), s.us.ravel()))

    J = np.concatenate((sol.dxs.reshape(60, -1), sol.dus.reshape(30, -1)))
    assert np.max(np.abs(J - _fd_jacobian(pred, theta))) < 1e-6 * np.max(np.abs(J))
    assert sol.iterations >= 2  # nonlinear: Newton iterates


def test_pmp_bound_on_the_pendulum_and_the_zero_terminal_costate() -> None:
    model = pendulum()
    q = np.array([2.0, 0.5, 1.0])
    xs, us = optimal_trajectory(model, q, np.array([1.5, 0.0]), 50)
    bound = crb.crb_pmp(model, q, xs, us, [1e-3, 2e-3], 1e-3, Normalization(index=2))
    assert 0.0 < bound.rms < 0.05 and bound.std[2] == 0.0
    # the fitted nuisance is the data's: a finite-horizon optimum ends with λ_N = 0
    z = bound.nuisance[0]
    assert np.allclose(z[:2], xs[0]) and np.max(np.abs(z[2:])) < 1e-6
    sol = crb.pmp_prediction(model, q, z[:2], z[2:], 50, guess=(xs, us))
    assert np.max(np.abs(sol.xs - xs)) < 1e-7 and np.max(np.abs(sol.us - us)) < 1e-7


def test_unidentifiable_directions_are_reported() -> None:
    # plain pendulum with full features: q and q + p·[0, 2dt, dt², 0] explain the same motion
    model = pendulum(features='full')
    q = np.array([2.0, 0.6, 0.5, 1.0])
    xs, us = optimal_trajectory(model, q, np.array([1.5, 0.0]), 40)
    bound = crb.crb_pmp(model, q, xs, us, 1e-3, 1e-3, Normalization(index=3))
    assert bound.unidentified.shape[1] == 1 and bound.rms == np.inf
    d = bound.unidentified[:, 0] / bound.unidentified[1, 0]
    assert np.allclose(d, [0.0, 1.0, 0.05 / 2, 0.0], atol=1e-6)  # [0, 2dt, dt², 0] / 2dt
    assert np.isinf(bound.std[1]) and np.isinf(bound.std[2]) and bound.std[3] == 0.0
    assert np.all(np.isinf(bound.efficient_error()))


def test_known_norm_bound_lives_on_the_tangent_space() -> None:
    problem = sim_problem('sim1')
    xs_all, xs, us = sim1_clean()
    sx, su = crb.relative_noise(xs_all, us, 1e-3)
    norm = Normalization(norm=float(np.linalg.norm(Q1)))
    bound = crb.crb_pmp(problem.model, Q1, xs, us, sx, su, norm)
    assert abs(Q1 @ bound.covariance @ Q1) < 1e-12 * np.trace(bound.covariance) * (Q1 @ Q1)
    assert np.all(bound.std > 0.0)
    # same information, another gauge: the bound of q/‖q‖ projected on q⊥ agrees
    index = crb.crb_pmp(problem.model, Q1, xs, us, sx, su, problem.normalization)
    P = np.eye(5) - np.outer(Q1, Q1) / (Q1 @ Q1)
    assert np.allclose(P @ index.covariance @ P, bound.covariance, rtol=1e-6, atol=1e-12)


def test_fit_pmp_recovers_noise_free_weights_from_a_rough_start() -> None:
    problem = sim_problem('sim1')
    _xs_all, xs, us = sim1_clean((-2.0, 0.5, 1.5))
    fit = crb.fit_pmp(problem.model, xs, us, 1e-3, 1e-3, problem.normalization,
                      Q1 * [1.3, 0.7, 1.2, 0.9, 1.0])
    assert np.linalg.norm(fit.q - Q1) / np.linalg.norm(Q1) < 1e-8
    assert fit.success and fit.cost < 1e-12


# ----------------------------------------------------------------------------- LQR model
def test_lqr_sensitivities_match_central_differences() -> None:
    problem = sim_problem('sim2')
    model = problem.linear
    assert model is not None
    x0 = problem.demo().x0
    _xs, _us, dxs, dus = crb.lqr_prediction(model, Q1, x0, 50, problem.box)
    theta = np.concatenate((Q1, x0))

    def pred(t: np.ndarray) -> np.ndarray:
        px, pu, _dx, _du = crb.lqr_prediction(model, t[:5], t[5:], 50, problem.box,
                                              derivatives=False)
        return np.concatenate((px.ravel(), pu.ravel()))

    J = np.concatenate((dxs.reshape(150, -1), dus.reshape(100, -1)))
    assert np.max(np.abs(J - _fd_jacobian(pred, theta))) < 1e-6 * np.max(np.abs(J))
    clipped = np.isclose(_us, -0.2)
    assert clipped.any() and np.all(dus[clipped] == 0.0)  # a clipped control does not move


def test_lqr_model_refuses_a_user_model() -> None:
    with pytest.raises(NotApplicableError, match='linear system'):
        crb.crb_lqr(pendulum(), [2.0, 0.5, 1.0], [1.5, 0.0], 20, 1e-3, 1e-3,
                    Normalization(index=2))


def test_random_system_bounds_scale_with_the_data() -> None:
    rng = np.random.default_rng(4)
    A = rng.normal(size=(4, 4))
    A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))
    model = LinearModel(A, rng.normal(size=(4, 2)))
    q = np.array([2.0, 0.7, 3.1, 1.4, 2.2, 1.0])
    x0 = rng.normal(size=4)
    short = crb.crb_lqr(model, q, [x0, -x0], [30, 30], 1e-3, 1e-3, Normalization(index=5))
    once = crb.crb_lqr(model, q, x0, 30, 1e-3, 1e-3, Normalization(index=5))
    # two runs (x0 and -x0) of the same length: twice the information
    assert np.allclose(short.covariance, once.covariance / 2, rtol=1e-8, atol=1e-16)
    assert short.segments == [(0, 30), (30, 60)]


# ----------------------------------------------------------------------------- the CLI
def run(*args: str) -> subprocess.CompletedProcess[str]:
    env = {'OPENBLAS_NUM_THREADS': '1', 'OMP_NUM_THREADS': '1'}
    return subprocess.run([*SIOC, *args], capture_output=True, text=True, timeout=300,
                          check=False, env={**os.environ, **env})


def _config(tmp_path: Path, extra: str, base: str = 'sim1') -> Path:
    text = config_path(base).read_text(encoding='utf-8').rstrip('\n') + '\n' + extra
    path = tmp_path / 'problem.yaml'
    path.write_text(text, encoding='utf-8')
    return path


def noise_section(sx: np.ndarray, su: np.ndarray) -> str:
    return f'    noise: {{state_std: {sx.tolist()}, control_std: {su.tolist()}}}\n'


def test_cli_sim1_reproduces_the_floor_json() -> None:
    proc = run('crb', str(config_path('sim1')), '--sigma', '1e-3', '--format', 'json')
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    pmp, lqr = doc['models']['pmp'], doc['models']['lqr']
    assert pmp['rms'] == pytest.approx(0.066, rel=0.015)
    assert lqr['rms'] == pytest.approx(0.055, rel=0.015)
    assert [w['std'] for w in lqr['weights'][:4]] == pytest.approx([0.016, 0.31, 0.015, 0.0006],
                                                                    rel=0.04)
    assert pmp['efficient_median'] == pytest.approx(0.045, rel=0.02)
    assert pmp['weights'][4]['known'] and pmp['weights'][4]['std'] == 0.0
    assert pmp['directions'][0]['dominant'][0][0] == 'x2^2'


def test_cli_noise_section_table(tmp_path: Path) -> None:
    xs_all, _xs, us = sim1_clean()
    sx, su = crb.relative_noise(xs_all, us, 1e-3)
    cfg = _config(tmp_path, noise_section(sx, su))
    proc = run('crb', str(cfg), '--model', 'pmp')
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert 'absolute stds from the noise section' in out and 'LQR model' not in out
    assert 'sqrt(tr C_q)/|q| = 0.0659' in out
    assert 'x2^2' in out and '(known)' in out and 'weakest directions' in out


def test_cli_data_csv_fit(tmp_path: Path) -> None:
    xs_all, xs, us = sim1_clean()
    sx, su = crb.relative_noise(xs_all, us, 1e-3)
    rng = np.random.default_rng(5)
    data = tmp_path / 'noisy.csv'
    write_csv(data, xs + rng.normal(size=xs.shape) * sx, us + rng.normal(size=us.shape) * su)
    cfg = _config(tmp_path, noise_section(sx, su))
    proc = run('crb', str(cfg), '--data', str(data), '--format', 'json')
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    for name, floor in (('pmp', 0.066), ('lqr', 0.055)):
        res = doc['models'][name]
        q_hat = np.array([w['value'] for w in res['weights']])
        assert np.linalg.norm(q_hat - Q1) / np.linalg.norm(Q1) < 3 * floor
        assert res['rms'] == pytest.approx(floor, rel=0.15)  # evaluated at the fit
        assert 0.8 < res['fit']['scale'] < 1.2 and res['fit']['success']


def test_cli_user_model_demo(tmp_path: Path) -> None:
    cfg = tmp_path / 'pend.yaml'
    cfg.write_text('/**:\n  ros__parameters:\n'
                   '    system: {model: "sioc_core.examples:pendulum", params: {dt: 0.05}}\n'
                   '    normalization: {index: 2}\n'
                   '    noise: {state_std: [1.0e-3, 2.0e-3], control_std: 1.0e-3}\n'
                   '    demo: {q_true: [2.0, 0.5, 1.0], x0: [1.5, 0.0], steps: 50}\n',
                   encoding='utf-8')
    proc = run('crb', str(cfg), '--format', 'json', '--allow-code')
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc['models']['lqr']['applicable'] is False
    assert 0.0 < doc['models']['pmp']['rms'] < 0.05
    proc = run('crb', str(cfg), '--model', 'lqr', '--allow-code')
    assert proc.returncode == 2 and 'needs a linear system' in proc.stderr


@pytest.mark.parametrize(('extra', 'key'), [
    ('', 'noise.state_std'),
    ('    noise: {state_std: -1.0, control_std: 1.0e-3}\n', 'noise.state_std'),
    ('    noise: {state_std: [1.0e-3, 1.0e-3], control_std: 1.0e-3}\n', 'noise.state_std'),
    ('    noise: {state_std: 1.0e-3, control_std: abc}\n', 'noise.control_std'),
    ('    noise: {state_std: 1.0e-3, control_std: 1.0e-3, scale: maybe}\n', 'noise.scale'),
    ('    noise: {state_std: 1.0e-3}\n', 'noise.control_std'),
    ('    noise: {state_stdd: 1.0e-3}\n', 'noise.state_stdd'),
])
def test_cli_bad_noise_exits_2_naming_the_key(tmp_path: Path, extra: str, key: str) -> None:
    proc = run('crb', str(_config(tmp_path, extra)))
    assert proc.returncode == 2, proc.stdout
    assert proc.stderr.startswith('sioc: error: ') and key in proc.stderr
    assert 'Traceback' not in proc.stderr


def test_cli_bad_arguments_exit_2(tmp_path: Path) -> None:
    for args in (['--sigma', '-1'], ['--sigma', 'x'], ['--model', 'mpc'],
                 ['--sigma', '1e-3', '--data', str(tmp_path / 'none.csv')]):
        proc = run('crb', str(config_path('sim1')), *args)
        assert proc.returncode == 2 and 'Traceback' not in proc.stderr, args
    proc = run('crb', str(tmp_path / 'missing.yaml'), '--sigma', '1e-3')
    assert proc.returncode == 2 and 'missing.yaml' in proc.stderr


def test_urdf_robot_bound_and_fitted_costate() -> None:
    # a Pinocchio model through the Model interface; FDDP's V_x(x_K) is the last costate
    from sioc_core.robots import URDFModel, example_urdf, plan_episode

    model = URDFModel(example_urdf('double_pendulum'), 0.01)
    q = np.array([1.5, 1.2, 0.3, 0.2, 0.05, 0.08])
    ep = plan_episode(model, q, np.array([0.4, -0.3, 0.0, 0.0]), 40)
    assert ep.converged
    sx, su = crb.relative_noise(np.vstack((ep.xs, ep.x_end)), ep.us, 1e-3)
    bound = crb.crb_pmp(model, q, ep.xs, ep.us, sx, su, Normalization(index=4, value=0.05))
    assert np.all(np.isfinite(bound.std)) and bound.std[4] == 0.0
    assert 0.0 < bound.rms < 1.0
    z = bound.nuisance[0]
    assert np.allclose(z[:4], ep.xs[0], atol=1e-8)
    assert np.allclose(z[4:], ep.Vx[-1], rtol=1e-3, atol=1e-6 * np.abs(ep.Vx[-1]).max())
    sol = crb.pmp_prediction(model, q, z[:4], z[4:], 40, guess=(ep.xs, ep.us))
    assert np.max(np.abs((sol.xs - ep.xs) / sx)) < 1e-2  # within 1 % of one noise std
    assert np.max(np.abs((sol.us - ep.us) / su)) < 1e-2


def test_cli_data_bag(tmp_path: Path) -> None:
    bag = tmp_path / 'run.mcap'
    proc = run('simulate', str(config_path('sim1')), '--out', str(bag))
    assert proc.returncode == 0, proc.stderr
    proc = run('crb', str(config_path('sim1')), '--data', str(bag), '--sigma', '1e-3',
               '--model', 'lqr', '--format', 'json')
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)['models']['lqr']
    q_hat = np.array([w['value'] for w in res['weights']])
    assert np.linalg.norm(q_hat - Q1) / np.linalg.norm(Q1) < 1e-6  # clean data: exact
    assert res['fit']['scale'] < 1e-6  # the residuals say: far less noise than stated
    assert res['rms'] == pytest.approx(0.055, rel=0.02)
