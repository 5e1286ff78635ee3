"""The certificate on data from other people's software and on users' modelling mistakes.

Data: python-control's optimal module (``solve_ocp``, and an MPC loop of it), exact
receding-horizon laws, and Crocoddyl problems written with Crocoddyl's own API
(test/helpers_third_party.py). The promise (docs/numerics.md): a certified estimate is
within ``estimator.max_error`` (1e-6) of the weights the data were made with, or nothing
is certified; each check of :data:`sioc_core.certificate.CHECKS` is exercised here.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers_third_party import (
    SIM1_A,
    SIM1_B,
    SIM1_Q,
    closed_loop,
    crocoddyl_episode,
    lqr_cost_to_go,
    mpc_gain,
    mpc_loop,
    solve_ocp,
)

from sioc_core import SIOC, Box, LinearModel, Normalization
from sioc_core.certificate import CHECKS
from sioc_core.paper import config_path, run_simulation
from sioc_core.simulate import dlqr_gain

WRONG = 1e-6
SIM1 = LinearModel(SIM1_A, SIM1_B)
UR5_Q = np.array([1.5, 1.2, 1.0, 1.8, 1.4, 1.6, 0.3, 0.2, 0.25, 0.4, 0.15, 0.35,
                  0.05, 0.02, 0.04, 0.08, 0.06, 0.03, 5.0])
UR5_X0 = np.array([0.5, -0.8, 0.6, -0.4, 0.7, -0.3, 0, 0, 0, 0, 0, 0], dtype=float)
TARGET = [0.4, 0.2, 0.5]


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def run(est: SIOC, xs: np.ndarray, us: np.ndarray) -> list:
    return [r for r in est.batch(xs, us) if r.identified]


def assert_no_certified_wrong(ids: list, q: np.ndarray) -> int:
    certified = [r for r in ids if r.certified]
    for r in certified:
        assert rel(r.weights, q) <= WRONG, (rel(r.weights, q), r.error_bound, r.reason)
        assert rel(r.weights, q) <= r.error_bound * 2 or rel(r.weights, q) <= WRONG / 2
    return len(certified)


def ur5(**kw: object):
    from sioc_core.robots import URDFModel

    return URDFModel(kw.pop('urdf', 'example-robot-data:ur5'), float(kw.pop('dt', 0.01)),
                     frame='tool0', target=TARGET, **kw)


# ----------------------------------------------------------------- python-control
def test_solve_ocp_slsqp_data_are_never_certified_wrong() -> None:
    """SLSQP with finite-difference gradients: u off the optimum by ~1e-5 relative."""
    xs, us = solve_ocp(SIM1_A, SIM1_B, SIM1_Q, [1.0, 1.0, 1.0], 12)
    for method in ('rows', 'paper'):
        est = SIOC(SIM1, Normalization(index=4), method=method)
        ids = run(est, xs, us)
        assert_no_certified_wrong(ids, SIM1_Q)
        assert est.dynamics.off == 0  # shooting: the states are the inputs' simulation


def test_mpc_loop_of_solve_ocp_is_never_certified_wrong() -> None:
    xs, us = mpc_loop(SIM1_A, SIM1_B, SIM1_Q, [1.0, 1.0, 1.0], 3, 12)
    assert_no_certified_wrong(run(SIOC(SIM1, Normalization(index=4)), xs, us), SIM1_Q)


@pytest.mark.parametrize(('horizon', 'q2'), [(3, -296.75), (5, -535.56)])
def test_short_mpc_horizons_are_refused_by_feasibility(horizon: int, q2: float) -> None:
    """The MPC law of horizon 3 or 5 is the LQR law of weights with q2 < 0 (sim 1)."""
    xs, us = closed_loop(SIM1_A, SIM1_B, mpc_gain(SIM1_A, SIM1_B, SIM1_Q, horizon),
                         [1.0, 1.0, 1.0], 40)
    ids = run(SIOC(SIM1, Normalization(index=4)), xs, us)
    assert len(ids) >= 5
    for r in ids:
        assert r.weights[1] == pytest.approx(q2, abs=0.01)
        assert not r.certified and r.checks is not None and not r.checks['feasibility']
    assert any('feasibility: negative weight' in r.reason for r in ids)


def test_mpc_with_the_lqr_terminal_cost_is_certified() -> None:
    P = lqr_cost_to_go(SIM1_A, SIM1_B, SIM1_Q)
    xs, us = closed_loop(SIM1_A, SIM1_B, mpc_gain(SIM1_A, SIM1_B, SIM1_Q, 3, P),
                         [1.0, 1.0, 1.0], 40)
    ids = run(SIOC(SIM1, Normalization(index=4)), xs, us)
    assert assert_no_certified_wrong(ids, SIM1_Q) >= 5


def test_saturated_controls_need_their_box() -> None:
    gain = dlqr_gain(SIM1, SIM1_Q)
    xs, us = closed_loop(SIM1_A, SIM1_B, gain, [5.0, 5.0, 5.0], 50, u_max=2.0)
    assert np.mean(np.abs(us) >= 2.0) > 0.5
    ids = run(SIOC(SIM1, Normalization(index=4)), xs, us)  # box not declared
    assert_no_certified_wrong(ids, SIM1_Q)
    assert any(not r.checks['feasibility'] for r in ids)  # the state-blind fit refused
    xs, us = closed_loop(SIM1_A, SIM1_B, gain, [5.0, 5.0, 5.0], 50, u_max=6.0)
    box = Box(-6.0 * np.ones(2), 6.0 * np.ones(2))
    assert assert_no_certified_wrong(run(SIOC(SIM1, Normalization(index=4), box), xs, us),
                                     SIM1_Q) >= 1


# ----------------------------------------------------------------- Crocoddyl
def test_fddp_tolerance_the_precision_is_read_off_the_data() -> None:
    tight = crocoddyl_episode('ur5', UR5_Q, UR5_X0, 40, frame='tool0', target=TARGET)
    loose = crocoddyl_episode('ur5', UR5_Q, UR5_X0, 40, frame='tool0', target=TARGET,
                              th_stop=1e-9)
    model = ur5()
    norm = Normalization(index=12, value=0.05)
    ids = run(SIOC(model, norm), *tight)
    assert assert_no_certified_wrong(ids, UR5_Q) >= 4
    # check 3: with the end-effector term a cycle closes on exactly N - 1 rows after 3
    # steps; the estimator waits one more pair for spare rows
    assert all(r.steps_in_cycle == 4 for r in ids)
    est = SIOC(model, norm)
    records = est.batch(*loose)
    assert any('waiting for spare rows (0 of 1)' in r.reason for r in records)
    assert_no_certified_wrong([r for r in records if r.identified], UR5_Q)


@pytest.mark.parametrize('mistake', ['dt', 'urdf', 'rk4'])
def test_modelling_mistakes_are_off_the_dynamics(mistake: str) -> None:
    data = crocoddyl_episode('ur5', UR5_Q, UR5_X0, 30, frame='tool0', target=TARGET,
                             integrator='rk4' if mistake == 'rk4' else 'euler')
    model = ur5(dt=0.011) if mistake == 'dt' else (
        ur5(urdf='example-robot-data:ur10') if mistake == 'urdf' else ur5())
    est = SIOC(model, Normalization(index=12, value=0.05))
    records = est.batch(*data)
    assert est.dynamics.off == est.dynamics.pairs == 29
    assert not any(r.identified for r in records)
    assert all(r.reason.startswith('off the dynamics') for r in records[1:])
    assert 'the model does not match the data' in est.dynamics.summary()


def test_forgotten_q_ref_is_not_certified() -> None:
    q_ref = np.array([0.1, -0.5, 0.3, 0.0, 0.2, -0.1])
    data = crocoddyl_episode('ur5', UR5_Q, UR5_X0, 40, frame='tool0', target=TARGET,
                             q_ref=q_ref)
    norm = Normalization(index=12, value=0.05)
    assert_no_certified_wrong(run(SIOC(ur5(), norm), *data), UR5_Q)
    ids = run(SIOC(ur5(q_ref=q_ref), norm), *data)  # the matched model
    assert assert_no_certified_wrong(ids, UR5_Q) >= 4


def test_example_robot_data_models_carry_their_armature() -> None:
    import example_robot_data
    import pinocchio as pin

    from sioc_core.robots import URDFModel

    model = URDFModel('example-robot-data:talos_arm', 0.01)
    loaded = example_robot_data.load('talos_arm').model
    np.testing.assert_array_equal(model.pin_model.armature, loaded.armature)
    assert model.pin_model.armature[0] == 0.1
    rng = np.random.default_rng(0)
    x, u = rng.normal(size=model.n) * 0.3, rng.normal(size=model.m)
    a = pin.aba(loaded, loaded.createData(), x[:model.nv], x[model.nv:], u)
    np.testing.assert_allclose(model.acceleration(x, u), a, rtol=1e-12, atol=1e-12)


# ----------------------------------------------------------------- every method
@pytest.mark.parametrize('method', ['rows', 'paper', 'robust', 'molloy2020', 'jin2021',
                                    'batch'])
def test_records_name_every_check(method: str) -> None:
    """One meaning of ``certified`` for every method: each identification names each check."""
    run_ = run_simulation('sim1', method)
    ids = [r for r in run_.records if r.identified]
    assert ids
    for r in ids:
        assert r.checks is not None and tuple(r.checks) == CHECKS
        failed = [name for name, ok in r.checks.items() if not ok]
        assert r.certified == (not failed)
        assert r.reason == ('identified, certified' if r.certified
                            else f'identified, not certified: {failed[0]}') or \
            r.reason.startswith(f'identified, not certified: {failed[0]}')
        assert r.to_dict()['checks'] == dict(r.checks)
    if method != 'rows':
        assert not any(r.certified for r in ids)


def test_paper_sims_still_identify_in_4_and_2_steps() -> None:
    for name, steps in (('sim1', 4), ('sim2', 2)):
        ids = [r for r in run_simulation(name).records if r.identified]
        assert {r.steps_in_cycle for r in ids} == {steps}
        assert sum(r.certified for r in ids) >= 6


def test_declared_precision_sets_the_dynamics_tolerance() -> None:
    xs, us = closed_loop(SIM1_A, SIM1_B, dlqr_gain(SIM1, SIM1_Q), [1.0, 1.0, 1.0], 40)
    rng = np.random.default_rng(0)
    noisy = xs + rng.uniform(-1e-7, 1e-7, xs.shape)
    est = SIOC(SIM1, Normalization(index=4))
    est.batch(noisy, us)
    assert est.dynamics.off == 39  # undeclared: 1e-7 is far above rounding
    est.set_precision(1e-7)
    est.batch(noisy, us)
    assert est.dynamics.off == 0 and est.dynamics.worst <= 1.0
    est.set_precision([1e-9] * 3 + [1e-7] * 2)  # per coordinate: x's too tight
    est.batch(noisy, us)
    assert est.dynamics.off > 30


def test_cli_estimate_says_the_model_does_not_match(tmp_path: Path) -> None:
    from sioc_core.data import write_csv

    A = SIM1_A * 1.05  # data of another system
    xs, us = closed_loop(A, SIM1_B, dlqr_gain(LinearModel(A, SIM1_B), SIM1_Q),
                         [1.0, 1.0, 1.0], 30)
    path = tmp_path / 'other.csv'
    write_csv(path, xs, us)
    proc = subprocess.run([sys.executable, '-m', 'sioc_ros.cli', 'estimate',
                           str(config_path('sim1')), '--data', str(path)],
                          capture_output=True, text=True, timeout=120, check=True)
    assert '29 of 29 pairs off the dynamics' in proc.stderr
    assert 'the model does not match the data' in proc.stderr
    assert '"identified": true' not in proc.stdout


def test_diagnostics_count_pairs_off_the_dynamics() -> None:
    """The node's ``estimate`` status (LiveEstimator, ROS-free) counts and names them."""
    from sioc_core.schema import load_params
    from sioc_ros.pipeline.live import ERROR, OK, LiveEstimator
    from sioc_ros.pipeline.params import problem_from_params

    t0, period = 10**18, 20_000_000
    for A, off, level in ((SIM1_A, 0, OK), (SIM1_A * 1.05, 29, ERROR)):
        xs, us = closed_loop(A, SIM1_B, dlqr_gain(LinearModel(A, SIM1_B), SIM1_Q),
                             [1.0, 1.0, 1.0], 30)
        live = LiveEstimator(problem_from_params(load_params(config_path('sim1'))))
        live.start(0.0)
        for k in range(30):
            live.state(t0 + k * period, xs[k])
            live.control(t0 + k * period, us[k])
        status = live.statuses(0.5)[1]
        values = dict(status.values)
        assert (values['off_dynamics'], values['dynamics_checked']) == (str(off), '29')
        assert status.level == level
        if off:
            assert 'the model does not match the data' in status.message


def test_output_error_fit_names_its_checks() -> None:
    """The offline peer: certified within its stated bound (4 rms std), or says why not."""
    from sioc_core.output_error import FIT_CHECKS, fit_output_error
    from sioc_core.simulate import reference_lqr

    xs, us = reference_lqr(SIM1, SIM1_Q, np.array([3.0, 3.0, 3.0]), 60)
    rng = np.random.default_rng(0)
    noisy = (xs + rng.normal(0, 1e-3, xs.shape), us + rng.normal(0, 1e-3, us.shape))
    fit = fit_output_error(SIM1, *noisy, 1e-3, 1e-3, Normalization(index=4), n_random=1)
    assert tuple(fit.checks) == FIT_CHECKS and fit.certified and fit.reason == 'certified'
    bound = 4.0 * np.sqrt(np.trace(fit.covariance)) / np.linalg.norm(fit.q)
    assert rel(fit.q, SIM1_Q) <= bound
    # the stated noise 100 x too small: the defects say the model does not match
    fit = fit_output_error(SIM1, *noisy, 1e-5, 1e-5, Normalization(index=4), n_random=1)
    assert not fit.certified and not fit.checks['dynamics']
    assert fit.reason.startswith('dynamics:')
