"""What a ROS user sees of the nodes over real DDS (domains 190-195).

- every problem-file key is a declared, described, read-only parameter of both nodes,
  as ``ros2 param list`` / ``describe`` / ``get`` read them (the parameter services);
- ``input.mode: joint_states``: one JointState topic with shuffled names and extra
  joints, from a best-effort publisher, gives the core's dimensions and weights; a
  message missing a joint is counted;
- a publisher whose QoS cannot match is an ERROR in /diagnostics naming the policy;
- the demo publisher drives the estimator in joint_states mode.
"""

from __future__ import annotations

import math
import signal

import numpy as np
import pytest
from helpers_nodes import (
    CONFIG,
    RosNode,
    deep_qos,
    diag_values,
    finish,
    latched_qos,
    node_cmd,
    rel_err,
    spawn,
    stop_all,
    wait_heard,
)

from sioc_core.simulate import dlqr_gain, simulate_lqr
from sioc_ros.nodes.runtime import RUNTIME_KEYS
from sioc_ros.pipeline.params import KEYS, load_problem

pytestmark = pytest.mark.ros

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rcl_interfaces.msg import ParameterType  # noqa: E402
from rcl_interfaces.srv import (  # noqa: E402
    DescribeParameters,
    GetParameters,
    ListParameters,
)
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, UInt32  # noqa: E402

SIM1 = CONFIG / 'sim1.yaml'
T0 = 1_700_000_000 * 10**9
PERIOD = 20_000_000
STATE_JOINTS = ['shoulder', 'elbow', 'wrist']
CONTROL_JOINTS = ['elbow_motor', 'shoulder_motor']
JOINT_ARGS = ['-p', 'input.mode:=joint_states',
              '-p', f"input.state_joints:=[{', '.join(STATE_JOINTS)}]",
              '-p', f"input.control_joints:=[{', '.join(CONTROL_JOINTS)}]"]
TYPES = {'int': ParameterType.PARAMETER_INTEGER, 'float': ParameterType.PARAMETER_DOUBLE,
         'str': ParameterType.PARAMETER_STRING, 'choice': ParameterType.PARAMETER_STRING,
         'bool': ParameterType.PARAMETER_BOOL,
         'floats': ParameterType.PARAMETER_DOUBLE_ARRAY,
         'vector': ParameterType.PARAMETER_DOUBLE_ARRAY,
         'strs': ParameterType.PARAMETER_STRING_ARRAY}


def call(ros, client, request, timeout=10.0):
    assert client.wait_for_service(timeout_sec=timeout), client.srv_name
    future = client.call_async(request)
    assert ros.spin_until(future.done, timeout), client.srv_name
    return future.result()


def best_effort(depth=100):
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.BEST_EFFORT)


# ------------------------------------------------------------------ parameters
def test_every_key_is_a_described_read_only_parameter_of_both_nodes(tmp_path):
    """``ros2 param list/describe/get`` on both nodes: every key with a value (given or
    default), typed and described; unset optional keys are not declared (one get for
    every listed name answers them all); the estimator has no ``demo.*``; the runtime
    keys of the estimator are writable, every other key read-only."""
    domain = 190
    procs = [spawn(node_cmd('nodes.estimator', SIM1, '-p', 'input.slop:=1'), domain,
                   tmp_path),
             spawn(node_cmd('nodes.demo_lqr', SIM1, '-p', 'demo.rate:=5.0'), domain,
                   tmp_path)]
    ros = RosNode('param_client', domain, tmp_path)
    sim1 = load_problem(SIM1).params
    own = {'/sioc_estimator': {k for k in KEYS if not k.startswith('demo.')},
           '/demo_lqr': set(KEYS)}
    given = {'/sioc_estimator': {'input.slop'}, '/demo_lqr': {'demo.rate'}}
    found = {}
    try:
        for node in ('/sioc_estimator', '/demo_lqr'):
            listed = call(ros, ros.node.create_client(ListParameters,
                                                      f'{node}/list_parameters'),
                          ListParameters.Request(depth=0)).result.names
            names = sorted(k for k in KEYS if k in listed)
            described = call(ros, ros.node.create_client(
                DescribeParameters, f'{node}/describe_parameters'),
                DescribeParameters.Request(names=names)).descriptors
            getter = ros.node.create_client(GetParameters, f'{node}/get_parameters')
            values = dict(zip(names, call(ros, getter, GetParameters.Request(
                names=names)).values, strict=True))
            found[node] = (set(listed), dict(zip(names, described, strict=True)), values)
    finally:
        ros.close()
        stop_all(*procs)
    for node, (listed, described, values) in found.items():
        expected = {k for k in own[node] if sim1[k] is not None or k in given[node]}
        assert {k for k in listed if k in KEYS} == expected, (node, expected ^ listed)
        for name in expected:
            key = KEYS[name]
            desc = described[name]
            assert desc.name == name and desc.description == key.doc, (node, name)
            assert desc.read_only == (node == '/demo_lqr' or name not in RUNTIME_KEYS)
            assert desc.type == TYPES[key.kind], (node, name, desc.type)
            if key.kind == 'float' and key.low is not None:
                assert desc.floating_point_range[0].from_value == key.low, (node, name)
                high = math.inf if key.high is None else key.high
                assert desc.floating_point_range[0].to_value == high, (node, name)
            elif key.kind == 'int' and key.low is not None:
                assert desc.integer_range[0].from_value == key.low, (node, name)
            else:
                assert not desc.floating_point_range and not desc.integer_range, name
            if key.choices:
                assert 'one of: ' + ', '.join(key.choices) in desc.additional_constraints
            assert values[name].type == TYPES[key.kind], (node, name, values[name].type)
    _, _, est = found['/sioc_estimator']
    assert est['input.slop'].double_value == 1.0  # given as an integer: stored as a double
    assert list(est['system.A'].double_array_value) == list(sim1['system.A'])
    assert est['input.mode'].string_value == 'stamped'  # a default, now visible
    assert est['diagnostics.period'].double_value == 1.0
    _, _, demo = found['/demo_lqr']
    assert demo['demo.rate'].double_value == 5.0


# ------------------------------------------------------------------ joint_states
def shuffled_joint_state(stamp, x, u, rng, drop=None):
    """All joints once in a random order, with extra joints (NaN effort)."""
    names = [*STATE_JOINTS, *CONTROL_JOINTS, 'gripper', 'camera_pan']
    if drop is not None:
        names.remove(drop)
    names = [names[i] for i in rng.permutation(len(names))]
    pos = dict(zip(STATE_JOINTS, x, strict=True))
    eff = dict(zip(CONTROL_JOINTS, u, strict=True))
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp // 10**9, stamp % 10**9
    msg.name = names
    msg.position = [float(pos.get(j, rng.normal())) for j in names]
    msg.velocity = [0.0] * len(names)
    msg.effort = [float(eff.get(j, math.nan)) for j in names]
    return msg


def test_joint_states_from_a_best_effort_publisher(tmp_path):
    """Shuffled names, extra joints, best effort: the core's dims and weights."""
    domain = 191
    sim1 = load_problem(SIM1)
    model = sim1.linear
    xs, us = simulate_lqr(model, dlqr_gain(model, sim1.demo().q_true),
                          np.array([0.8, -1.2, 1.5]), 30)
    rng = np.random.default_rng(7)
    # lock step: the period given, so each pair is decided at once (a learned period holds
    # a stream's first pairs until it is confirmed)
    est = spawn(node_cmd('nodes.estimator', SIM1, *JOINT_ARGS, '-r', '__ns:=/r2',
                         '-p', 'diagnostics.period:=0.2', '-p', f'input.period:={PERIOD / 1e9}'),
                domain, tmp_path)
    ros = RosNode('robot', domain, tmp_path)
    dims, weights, diags = [], [], []
    dim_sub = ros.node.create_subscription(UInt32, '/r2/sioc_estimator/intersection_dim',
                                           lambda m: dims.append(m.data), deep_qos())
    ros.node.create_subscription(Float64MultiArray, '/r2/sioc_estimator/weights',
                                 weights.append, latched_qos())
    ros.node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 100)
    pub = ros.node.create_publisher(JointState, '/r2/joint_states', best_effort())
    try:
        assert ros.spin_until(lambda: pub.get_subscription_count() >= 1
                              and dim_sub.get_publisher_count() >= 1, 20)
        assert wait_heard(ros, diags)  # the estimator's outputs reach us
        for k in range(30):
            want = len(dims) + 1
            pub.publish(shuffled_joint_state(T0 + k * PERIOD, xs[k], us[k], rng))
            assert ros.spin_until(lambda want=want: len(dims) >= want, 10), k
            if k == 10:  # a message without the wrist joint: dropped and counted
                pub.publish(shuffled_joint_state(T0 + k * PERIOD + PERIOD // 2, xs[k],
                                                 us[k], rng, drop='wrist'))
                ros.spin_for(0.1)
        ros.spin_until(lambda: len(weights) >= 1, 5)
        n_diag = len(diags)
        assert ros.spin_until(lambda: len(diags) >= n_diag + 2, 10)
        inputs, status = diag_values(diags[-1], '/r2/sioc_estimator: input')
    finally:
        ros.close()
        rc, _, err = finish(est, signal.SIGINT)
    assert rc == 0 and 'Traceback' not in err, err
    records = sim1.estimator().batch(xs, us)
    assert dims == [8 if r.dim is None else r.dim for r in records]
    assert weights, 'no estimate'
    want = [r.weights for r in records if r.identified][-1]
    np.testing.assert_allclose(weights[-1].data, want, rtol=1e-12, atol=0.0)
    assert rel_err(weights[-1].data, sim1.demo().q_true) <= 1e-6
    assert status is not None, [s.name for s in diags[-1].status]
    assert inputs['mode'] == 'joint_states'
    assert inputs['joint_states_messages'] == '31'
    assert inputs['rejected.missing_joint'] == '1'
    assert inputs['pairs_processed'] == '30'


def test_incompatible_publisher_is_an_error_naming_the_policy(tmp_path):
    """``input.reliability: reliable`` and a best-effort publisher: no data, ERROR."""
    domain = 192
    est = spawn(node_cmd('nodes.estimator', SIM1, '-p', 'input.reliability:=reliable',
                         '-p', 'diagnostics.period:=0.2'), domain, tmp_path)
    ros = RosNode('bad_qos', domain, tmp_path)
    diags = []
    ros.node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 100)
    try:
        assert ros.spin_until(lambda: ros.node.count_subscribers('/state') >= 1, 20)
        pub = ros.node.create_publisher(JointState, '/state', best_effort())

        def error():
            values, status = diag_values(diags[-1], ': input') if diags else (None, None)
            return status is not None and status.level == b'\x02' and values

        assert ros.spin_until(error, 15), [d.status[0].message for d in diags[-3:]]
        values, status = diag_values(diags[-1], ': input')
        # the publisher goes: the error clears at the next reports
        ros.node.destroy_publisher(pub)
        assert ros.spin_until(lambda: diag_values(diags[-1], ': input')[1].level
                              != b'\x02', 15)
    finally:
        ros.close()
        rc, _, err = finish(est, signal.SIGINT)
    assert rc == 0, err
    assert status.name == '/sioc_estimator: input'
    assert 'RELIABILITY' in status.message and '/state' in status.message
    assert values['incompatible_qos./state'] == 'RELIABILITY'
    assert 'incompatible RELIABILITY' in err  # also logged, as an error


def test_demo_publisher_drives_the_estimator_in_joint_states_mode(tmp_path):
    domain = 193
    steps = 60
    sim1 = load_problem(SIM1)
    est = spawn(node_cmd('nodes.estimator', SIM1, *JOINT_ARGS), domain, tmp_path)
    ros = RosNode('demo_check', domain, tmp_path)
    dims, weights, seen = [], [], []
    dim_sub = ros.node.create_subscription(UInt32, '/sioc_estimator/intersection_dim',
                                           lambda m: dims.append(m.data), deep_qos())
    ros.node.create_subscription(Float64MultiArray, '/sioc_estimator/weights',
                                 weights.append, latched_qos())
    ros.node.create_subscription(JointState, '/joint_states', seen.append, deep_qos())
    demo = None
    try:
        assert ros.spin_until(lambda: dim_sub.get_publisher_count() >= 1, 20)
        ros.spin_for(0.3)
        demo = spawn(node_cmd('nodes.demo_lqr', SIM1, *JOINT_ARGS,
                              '-p', f'demo.max_steps:={steps}', '-p', 'demo.rate:=100.0',
                              '-p', 'demo.wait_for_subscribers:=2'), domain, tmp_path)
        assert ros.spin_until(lambda: demo.poll() is not None, 40), 'demo did not finish'
        assert ros.spin_until(lambda: len(dims) >= steps, 10), dims
    finally:
        ros.close()
        results = [finish(p, signal.SIGINT) for p in (demo, est) if p is not None]
    for rc, _, err in results:
        assert rc == 0 and 'Traceback' not in err, err
    assert len(dims) == steps == len(seen)
    assert sorted(seen[0].name) == sorted(STATE_JOINTS + CONTROL_JOINTS)
    assert len(weights) >= 5
    assert max(rel_err(w.data, sim1.demo().q_true) for w in weights) <= 1e-6
