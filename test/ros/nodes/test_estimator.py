"""The ``sioc_estimator`` node over real DDS, in separate processes (domains 110-119).

CI runs these inside a private network namespace (scripts/test.sh); every process has
loopback-only discovery, its own domain id and log directory.
"""

from __future__ import annotations

import itertools
import signal

import numpy as np
import pytest
from helpers_nodes import (
    CONFIG,
    Capture,
    RosNode,
    deep_qos,
    finish,
    joint_states,
    latched_qos,
    node_cmd,
    rel_err,
    spawn,
    stamp_of,
    stop_all,
    wait_heard,
)

from sioc_core.problem import load_problem
from sioc_core.simulate import dlqr_gain, simulate_lqr

pytestmark = pytest.mark.ros

from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

SIM1 = CONFIG / 'sim1.yaml'
T0 = 1_700_000_000 * 10**9  # stamp of step 0 in the lock-step tests
PERIOD = 20_000_000  # 50 Hz


@pytest.fixture(scope='module')
def sim1():
    return load_problem(SIM1)


def core_dims(problem, xs, us, steps):
    """The core's dimension per pair (None → N) and its identified weights."""
    records = problem.estimator().batch(xs, us, steps)
    size = problem.model.n + problem.model.n_f
    return ([size if r.dim is None else r.dim for r in records],
            [r.weights for r in records if r.identified])


def labels_from_gaps(stamps, gap_ns):
    """Step labels: +1 per pair, +2 across a gap above ``gap_ns`` (a break for batch)."""
    labels = [0]
    for a, b in itertools.pairwise(stamps):
        labels.append(labels[-1] + (2 if b - a > gap_ns else 1))
    return labels


# ------------------------------------------------------------- demo publisher → node
@pytest.mark.parametrize(('mode', 'domain'), [('stamped', 110), ('array', 111)])
def test_node_recovers_sim1_from_demo_publisher(mode, domain, sim1, tmp_path):
    """Two processes: weights ≤ 1e-6 relative; dims = the core's on the same data."""
    steps, rate = 70, 100.0
    mode_args = ['-p', f'input.mode:={mode}']
    if mode == 'array':  # no stamps: missing steps from the publish times, known period
        mode_args += ['-p', f'input.period:={1.0 / rate}']
    ros = RosNode('capture', domain, tmp_path)
    cap = Capture(ros, mode)
    est = spawn(node_cmd('nodes.estimator', SIM1, *mode_args), domain, tmp_path)
    assert cap.wait_estimator(ros), 'the estimator did not come up'
    demo = spawn(node_cmd('nodes.demo_lqr', SIM1, *mode_args, '-p', f'demo.max_steps:={steps}',
                          '-p', f'demo.rate:={rate}', '-p', 'demo.episode_steps:=30',
                          '-p', 'demo.wait_for_subscribers:=2'), domain, tmp_path)
    try:
        assert ros.spin_until(lambda: demo.poll() is not None, 40), 'demo did not finish'
        assert ros.spin_until(lambda: len(cap.dims) >= steps, 10), cap.dims
        ros.spin_for(0.2)
    finally:
        ros.close()
        rc_demo, _, err_demo = finish(demo)
        rc_est, _, err_est = finish(est, signal.SIGINT)
    assert rc_demo == 0, err_demo
    assert rc_est == 0, err_est
    assert 'Traceback' not in err_est + err_demo
    q = sim1.demo().q_true
    assert cap.truth and np.array_equal(cap.truth[-1].data, q)
    assert [d.label for d in cap.truth[-1].layout.dim] == ['q', *sim1.model.labels]
    # the weights: every identification within 1e-6 relative, labelled layout
    assert len(cap.weights) >= 10
    assert max(rel_err(w.data, q) for w in cap.weights) <= 1e-6
    layout = cap.weights[-1].layout.dim
    assert (layout[0].label, layout[0].size, layout[0].stride) == ('q', 5, 5)
    assert [(d.label, d.size, d.stride) for d in layout[1:]] == [
        (label, 1, 1) for label in sim1.model.labels]
    # the dims: the core on exactly the pairs the node saw, holes as breaks
    assert len(cap.states) == len(cap.controls) == steps == len(cap.dims)
    xs = np.array([x for _, x in cap.states])
    us = np.array([u for _, u in cap.controls])
    stamps = [s for s, _ in cap.states]
    if mode == 'stamped':
        assert stamps == [s for s, _ in cap.controls]
    period_ns = round(1e9 / rate)
    labels = labels_from_gaps(stamps, 1.5 * period_ns)
    assert labels[-1] - labels[0] >= steps + 1  # the re-excitations left holes
    dims, identified = core_dims(sim1, xs, us, labels)
    assert cap.dims == dims
    assert len(cap.weights) == len(identified)
    for got, want in zip(cap.weights, identified, strict=True):
        np.testing.assert_allclose(got.data, want, rtol=1e-12, atol=0.0)


# ------------------------------------------------------------- lock-step from the test
def lockstep(ros, cap, pub_x, pub_u, items, timeout=10.0):
    """Publish (stamp, x, u) items one at a time; after each, wait for its dim."""
    for stamp, x, u, expect_dim in items:
        want = len(cap.dims) + (1 if expect_dim else 0)
        if x is not None:
            pub_x.publish(joint_states(stamp, x=x))
        if u is not None:
            pub_u.publish(joint_states(stamp, u=u))
        if expect_dim:
            assert ros.spin_until(lambda want=want: len(cap.dims) >= want, timeout), \
                f'no dim for stamp {stamp}'
        else:
            ros.spin_for(0.05)


def wait_subscribed(ros, topics, publishers=()):
    return ros.spin_until(lambda: all(ros.node.count_subscribers(t) >= 1 for t in topics)
                          and all(ros.node.count_publishers(t) >= 1 for t in publishers), 20)


def test_dims_follow_core_with_hole_bad_messages_and_diagnostics(sim1, tmp_path):
    """Pairs from this process: dims as the core (hole = break), rejects counted."""
    domain = 112
    model = sim1.linear
    gain = dlqr_gain(model, sim1.demo().q_true)
    xs, us = simulate_lqr(model, gain, np.array([0.8, -1.2, 1.5]), 50)
    keep = [k for k in range(50) if k != 20]  # step 20 never published: a missing step
    # lock step: the period given, so each pair is decided at once (a learned period holds
    # a stream's first pairs until it is confirmed)
    est = spawn(node_cmd('nodes.estimator', SIM1, '-p', 'diagnostics.period:=0.2',
                         '-p', f'input.period:={PERIOD / 1e9}'), domain, tmp_path)
    ros = RosNode('lockstep', domain, tmp_path)
    cap = Capture(ros)
    pub_x = ros.node.create_publisher(JointState, '/state', deep_qos(100))
    pub_u = ros.node.create_publisher(JointState, '/control', deep_qos(100))
    try:
        assert wait_subscribed(ros, ['/state', '/control'],
                               ['/sioc_estimator/intersection_dim'])
        assert wait_heard(ros, cap.diags)  # the estimator's outputs reach us
        items = [(T0 + k * PERIOD, xs[k], us[k], True) for k in keep[:10]]
        # bad messages between steps: each is dropped and counted, never estimated
        items += [(T0 + 9 * PERIOD + 1000, xs[0][:2], None, False),   # wrong_length
                  (T0 + 9 * PERIOD + 2000, None, [np.nan, 0.0], False),  # non_finite
                  (T0 + 9 * PERIOD + 3000, None, [], False),            # empty
                  (T0 + 9 * PERIOD + 4000, xs[0], None, False)]         # waits: unpaired
        items += [(T0 + k * PERIOD, xs[k], us[k], True) for k in keep[10:]]
        lockstep(ros, cap, pub_x, pub_u, items)
        ros.spin_for(0.5)
        # a late subscriber still gets the latest estimate (transient local)
        late = []
        ros.node.create_subscription(Float64MultiArray, '/sioc_estimator/weights',
                                     late.append, latched_qos())
        assert ros.spin_until(lambda: late, 10)
        n_diag = len(cap.diags)
        assert ros.spin_until(lambda: len(cap.diags) >= n_diag + 2, 10)
        inputs, in_status = cap.last_diag(': input')
        estimate, est_status = cap.last_diag(': estimate')
    finally:
        ros.close()
        rc, _, err = finish(est, signal.SIGINT)
    assert rc == 0, err
    assert 'Traceback' not in err
    dims, identified = core_dims(sim1, xs[keep], us[keep], keep)
    assert cap.dims == dims
    assert dims[20] == 8  # the pair after the hole starts afresh (N = n + n_f)
    assert len(cap.weights) == len(identified) >= 8
    for got, want in zip(cap.weights, identified, strict=True):
        np.testing.assert_allclose(got.data, want, rtol=1e-12, atol=0.0)
    np.testing.assert_array_equal(late[-1].data, cap.weights[-1].data)
    records = sim1.estimator().batch(xs[keep], us[keep], keep)
    # diagnostics: complete counters
    assert inputs['pairs_processed'] == str(len(keep))
    assert inputs['rejected.wrong_length'] == '1'
    assert inputs['rejected.non_finite'] == '1'
    assert inputs['rejected.empty'] == '1'
    assert inputs['rejected.unpaired_state'] == '1'
    assert inputs['rejected_total'] == '4'
    assert inputs['missing_steps'] == '1'
    assert inputs['state_messages'] == str(len(keep) + 2)
    assert inputs['control_messages'] == str(len(keep) + 2)
    assert float(inputs['period']) == pytest.approx(PERIOD * 1e-9)
    assert in_status.level == b'\x01'  # no input in the last period: WARN
    assert estimate['identifications'] == str(len(identified))
    assert estimate['certified'] == str(sum(r.certified for r in records))
    assert estimate['reinit'] == str(sum(r.action == 'reinit' for r in records)) == '2'
    assert estimate['intersect'] == str(len(keep) - 2)
    assert estimate['skip'] == '0' and estimate['resets'] == '0'
    assert estimate['dim'] == str(dims[-1])
    assert estimate['labels'] == ' '.join(sim1.model.labels)
    np.testing.assert_allclose([float(v) for v in estimate['weights'].split()],
                               identified[-1], rtol=1e-11)
    assert est_status.level == b'\x00'
    assert est_status.hardware_id == '/sioc_estimator'


def test_reset_service_namespace_remap_and_slop(sim1, tmp_path):
    """In a namespace with a remapped state topic and stamp slop: ~/reset starts afresh."""
    domain = 113
    model = sim1.linear
    xs, us = simulate_lqr(model, dlqr_gain(model, sim1.demo().q_true), np.ones(3), 12)
    est = spawn(node_cmd('nodes.estimator', SIM1, '-r', '__ns:=/robot1',
                         '-r', 'state:=measured_state', '-p', 'input.slop:=0.002',
                         '-p', 'diagnostics.period:=0.2', '-p', f'input.period:={PERIOD / 1e9}'),
                domain, tmp_path)
    ros = RosNode('reset_check', domain, tmp_path)
    cap = Capture(ros, ns='/robot1')
    pub_x = ros.node.create_publisher(JointState, '/robot1/measured_state', deep_qos(100))
    pub_u = ros.node.create_publisher(JointState, '/robot1/control', deep_qos(100))
    client = ros.node.create_client(Trigger, '/robot1/sioc_estimator/reset')
    try:
        assert wait_subscribed(ros, ['/robot1/measured_state', '/robot1/control'])
        assert client.wait_for_service(timeout_sec=10)
        assert wait_heard(ros, cap.diags)  # the estimator's outputs reach us
        # controls stamped 1 ms after their states: paired within the 2 ms slop
        for k in range(7):
            want = len(cap.dims) + 1
            pub_x.publish(joint_states(T0 + k * PERIOD, x=xs[k]))
            pub_u.publish(joint_states(T0 + k * PERIOD + 1_000_000, u=us[k]))
            assert ros.spin_until(lambda want=want: len(cap.dims) >= want, 10)
        assert cap.dims == [8, 5, 4, 3, 2, 1, 4]
        # ~/weights is another writer: its one message may land after the later dims
        ros.spin_until(lambda: len(cap.weights) >= 1, 10)
        assert len(cap.weights) == 1
        future = client.call_async(Trigger.Request())
        assert ros.spin_until(future.done, 10)
        response = future.result()
        assert response.success and response.message == 'estimator reset after 7 pairs'
        # the next consecutive pair is a first pair again: the whole space, then 5, 4
        for k in range(7, 10):
            want = len(cap.dims) + 1
            pub_x.publish(joint_states(T0 + k * PERIOD, x=xs[k]))
            pub_u.publish(joint_states(T0 + k * PERIOD + 1_000_000, u=us[k]))
            assert ros.spin_until(lambda want=want: len(cap.dims) >= want, 10)
        n_diag = len(cap.diags)
        assert ros.spin_until(lambda: len(cap.diags) > n_diag, 10)
        estimate, _ = cap.last_diag(': estimate')
        # problem parameters are read at start: a later change is refused, naming it
        setter = ros.node.create_client(SetParameters, '/robot1/sioc_estimator/set_parameters')
        assert setter.wait_for_service(timeout_sec=10)
        request = SetParameters.Request(parameters=[Parameter(
            'input.slop', Parameter.Type.DOUBLE, 0.5).to_parameter_msg()])
        future = setter.call_async(request)
        assert ros.spin_until(future.done, 10)
        refused = future.result().results[0]
    finally:
        ros.close()
        rc, _, err = finish(est, signal.SIGINT)
    assert rc == 0, err
    # read-only by its descriptor, refused by rclpy itself, naming the parameter
    assert not refused.successful
    assert refused.reason == 'Trying to set a read-only parameter: input.slop.'
    assert cap.dims[7:] == [8, 5, 4]
    assert estimate['resets'] == '1'
    assert estimate['pairs_processed'] == '10' and estimate['pairs_since_reset'] == '3'
    # statuses named after the node's fully qualified name (as diagnostic_updater's use_fqn)
    assert [st.name for st in cap.diags[-1].status] == ['/robot1/sioc_estimator: input',
                                                        '/robot1/sioc_estimator: estimate']
    assert cap.diags[-1].status[0].hardware_id == '/robot1/sioc_estimator'


def test_use_sim_time_stamps_diagnostics_with_the_clock(sim1, tmp_path):
    """``use_sim_time``: diagnostics carry /clock time; pairs still flow by their stamps."""
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock

    domain = 114
    model = sim1.linear
    xs, us = simulate_lqr(model, dlqr_gain(model, sim1.demo().q_true), np.ones(3), 6)
    est = spawn(node_cmd('nodes.estimator', SIM1, '-p', 'use_sim_time:=true',
                         '-p', 'diagnostics.period:=0.2', '-p', f'input.period:={PERIOD / 1e9}'),
                domain, tmp_path)
    ros = RosNode('sim_time_check', domain, tmp_path)
    cap = Capture(ros)
    clock = ros.node.create_publisher(Clock, '/clock', 10)
    pub_x = ros.node.create_publisher(JointState, '/state', deep_qos(100))
    pub_u = ros.node.create_publisher(JointState, '/control', deep_qos(100))
    try:
        assert wait_subscribed(ros, ['/state', '/control', '/clock'])
        assert wait_heard(ros, cap.diags)  # the estimator's outputs reach us
        sim_ns = 1234 * 10**9 + 500_000_000
        for _ in range(5):
            clock.publish(Clock(clock=Time(sec=1234, nanosec=500_000_000)))
            ros.spin_for(0.1)
        lockstep(ros, cap, pub_x, pub_u, [(sim_ns + k * PERIOD, xs[k], us[k], True)
                                          for k in range(6)])
        n_diag = len(cap.diags)
        assert ros.spin_until(lambda: len(cap.diags) >= n_diag + 2, 10)
    finally:
        ros.close()
        rc, _, err = finish(est, signal.SIGINT)
    assert rc == 0, err
    assert cap.dims == [8, 5, 4, 3, 2, 1]
    assert stamp_of(cap.diags[-1].header) == sim_ns


# ------------------------------------------------------------- start-up and shutdown
BAD_NODE_ARGS = [
    ('nodes.estimator', ['-p', 'input.slop:=-1.0'], 'input.slop'),
    ('nodes.estimator', ['-p', 'input.mode:=bogus'], 'input.mode'),
    ('nodes.estimator', ['-p', 'input.mdoe:=array'], 'input.mdoe'),
    ('nodes.estimator', ['-p', 'system.A:=[1.0, 2.0]'], 'system.A'),
    ('nodes.estimator', ['-p', 'input.velocity:=true'], 'input.velocity'),
    ('nodes.estimator', ['-p', 'normalization.index:=7'], 'normalization.index'),
    ('nodes.demo_lqr', ['-p', 'demo.rate:=abc'], 'demo.rate'),
    ('nodes.demo_lqr', ['-p', 'demo.q_true:=[1.0, 4.0]'], 'demo.q_true'),
    ('nodes.demo_lqr', ['-p', 'demo.q_true:=[1.0, 4.0, 2.0, -3.0, 1.0]'], 'demo.q_true'),
]


@pytest.fixture(scope='module')
def bad_runs(tmp_path_factory):
    """Every bad start-up of :data:`BAD_NODE_ARGS`, run concurrently (they end at once)."""
    tmp = tmp_path_factory.mktemp('bad')
    procs = [spawn(node_cmd(module, SIM1, *extra), 115, tmp) for module, extra, _ in
             BAD_NODE_ARGS]
    return [finish(proc, timeout=30) for proc in procs]


@pytest.mark.parametrize('case', range(len(BAD_NODE_ARGS)),
                         ids=[f'{m}-{k}' for m, _, k in BAD_NODE_ARGS])
def test_bad_parameter_exits_2_naming_it(case, bad_runs):
    rc, out, err = bad_runs[case]
    key = BAD_NODE_ARGS[case][2]
    assert rc == 2, (out, err)
    assert f'bad parameter {key}' in err or f'bad parameter: {key}' in err, err
    assert 'Traceback' not in err + out


def test_bad_parameter_file_exits_2(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    system: {n: 3, m: 2, A: [1.0], '
                   'B: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]}\n    normalization: {index: 4}\n')
    user_model = tmp_path / 'model.yaml'
    user_model.write_text('/**:\n  ros__parameters:\n    system: {model: "sioc_core.models:nope"}'
                          '\n    normalization: {index: 0}\n')
    cases = [('nodes.estimator', bad, 'system.A'),
             ('nodes.estimator', tmp_path / 'missing.yaml', 'missing.yaml'),
             ('nodes.demo_lqr', user_model, 'system.model')]
    procs = [spawn(node_cmd(module, path), 115, tmp_path) for module, path, _ in cases]
    for proc, (_, _, word) in zip(procs, cases, strict=True):
        rc, out, err = finish(proc, timeout=30)
        assert rc == 2, (out, err)
        assert word in err and 'Traceback' not in err + out


def test_sigint_and_sigterm_end_both_nodes_cleanly(tmp_path):
    """Two pairs of nodes (namespaces /a, /b) running; SIGINT ends /a, SIGTERM ends /b."""
    domain = 116
    ros = RosNode('signal_check', domain, tmp_path)
    caps = {ns: Capture(ros, ns=ns) for ns in ('/a', '/b')}
    procs = {}
    for ns in caps:
        procs[ns] = [spawn(node_cmd('nodes.estimator', SIM1, '-r', f'__ns:={ns}'), domain,
                           tmp_path)]
    try:
        for ns, cap in caps.items():
            assert cap.wait_estimator(ros), f'the estimator in {ns} did not come up'
            procs[ns].append(spawn(node_cmd('nodes.demo_lqr', SIM1, '-r', f'__ns:={ns}',
                                            '-p', 'demo.wait_for_subscribers:=2'),
                                   domain, tmp_path))
        assert ros.spin_until(lambda: all(len(c.weights) >= 2 for c in caps.values()), 30), \
            'no estimates'
    finally:
        ros.close()
        for ns, sig in (('/a', signal.SIGINT), ('/b', signal.SIGTERM)):
            for proc in procs[ns]:
                proc.send_signal(sig)
        results = {ns: [finish(p) for p in plist] for ns, plist in procs.items()}
        stop_all(*[p for plist in procs.values() for p in plist])
    for ns, runs in results.items():
        assert len(runs) == 2, ns
        for rc, out, err in runs:
            assert rc == 0, (ns, err)
            assert 'Traceback' not in out + err
