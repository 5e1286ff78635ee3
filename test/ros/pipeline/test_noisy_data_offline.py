"""Noisy data offline (no DDS): weights that switch, change detection, the demo's noise.

- ``demo.q_switch`` / ``demo.switch_step``: validated, honoured by ``sioc simulate`` and
  by :class:`sioc_ros.pipeline.demo_data.LqrStream` (the demo publisher's stream);
- a bag from ``sioc simulate`` with a switch and noise: ``sioc estimate`` flags the change
  at the switch and ends at the new weights, consistent with its std and at the floor;
- the demo's stream with constant weights over 96 seeds: no more alarms than the test's
  false-alarm rate allows;
- the live estimator counts the changes and reports them (and the std) in diagnostics;
- the consistency test and the relative-noise convention of the demo.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy import stats

from sioc_core import crb
from sioc_core.errors import ConfigError
from sioc_core.noisy import Tuning
from sioc_core.paper import config_path
from sioc_core.simulate import dlqr_gain, simulate_lqr
from sioc_ros.cli import demo as demo_cli
from sioc_ros.cli import main as cli
from sioc_ros.pipeline.demo_data import (
    LqrStream,
    clean_run,
    consistency,
    mahalanobis,
    measurement_stds,
    relative_stds,
)
from sioc_ros.pipeline.live import LiveEstimator
from sioc_ros.pipeline.params import load_problem, problem_from_params

Q_SWITCH = np.array([3.0, 1.0, 1.0, 1.0, 1.0])
SIM1 = config_path('sim1')
DEMO = config_path('demo')


def sim1(**flat):
    """Sim 1 with dotted overrides."""
    return problem_from_params({**load_problem(SIM1).params, **flat})


def write_config(tmp_path: Path, base: Path, demo: dict, noise: dict | None = None,
                 name: str = 'problem.yaml') -> Path:
    """``base`` with its demo section updated by ``demo`` and a ``noise`` section."""
    doc = yaml.safe_load(base.read_text(encoding='utf-8'))
    params = doc['/**']['ros__parameters']
    params['demo'] = {**params['demo'], **demo}
    if noise is not None:
        params['noise'] = noise
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc), encoding='utf-8')
    return path


def sioc(capsys, *args):
    code = cli.main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


# --------------------------------------------------------------------------- the keys
@pytest.mark.parametrize(('flat', 'key', 'words'), [
    ({'demo.q_switch': list(Q_SWITCH)}, 'demo.switch_step', 'missing'),
    ({'demo.switch_step': 10}, 'demo.q_switch', 'missing'),
    ({'demo.q_switch': [1.0, 2.0], 'demo.switch_step': 10}, 'demo.q_switch', 'expected 5'),
    ({'demo.q_switch': list(Q_SWITCH), 'demo.switch_step': 0}, 'demo.switch_step', '>= 1'),
    ({'demo.q_switch': 'fast', 'demo.switch_step': 3}, 'demo.q_switch', 'list of numbers'),
])
def test_switch_keys_are_validated_naming_the_key(flat, key, words) -> None:
    with pytest.raises(ConfigError) as info:
        sim1(**flat).demo()
    assert info.value.key == key and words in str(info.value)


def test_simulate_refuses_a_switch_after_the_end(tmp_path, capsys) -> None:
    cfg = write_config(tmp_path, SIM1, {'q_switch': Q_SWITCH.tolist(), 'switch_step': 50})
    code, _out, err = sioc(capsys, 'simulate', cfg, '--out', tmp_path / 'x.csv')
    assert code == 2
    assert 'demo.switch_step' in err and 'not before the end of the run (50 pairs)' in err
    assert not (tmp_path / 'x.csv').exists()


def test_simulate_switches_the_gain_from_the_state_reached(tmp_path, capsys) -> None:
    cfg = write_config(tmp_path, SIM1, {'q_switch': Q_SWITCH.tolist(), 'switch_step': 20})
    code, _out, _err = sioc(capsys, 'simulate', cfg, '--out', tmp_path / 'run.csv')
    assert code == 0
    data = np.loadtxt(tmp_path / 'run.csv', delimiter=',', skiprows=1)
    xs, us = data[:, 1:4], data[:, 4:6]
    model = load_problem(cfg).linear
    K1, K2 = dlqr_gain(model, [1.0, 4.0, 2.0, 3.0, 1.0]), dlqr_gain(model, Q_SWITCH)
    np.testing.assert_allclose(us[:20], -xs[:20] @ K1.T, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(us[20:], -xs[20:] @ K2.T, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(xs[1:], xs[:-1] @ model.A.T + us[:-1] @ model.B.T,
                               rtol=1e-12, atol=1e-14)  # one motion: no jump at the switch
    assert np.abs(us[20] + K1 @ xs[20]).max() > 1e-3  # the old gain no longer holds


def test_the_noise_section_is_the_noise_simulate_adds(tmp_path, capsys) -> None:
    sx, su = np.array([1e-3, 2e-4, 3e-3]), np.array([2e-3, 5e-3])
    cfg = write_config(tmp_path, SIM1, {'steps': 400},
                       {'state_std': sx.tolist(), 'control_std': su.tolist()})
    clean = write_config(tmp_path, SIM1, {'steps': 400}, name='clean.yaml')
    assert sioc(capsys, 'simulate', cfg, '--out', tmp_path / 'noisy.csv')[0] == 0
    assert sioc(capsys, 'simulate', clean, '--out', tmp_path / 'clean.csv')[0] == 0
    diff = (np.loadtxt(tmp_path / 'noisy.csv', delimiter=',', skiprows=1)
            - np.loadtxt(tmp_path / 'clean.csv', delimiter=',', skiprows=1))[:, 1:]
    ratio = diff.std(axis=0) / np.concatenate((sx, su))
    assert np.all(np.abs(ratio - 1.0) < 0.15), ratio  # 400 samples: ±7 % per std
    np.testing.assert_array_equal(measurement_stds(load_problem(cfg))[0], sx)


# --------------------------------------------------------------------------- the bag
def test_bag_with_a_switch_and_noise_flags_it_and_reaches_the_new_weights(tmp_path,
                                                                          capsys) -> None:
    """sim 1, q switches at pair 20 of 60; noise 1e-4 of the clean run's spread."""
    switch, steps = 20, 60
    demo = {'q_switch': Q_SWITCH.tolist(), 'switch_step': switch, 'steps': steps}
    base = write_config(tmp_path, SIM1, demo)
    problem = load_problem(base)
    xs, us, end = clean_run(problem, problem.demo().x0, steps)
    sx, su = crb.relative_noise(np.vstack((xs, end)), us, 1e-4)
    cfg = write_config(tmp_path, SIM1, demo, {'state_std': sx.tolist(),
                                              'control_std': su.tolist()})
    assert sioc(capsys, 'simulate', cfg, '--out', tmp_path / 'run.mcap')[0] == 0
    code, out, _err = sioc(capsys, 'estimate', cfg, '--data', tmp_path / 'run.mcap')
    assert code == 0
    records = [json.loads(line) for line in out.splitlines()]
    assert len(records) == steps
    changes = [r for r in records if r['change'] is not None]
    assert len(changes) == 1
    change = changes[0]
    assert switch <= change['change'] <= change['step'] <= switch + 3
    assert change['reason'] == f"change detected: restarted from step {change['change']}"
    assert change['weights'] is None  # the stale estimate withdrawn
    final = next(r for r in reversed(records) if r['identified'])
    q, std = np.array(final['weights']), np.array(final['std'])
    C = np.array(final['covariance'])
    ok, d2, dof, limit = consistency(q, Q_SWITCH, C)
    assert ok and dof == 4, (d2, limit)
    assert np.all(np.abs(q - Q_SWITCH) <= 4.0 * std)  # each weight within 4 std
    # the floor: the Cramér–Rao bound of the pairs after the switch, for the new weights
    floor = crb.crb_pmp(problem.model, Q_SWITCH, xs[switch:], us[switch:], sx, su,
                        problem.normalization)
    assert final['stats']['rel_std'] == pytest.approx(floor.rms, rel=0.3)
    # the old weights are far outside it
    assert consistency(q, problem.demo().q_true, C)[1] > 1e3 * limit


# --------------------------------------------------------------------------- false alarms
@pytest.mark.slow
def test_constant_weights_raise_no_more_alarms_than_the_stated_rate() -> None:
    """The demo's stream (sim 1, episodes of 40) at σ = 1e-3, 96 seeds of 120 pairs."""
    base = load_problem(DEMO)
    sx, su = relative_stds(base, 1e-3)
    problem = problem_from_params({**base.params, 'noise.state_std': sx,
                                   'noise.control_std': su})
    stream = LqrStream(problem, 2)
    alarms = tested = 0
    for seed in range(96):
        stream.restart(1000 + seed)
        ticks, xs, us = stream.take(120)
        records = problem.estimator().batch(xs, us, ticks)
        alarms += sum(r.change is not None for r in records)
        tested += sum(r.identified for r in records)  # the pairs the change test ran on
    assert tested > 96 * 90
    # at most Tuning.alpha per tested pair: the count is below Poisson's 1 - 1e-3 quantile
    bound = stats.poisson.ppf(1.0 - 1e-3, Tuning().alpha * tested)
    assert alarms <= bound, (alarms, tested, bound)


# --------------------------------------------------------------------------- live
def test_live_estimator_counts_changes_and_reports_them() -> None:
    """The demo's stream with a switch at pair 100, through LiveEstimator's pairing."""
    base = load_problem(DEMO)
    sx, su = relative_stds(base, 1e-3)
    problem = problem_from_params({**base.params, 'demo.q_switch': Q_SWITCH,
                                   'demo.switch_step': 100, 'input.period': 0.02,
                                   'noise.state_std': sx, 'noise.control_std': su})
    ticks, xs, us = LqrStream(problem, 2).take(160)
    live = LiveEstimator(problem)
    t0, period = 10**18, 20_000_000
    processed = []
    for tick, x, u in zip(ticks, xs, us, strict=True):
        live.state(t0 + tick * period, x)
        processed += live.control(t0 + tick * period, u)
    records = [p.estimate for p in processed]
    assert len(records) == 160
    core = problem.estimator().batch(xs, us, ticks)  # the same pairs, the holes as breaks
    assert [r.change is not None for r in records] == [r.change is not None for r in core]
    np.testing.assert_array_equal(records[-1].weights, core[-1].weights)
    changes = [r for r in records if r.change is not None]
    assert live.counts['changes'] == len(changes) == 1
    assert 100 <= changes[0].change <= changes[0].step <= 105
    values = dict(next(s for s in live.statuses(0.0) if s.name.endswith('estimate')).values)
    assert values['changes'] == '1'
    assert values['last_change'] == str(changes[0].change)
    assert values['last_change_at'] == str(changes[0].step)
    assert values['last_change_reason'].startswith('change detected: restarted from step')
    assert values['reason'] == records[-1].reason
    np.testing.assert_allclose([float(v) for v in values['std'].split()], records[-1].std,
                               rtol=1e-11)
    assert consistency(records[-1].weights, Q_SWITCH, records[-1].covariance)[0]


# --------------------------------------------------------------------------- helpers
def test_mahalanobis_and_consistency() -> None:
    C = np.diag([1.0, 4.0, 0.0])  # a known element: no variance
    assert mahalanobis(np.array([1.0, 2.0, 0.0]), C) == pytest.approx((2.0, 2))
    ok, d2, dof, limit = consistency([1.0, 2.0, 5.0], [0.0, 0.0, 5.0], C)
    assert d2 == pytest.approx(2.0)
    assert ok and dof == 2 and limit == pytest.approx(stats.chi2.ppf(0.999, 2))
    # calibrated: errors drawn from C fail at about the test's level
    rng = np.random.default_rng(0)
    L = rng.normal(size=(4, 4))
    C = L @ L.T
    C[:, 3] = C[3, :] = 0.0
    draws = rng.multivariate_normal(np.zeros(4), C, size=20000)
    fails = sum(not consistency(e, np.zeros(4), C)[0] for e in draws)
    assert fails <= stats.binom.ppf(0.999, 20000, 1e-3)
    assert not consistency([0.0, 0.0, 10.0], [0.0, 0.0, 0.0], np.diag([1.0, 1.0, 1e-4]))[0]


def test_relative_stds_follow_the_noise_convention() -> None:
    """σ × the std of the demo's first clean episode (K + 1 states, K controls)."""
    problem = load_problem(DEMO)
    demo = problem.demo()
    K = int(problem.params['demo.episode_steps'])
    xs, us = simulate_lqr(problem.linear, dlqr_gain(problem.linear, demo.q_true), demo.x0,
                          K + 1)
    sx, su = relative_stds(problem, 1e-3)
    np.testing.assert_allclose(sx, 1e-3 * xs.std(axis=0), rtol=1e-12)
    np.testing.assert_allclose(su, 1e-3 * us[:K].std(axis=0), rtol=1e-12)
    args = demo_cli.noise_args(problem, 1e-3)
    assert args[0] == '-p' and args[1].startswith('noise.state_std:=[')
    np.testing.assert_allclose(demo_cli.noise_params(args)['noise.state_std'], sx, rtol=1e-9)


def test_demo_refuses_a_bad_noise_level(capsys) -> None:
    with pytest.raises(SystemExit) as info:
        demo_cli.main(['--noise', '0'])
    assert info.value.code == 2
    assert '--noise must be positive' in capsys.readouterr().err
