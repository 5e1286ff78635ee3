"""``input.mode: joint_states`` without DDS: reading by joint name, the settings, bags.

A robot publishes one JointState with every joint, in its own order and with joints the
problem does not use. The reader must pick x (positions, then velocities) and u
(efforts) by name; the live estimator must give the core's records on those pairs, and
an offline bag of such messages the same.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from helpers_nodes import CONFIG

from sioc_core.errors import ConfigError
from sioc_core.schema import load_params
from sioc_core.simulate import dlqr_gain, simulate_lqr
from sioc_ros.pipeline import bag
from sioc_ros.pipeline.convert import JointStateReader, MessageError
from sioc_ros.pipeline.live import LiveEstimator
from sioc_ros.pipeline.params import problem_from_params

T0 = 1_700_000_000 * 10**9
P = 20_000_000
STATE_JOINTS = ['shoulder', 'elbow', 'wrist']
CONTROL_JOINTS = ['elbow_motor', 'shoulder_motor']
EXTRA = ['gripper', 'camera_pan', 'caster']


def problem(**overrides):
    flat = load_params(CONFIG / 'sim1.yaml')
    flat.update({'input.mode': 'joint_states', 'input.state_joints': STATE_JOINTS,
                 'input.control_joints': CONTROL_JOINTS})
    flat.update(overrides)
    return problem_from_params(flat)


def message(stamp, x, u, rng, velocity=None, state_joints=STATE_JOINTS):
    """A JointState-like message: every joint once, shuffled, extra joints with NaN."""
    names = [*state_joints, *CONTROL_JOINTS, *EXTRA]
    order = rng.permutation(len(names))
    position = {j: float(v) for j, v in zip(state_joints, x, strict=True)}
    vel = {} if velocity is None else dict(zip(state_joints, velocity, strict=True))
    effort = {j: float(v) for j, v in zip(CONTROL_JOINTS, u, strict=True)}
    shuffled = [names[i] for i in order]
    return SimpleNamespace(
        header=SimpleNamespace(stamp=SimpleNamespace(sec=stamp // 10**9,
                                                     nanosec=stamp % 10**9)),
        name=shuffled,
        position=[position.get(j, rng.normal()) for j in shuffled],
        velocity=[vel.get(j, math.nan) for j in shuffled] if velocity is not None else [],
        effort=[effort.get(j, math.nan) for j in shuffled])


@pytest.fixture(scope='module')
def data():
    p = problem()
    xs, us = simulate_lqr(p.linear, dlqr_gain(p.linear, p.demo().q_true),
                          np.array([0.5, 1.0, -1.0]), 30)
    return p, xs, us


def test_reader_picks_joints_by_name_in_any_order():
    rng = np.random.default_rng(0)
    reader = JointStateReader(3, 2, STATE_JOINTS, CONTROL_JOINTS)
    for _ in range(20):  # a new order every message: each is looked up and cached
        x, u = rng.normal(size=3), rng.normal(size=2)
        msg = message(T0, x, u, rng)
        np.testing.assert_array_equal(reader.state(msg), x)
        np.testing.assert_array_equal(reader.control(msg), u)
    assert len(reader._state) <= reader.cache_size


def test_reader_with_velocity_and_by_position():
    rng = np.random.default_rng(1)
    reader = JointStateReader(6, 2, STATE_JOINTS, CONTROL_JOINTS, velocity=True)
    q, dq, u = rng.normal(size=3), rng.normal(size=3), rng.normal(size=2)
    msg = message(T0, q, u, rng, velocity=dq)
    np.testing.assert_array_equal(reader.state(msg), np.r_[q, dq])
    plain = JointStateReader(3, 2)  # no names: by position, as in stamped mode
    by_position = SimpleNamespace(name=[], position=[1.0, 2.0, 3.0], effort=[4.0, 5.0])
    np.testing.assert_array_equal(plain.state(by_position), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(plain.control(by_position), [4.0, 5.0])


@pytest.mark.parametrize(('edit', 'reason'), [
    (lambda m: m.name.remove('elbow'), 'missing_joint'),
    (lambda m: m.position.pop(), 'name_length_mismatch'),
    (lambda m: m.position.clear(), 'empty'),
    (lambda m: m.position.__setitem__(m.name.index('wrist'), math.inf), 'non_finite'),
    (lambda m: m.position.__setitem__(m.name.index('wrist'), 1e200), 'absurd_magnitude'),
])
def test_reader_refuses_a_bad_message_with_its_reason(edit, reason):
    rng = np.random.default_rng(2)
    reader = JointStateReader(3, 2, STATE_JOINTS, CONTROL_JOINTS)
    msg = message(T0, np.ones(3), np.ones(2), rng)
    edit(msg)
    with pytest.raises(MessageError) as info:
        reader.state(msg)
    assert info.value.reason == reason
    if reason == 'missing_joint':
        assert "'elbow'" in str(info.value)


def test_nan_in_an_unused_joint_is_fine_in_a_used_one_is_not():
    rng = np.random.default_rng(3)
    reader = JointStateReader(3, 2, STATE_JOINTS, CONTROL_JOINTS)
    msg = message(T0, np.ones(3), np.ones(2), rng)  # extra joints have NaN efforts
    np.testing.assert_array_equal(reader.control(msg), [1.0, 1.0])
    msg.effort[msg.name.index('shoulder_motor')] = math.nan
    with pytest.raises(MessageError, match='non_finite'):
        reader.control(msg)


def test_live_joint_states_equal_the_core_with_shuffled_names(data):
    p, xs, us = data
    rng = np.random.default_rng(4)
    live = LiveEstimator(p)
    keep = [k for k in range(30) if k != 17]  # one missing step
    out = []
    for k in keep:
        msg = message(T0 + k * P, xs[k], us[k], rng)
        out += live.joint_state(T0 + k * P, live.reader.state(msg), live.reader.control(msg))
    records = p.estimator().batch(xs[keep], us[keep], keep)
    assert [o.estimate.dim for o in out] == [r.dim for r in records]
    got = [o.estimate.weights for o in out if o.estimate.identified]
    want = [r.weights for r in records if r.identified]
    assert len(got) == len(want) >= 4
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-12, atol=0.0)
    assert live.missing_steps == 1
    # a repeated and an older stamp are dropped and counted, as the stamp pairer does
    assert live.joint_state(T0 + keep[-1] * P, xs[0], us[0]) == []
    assert live.joint_state(T0, xs[0], us[0]) == []
    live.reject('missing_joint', 'joint_states')
    values = dict(live.statuses(1.0)[0].values)
    assert values['joint_states_messages'] == str(len(keep) + 3)
    assert values['rejected.duplicate_stamp'] == '1' == values['rejected.stamp_backwards']
    assert values['rejected.missing_joint'] == '1'
    assert values['mode'] == 'joint_states'


@pytest.mark.parametrize(('overrides', 'key'), [
    ({'input.state_joints': None}, 'input.state_joints'),
    ({'input.control_joints': None}, 'input.control_joints'),
    ({'input.state_joints': ['a', 'b']}, 'input.state_joints'),
    ({'input.control_joints': ['a', 'b', 'c']}, 'input.control_joints'),
    ({'input.state_joints': ['a', 'b', 'a']}, 'input.state_joints'),
    ({'input.velocity': True, 'system.n': 3}, 'input.velocity'),
    ({'input.mode': 'array'}, 'input.state_joints'),
])
def test_bad_joint_settings_name_the_key(overrides, key):
    flat = load_params(CONFIG / 'sim1.yaml')
    flat.update({'input.mode': 'joint_states', 'input.state_joints': STATE_JOINTS,
                 'input.control_joints': CONTROL_JOINTS})
    flat.update(overrides)
    flat = {k: v for k, v in flat.items() if v is not None}
    with pytest.raises(ConfigError) as info:
        LiveEstimator(problem_from_params(flat))
    assert info.value.key == key, info.value


@pytest.mark.parametrize('value', ['elbow', [1, 2, 3], ['a', ''], []])
def test_joint_lists_must_be_lists_of_names(value):
    flat = load_params(CONFIG / 'sim1.yaml')
    flat['input.state_joints'] = value
    with pytest.raises(ConfigError, match=r'input\.state_joints'):
        problem_from_params(flat)


def write_joint_states_bag(path, xs, us, rng, steps, velocity=None,
                           state_joints=STATE_JOINTS):
    store = bag.typestore()
    joint_state = store.types[bag.JOINT_STATE]
    header = store.types['std_msgs/msg/Header']
    time = store.types['builtin_interfaces/msg/Time']
    with bag.BagWriter(path) as out:
        out.add_topic('/joint_states', bag.JOINT_STATE)
        for k in steps:
            stamp = T0 + k * P
            msg = message(stamp, xs[k], us[k], rng,
                          None if velocity is None else velocity[k], state_joints)
            cdr = store.serialize_cdr(joint_state(
                header=header(stamp=time(sec=stamp // 10**9, nanosec=stamp % 10**9),
                              frame_id=''),
                name=msg.name, position=np.array(msg.position, dtype=np.float64),
                velocity=np.array(msg.velocity, dtype=np.float64),
                effort=np.array(msg.effort, dtype=np.float64)), bag.JOINT_STATE)
            out.write('/joint_states', stamp, bytes(cdr))
    return path


def test_offline_joint_states_bag_equals_the_core(data, tmp_path):
    """A joint_states bag (shuffled names, extra joints) through run_bag = the core."""
    p, xs, us = data
    rng = np.random.default_rng(5)
    keep = [k for k in range(30) if k not in (9, 10)]
    path = write_joint_states_bag(tmp_path / 'robot.mcap', xs, us, rng, keep)
    records, live = bag.run_bag(p, p.estimator(), path)
    want = p.estimator().batch(xs[keep], us[keep], keep)
    assert [r.dim for r in records] == [r.dim for r in want]
    assert [r.step for r in records] == keep
    for got, ref in zip(records, want, strict=True):
        if ref.identified:
            np.testing.assert_allclose(got.weights, ref.weights, rtol=1e-12, atol=0.0)
    assert sum(r.identified for r in records) >= 4
    assert live.counts['joint_states_messages'] == len(keep)
    assert live.missing_steps == 1


def test_offline_joint_states_bag_with_velocity(tmp_path):
    """x = positions then velocities of the named joints (n = 4: two joints)."""
    rng = np.random.default_rng(0)
    a, b = np.eye(4) + 0.1 * rng.normal(size=(4, 4)), rng.normal(size=(4, 2))
    flat = load_params(CONFIG / 'sim1.yaml')
    flat.update({'system.n': 4, 'system.m': 2, 'system.A': a.ravel().tolist(),
                 'system.B': b.ravel().tolist(), 'normalization.index': 5,
                 'demo.q_true': [1.0, 2.0, 3.0, 0.5, 2.0, 1.0],
                 'demo.x0': [1.0, -1.0, 0.5, 0.0],
                 'input.mode': 'joint_states', 'input.velocity': True,
                 'input.state_joints': ['elbow', 'shoulder'],
                 'input.control_joints': CONTROL_JOINTS})
    p = problem_from_params(flat)
    xs, us = simulate_lqr(p.linear, dlqr_gain(p.linear, p.demo().q_true),
                          np.array([1.0, -1.0, 0.5, 0.2]), 30)
    path = tmp_path / 'vel.mcap'  # positions xs[:, :2], velocities xs[:, 2:]
    write_joint_states_bag(path, xs[:, :2], us, rng, range(30), velocity=xs[:, 2:],
                           state_joints=['elbow', 'shoulder'])
    records, _live = bag.run_bag(p, p.estimator(), path)
    want = p.estimator().batch(xs, us)
    assert [r.dim for r in records] == [r.dim for r in want]
    identified = [r.weights for r in records if r.identified]
    assert len(identified) == sum(r.identified for r in want) >= 3
    q = p.demo().q_true
    assert max(np.linalg.norm(w - q) / np.linalg.norm(q) for w in identified) <= 1e-6
