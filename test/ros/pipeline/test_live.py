"""sioc_ros.pipeline.live (no DDS): the node's pairing, missing steps, counters and statuses."""

from __future__ import annotations

import numpy as np
import pytest
from helpers_nodes import CONFIG

from sioc_core.pairing import Pair, StepClock
from sioc_core.schema import load_params
from sioc_core.simulate import dlqr_gain, simulate_lqr
from sioc_ros.pipeline.live import (
    ERROR,
    OK,
    WARN,
    ArrivalPairer,
    InputSettings,
    LiveEstimator,
    published_dim,
)
from sioc_ros.pipeline.params import problem_from_params

T0 = 10**18
P = 20_000_000


def problem(**overrides):
    flat = load_params(CONFIG / 'sim1.yaml')
    flat.update(overrides)
    return problem_from_params(flat)


@pytest.fixture(scope='module')
def data():
    p = problem()
    xs, us = simulate_lqr(p.linear, dlqr_gain(p.linear, p.demo().q_true),
                          np.array([0.5, 1.0, -1.0]), 30)
    return p, xs, us


def test_settings_from_the_problem_file_keys():
    s = InputSettings.from_params(problem(**{'input.mode': 'array', 'input.period': 0.01,
                                             'input.slop': 0.002}).params)
    assert (s.mode, s.period, s.slop, s.buffer, s.gap_factor) == ('array', 0.01, 0.002, 10, 1.5)


@pytest.mark.parametrize('mode', ['stamped', 'array'])
def test_live_equals_core_batch_with_a_hole(mode, data):
    p, xs, us = data
    live = LiveEstimator(problem(**{'input.mode': mode}))
    keep = [k for k in range(30) if k not in (12, 13)]
    out = []
    for k in keep:  # controls first in array mode: arrival order does not matter
        if mode == 'array':
            out += live.control(T0 + k * P, us[k])
            out += live.state(T0 + k * P, xs[k])
        else:
            out += live.state(T0 + k * P, xs[k])
            out += live.control(T0 + k * P, us[k])
    records = p.estimator().batch(xs[keep], us[keep], keep)
    assert [published_dim(o.estimate, 8) for o in out] == [
        8 if r.dim is None else r.dim for r in records]
    assert [o.follows for o in out] == [i > 0 and keep[i] == keep[i - 1] + 1
                                        for i in range(len(keep))]
    assert live.missing_steps == 1
    assert live.counts['pairs'] == len(keep)
    assert live.counts['identifications'] == sum(r.identified for r in records) >= 4


def test_rejects_and_statuses(data):
    p, xs, us = data
    live = LiveEstimator(p, InputSettings(warn_after=5.0, period=P * 1e-9))
    live.start(0.0)
    (status_in, status_est) = live.statuses(1.0)
    assert (status_in.level, status_in.message) == (WARN, 'no input since last report')
    assert status_est.level == OK and status_est.name == '/sioc_estimator: estimate'
    live.reject('wrong_length', 'state')
    live.state(T0, xs[0])  # never paired: the control has another stamp
    live.control(T0 + 1, us[0])
    status_in, _ = live.statuses(2.0)
    assert status_in.level == ERROR  # samples but no pair
    values = dict(status_in.values)
    assert values['rejected.wrong_length'] == '1' and values['state_messages'] == '2'
    for k in range(1, 7):
        for item in live.state(T0 + k * P, xs[k]) + live.control(T0 + k * P, us[k]):
            if item.estimate.identified:
                live.mark_identified(3.0)
    status_in, status_est = live.statuses(4.0)
    values = dict(status_in.values)
    # the waiting state and control aged out, counted, when newer pairs completed
    assert values['rejected.unpaired_state'] == '1' == values['rejected.unpaired_control']
    assert status_in.level == WARN  # drops since the previous report
    assert status_est.level == OK and status_est.message == 'identified'
    est = dict(status_est.values)
    assert est['identifications'] == '1' and est['dim'] == '1'
    # the method's statistics by their names (docs/comparison.md), as the records gave them
    for prefix, rec in (('stats.', live.last), ('last_identified_stats.', live.last_identified)):
        assert rec is not None and rec.stats is not None
        assert {k for k in est if k.startswith(prefix)} == {
            prefix + k for k in ('sigma_ratio', 'rel_residual')}
        assert all(est[prefix + k] == f'{v:.6g}' for k, v in rec.stats.items())
    assert float(est['last_identified_stats.sigma_ratio']) >= 1e3  # estimator.gap_min
    _, status_est = live.statuses(9.0)
    assert status_est.level == WARN and 'no identification for 6.0 s' in status_est.message


def test_estimator_error_is_counted_and_breaks_the_sequence(data):
    _, xs, us = data
    live = LiveEstimator(problem(**{'input.period': P * 1e-9}))  # every pair decided at once
    live.state(T0, xs[0])
    live.control(T0, us[0])
    bad_x = np.array([1e200, 0.0, 0.0])  # finite, but its square overflows: refused
    assert live.state(T0 + P, bad_x) + live.control(T0 + P, us[1]) == []
    assert live.rejected['estimator_error'] == 1
    out = live.state(T0 + 2 * P, xs[2]) + live.control(T0 + 2 * P, us[2])
    assert out[0].estimate.action == 'reinit'  # starts afresh after the lost pair
    _, status_est = live.statuses(1.0)
    assert status_est.level == ERROR


def test_reset_clears_estimator_not_counters(data):
    p, xs, us = data
    live = LiveEstimator(p, InputSettings(period=P * 1e-9))
    for k in range(6):
        live.state(T0 + k * P, xs[k])
        live.control(T0 + k * P, us[k])
    assert live.estimator.q is not None
    live.reset(5.0)
    assert live.estimator.q is None and live.last is None
    out = live.state(T0 + 6 * P, xs[6]) + live.control(T0 + 6 * P, us[6])
    assert out[0].estimate.dim is None and not out[0].follows
    assert live.counts['pairs'] == 7 and live.counts['resets'] == 1


def test_velocity_needs_even_n():
    with pytest.raises(ValueError, match='input.velocity'):
        LiveEstimator(problem(**{'input.velocity': True}))


def test_arrival_pairer_fifo_buffer_and_age():
    pairer = ArrivalPairer(buffer=2, max_age=1.0)
    x, u = np.zeros(3), np.ones(2)
    assert pairer.add_state(1, x) == [] and pairer.add_state(2, x) == []
    assert pairer.add_state(3, x) == []  # beyond the buffer: the oldest is dropped
    assert pairer.dropped['unpaired_state'] == 1
    pair = pairer.add_control(4, u)[0]
    assert pair.stamp == 2 and pair.u is u
    pairer.add_control(3 + 2 * 10**9, u)  # the waiting state (stamp 3) aged out first
    assert pairer.dropped['unpaired_state'] == 2 and pairer.waiting == 1


@pytest.mark.parametrize('method', ['rows', 'paper', 'robust', 'molloy2020', 'jin2021', 'batch'])
def test_every_estimator_method_runs_live(method, data):
    """The node runs whatever ``estimator.method`` names (SIOC and the peers)."""
    p, xs, us = data
    live = LiveEstimator(problem(**{'estimator.method': method}))
    for k in range(30):
        live.state(T0 + k * P, xs[k])
        live.control(T0 + k * P, us[k])
    assert live.counts['pairs'] == 30 and live.rejected['estimator_error'] == 0
    assert live.counts['identifications'] >= 1
    assert np.linalg.norm(live.last.weights - p.demo().q_true) <= 1e-4 * np.linalg.norm(
        p.demo().q_true)
    live.reset(0.0)
    assert live.last is None


@pytest.mark.parametrize('period', [P * 1e-9, None])  # given, or learned from the stamps
def test_pairs_lost_are_counted_from_the_stamp_gaps(period, data):
    """Holes of 3 and 1 pairs, and a pair whose control was lost: 5 pairs lost."""
    _p, xs, us = data
    overrides = {} if period is None else {'input.period': period}
    live = LiveEstimator(problem(**overrides))
    for k in range(30):
        if k in (10, 11, 12, 20):
            continue  # the whole pair lost (the network, a full queue)
        live.state(T0 + k * P, xs[k])
        if k != 25:  # only the state arrived: no pair at k
            live.control(T0 + k * P, us[k])
    live.flush()
    first = live.statuses(1.0)[0]
    inputs = dict(first.values)
    assert first.level == WARN and first.message.startswith('5 pairs lost (stamp gaps)')
    assert inputs['pairs_lost'] == '5'
    assert inputs['missing_steps'] == '3'
    assert inputs['pairs_processed'] == str(30 - 5)
    status = live.statuses(2.0)[0]
    assert 'pairs lost' not in status.message  # reported once, in the window it happened



def test_the_step_decisions_are_the_step_clocks_on_a_drifting_stream():
    """The live estimator leaves the step clock's learned period alone: same decisions.

    A stream whose period drifts (±3 % a step) and whose stamps jitter (±P/4), with
    holes of 1-2 steps: the pairs' ``follows`` equal those of a
    :class:`~sioc_core.pairing.StepClock` fed the same pairs, and asked for its period
    only where the loss in a hole is counted (reading it refines a learned period).
    """
    p = problem()  # no input.period: learned from the stamps
    xs, us = simulate_lqr(p.linear, dlqr_gain(p.linear, p.demo().q_true),
                          np.array([0.5, 1.0, -1.0]), 60)
    for seed in range(10):
        rng = np.random.default_rng(seed)
        live, clock = LiveEstimator(p), StepClock(None, p.params['input.gap_factor'])
        t, period, ours, theirs = T0, P, [], []
        for k in range(60):
            period = int(period * (1 + rng.uniform(-0.03, 0.03)))
            t += period * (1 if rng.random() > 0.1 else int(rng.integers(2, 4)))
            stamp = t + int(rng.integers(-P // 4, P // 4))
            live.state(stamp, xs[k])
            ours += [o.follows for o in live.control(stamp, us[k])]
            for _pair, follows in clock.push(Pair(stamp, xs[k], us[k])):
                if theirs and not follows:
                    assert clock.period is not None  # as the loss count reads it
                theirs.append(follows)
        assert ours == theirs, seed
        assert live.missing_steps == clock.gaps >= 1
