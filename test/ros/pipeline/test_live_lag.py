"""sioc_ros.pipeline.live (no DDS): the lag and backlog the node reports (issue 21)."""

from __future__ import annotations

import numpy as np
import pytest
from helpers_nodes import CONFIG

from sioc_core.schema import load_params
from sioc_core.simulate import dlqr_gain, simulate_lqr
from sioc_ros.pipeline.live import OK, WARN, InputSettings, LiveEstimator
from sioc_ros.pipeline.params import problem_from_params

T0 = 10**18
P = 20_000_000


@pytest.fixture(scope='module')
def data():
    p = problem_from_params(load_params(CONFIG / 'sim1.yaml'))
    xs, us = simulate_lqr(p.linear, dlqr_gain(p.linear, p.demo().q_true),
                          np.array([0.5, 1.0, -1.0]), 30)
    return p, xs, us


def test_lag_and_backlog_say_when_the_estimator_falls_behind(data):
    """Lag = now − stamp of each processed pair; WARN once it is 3 periods above its floor."""
    p, xs, us = data
    live = LiveEstimator(p, InputSettings(period=P * 1e-9))
    offset = 7 * P // 2  # the stamps' clock differs from ours by 3.5 periods (transport, ...)
    now = [T0 + offset]
    live.now_ns = lambda: now[0]
    live.start(0.0)
    for k in range(6):  # keeping up: each pair estimated one period after the previous
        now[0] = T0 + offset + k * P
        live.state(T0 + k * P, xs[k])
        live.control(T0 + k * P, us[k])
    status_in, _ = live.statuses(1.0)
    values = dict(status_in.values)
    assert status_in.level == OK, status_in.message
    assert float(values['lag']) == pytest.approx(offset * 1e-9, abs=1e-12)
    assert float(values['lag_max']) == pytest.approx(offset * 1e-9, abs=1e-12)
    assert float(values['backlog_pairs']) == 0.0
    for k in range(6, 12):  # falling behind: each estimate takes 1.8 periods
        now[0] += 9 * P // 5
        live.state(T0 + k * P, xs[k])
        live.control(T0 + k * P, us[k])
    status_in, _ = live.statuses(2.0)
    values = dict(status_in.values)
    behind = 6 * 0.8 * P * 1e-9  # 0.8 period more per pair
    assert status_in.level == WARN and 'falling behind the input' in status_in.message
    assert float(values['lag']) == pytest.approx(offset * 1e-9 + behind, abs=1e-12)
    assert float(values['backlog_pairs']) == pytest.approx(4.8, abs=1e-9)
    _, _ = live.statuses(3.0)  # no new pairs: lag_max restarts, lag stays the last one
    status_in, _ = live.statuses(4.0)
    values = dict(status_in.values)
    assert values['lag_max'] == '' and float(values['lag']) > 0.0
    live.reset()
    assert live.lag is None and live.lag_min is None


def test_without_a_clock_no_lag_is_reported(data):
    p, xs, us = data
    live = LiveEstimator(p, InputSettings(period=P * 1e-9))
    for k in range(4):
        live.state(T0 + k * P, xs[k])
        live.control(T0 + k * P, us[k])
    values = dict(live.statuses(1.0)[0].values)
    assert values['lag'] == values['lag_max'] == values['backlog_pairs'] == ''
