"""The tools a ROS user already has, against sioc's nodes over DDS (domains 224-229).

- the parameter services as ``ros2 param dump`` / rqt_reconfigure / Foxglove use them:
  every listed name in one ``get_parameters`` request; the estimator declares only its
  own keys; the diagnostics period and the thresholds set at runtime, validated;
- signals as a terminal and ``ros2 launch`` send them: two SIGINTs 3 ms apart, SIGTERM;
- a publisher of the wrong message type, reported by name;
- the stamped ``~/estimate`` (labels, std, covariance, dim, certificate in one message).
"""

from __future__ import annotations

import itertools
import signal
import time

import numpy as np
import pytest
from helpers_nodes import (
    CONFIG,
    RosNode,
    diag_values,
    finish,
    joint_states,
    latched_qos,
    node_cmd,
    spawn,
    stop_all,
    wait_heard,
)

from sioc_core.simulate import dlqr_gain, simulate_lqr
from sioc_ros.nodes.outputs import read_estimate
from sioc_ros.nodes.runtime import ESTIMATOR_KEYS, RUNTIME_KEYS
from sioc_ros.pipeline.params import KEYS, load_problem

pytestmark = pytest.mark.ros

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import (  # noqa: E402
    DescribeParameters,
    GetParameters,
    ListParameters,
    SetParameters,
)
from std_msgs.msg import Float64MultiArray  # noqa: E402

SIM1 = CONFIG / 'sim1.yaml'
DEMO = CONFIG / 'demo.yaml'
T0 = 1_700_000_000 * 10**9
PERIOD = 20_000_000


def call(ros, client, request, timeout=10.0, tries=3):
    """The service's response; a request is sent again when no response came (the first
    call right after discovery can be lost: the server may not yet match the client's
    response reader when wait_for_service already sees the service)."""
    assert client.wait_for_service(timeout_sec=timeout), client.srv_name
    for _ in range(tries):
        future = client.call_async(request)
        if ros.spin_until(future.done, timeout):
            return future.result()
        client.remove_pending_request(future)
    raise AssertionError(f'{client.srv_name}: no response to {tries} requests')


def dump(ros, node):
    """What ``ros2 param dump`` does: list every name, then get them all in ONE request."""
    names = call(ros, ros.node.create_client(ListParameters, f'{node}/list_parameters'),
                 ListParameters.Request(depth=0)).result.names
    values = call(ros, ros.node.create_client(GetParameters, f'{node}/get_parameters'),
                  GetParameters.Request(names=list(names))).values
    return list(names), values


def set_params(ros, node, **values):
    """``ros2 param set`` (one request); returns the results."""
    params = []
    for name, value in values.items():
        pv = (ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
              if isinstance(value, float) else
              ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value))
        params.append(Parameter(name=name.replace('__', '.'), value=pv))
    return call(ros, ros.node.create_client(SetParameters, f'{node}/set_parameters'),
                SetParameters.Request(parameters=params)).results


def test_param_dump_returns_every_parameter_and_only_the_nodes_own(tmp_path):
    """One get_parameters for every listed name answers them all (unset optional keys
    are not declared); the estimator has no ``demo.*`` key although the file gives them;
    the demo publisher has its ``demo.*``."""
    domain = 224
    procs = [spawn(node_cmd('nodes.estimator', DEMO), domain, tmp_path),
             spawn(node_cmd('nodes.demo_lqr', DEMO, '-p', 'demo.rate:=5.0'), domain,
                   tmp_path)]
    ros = RosNode('param_dump', domain, tmp_path)
    given = load_problem(DEMO).params
    try:
        est_names, est_values = dump(ros, '/sioc_estimator')
        demo_names, demo_values = dump(ros, '/demo_lqr')
        described = call(ros, ros.node.create_client(
            DescribeParameters, '/sioc_estimator/describe_parameters'),
            DescribeParameters.Request(names=est_names)).descriptors
    finally:
        ros.close()
        stop_all(*procs)
    assert len(est_values) == len(est_names) and len(demo_values) == len(demo_names)
    assert all(v.type != ParameterType.PARAMETER_NOT_SET for v in est_values + demo_values)
    est = dict(zip(est_names, est_values, strict=True))
    expected = {k for k in ESTIMATOR_KEYS if given[k] is not None}
    assert {k for k in est if k in KEYS} == expected
    assert not any(k.startswith('demo.') for k in est)
    assert list(est['system.A'].double_array_value) == list(given['system.A'])
    assert est['diagnostics.period'].double_value == 1.0
    demo = dict(zip(demo_names, demo_values, strict=True))
    assert demo['demo.rate'].double_value == 5.0
    assert list(demo['demo.q_true'].double_array_value) == list(given['demo.q_true'])
    read_only = {d.name: d.read_only for d in described}
    assert {k for k in expected if not read_only[k]} == expected & set(RUNTIME_KEYS)


def test_runtime_parameters_are_validated_and_applied(tmp_path):
    """diagnostics.period changes the diagnostics rate at once; a bad value is refused
    with a reason naming the key; a read-only key is refused; a threshold restarts the
    estimator (a reset in diagnostics) and the estimation goes on."""
    domain = 225
    proc = spawn(node_cmd('nodes.estimator', SIM1, '-p', 'diagnostics.period:=1.0'),
                 domain, tmp_path)
    ros = RosNode('param_set', domain, tmp_path)
    diags = []
    ros.node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 100)
    try:
        assert wait_heard(ros, diags, 30)
        node = '/sioc_estimator'
        bad = set_params(ros, node, diagnostics__period=-1.0)
        assert not bad[0].successful and 'diagnostics.period' in bad[0].reason, bad
        bad = set_params(ros, node, estimator__gap_min=0.5)
        assert not bad[0].successful and 'estimator.gap_min' in bad[0].reason, bad
        ro = set_params(ros, node, input__slop=0.5)
        assert not ro[0].successful and 'read-only' in ro[0].reason, ro
        ok = set_params(ros, node, diagnostics__period=0.1)
        assert ok[0].successful, ok
        start = len(diags)
        ros.spin_for(2.0)
        fast = len(diags) - start  # 0.1 s period: about 20 in 2 s (1 with the old one)
        ok = set_params(ros, node, estimator__gap_min=1e4)
        assert ok[0].successful, ok
        assert wait_heard(ros, diags, 10)
        values, _ = diag_values(diags[-1], ': estimate')
        got = call(ros, ros.node.create_client(GetParameters, f'{node}/get_parameters'),
                   GetParameters.Request(names=['diagnostics.period',
                                                'estimator.gap_min'])).values
    finally:
        ros.close()
        rc, _, err = finish(proc, signal.SIGINT)
    assert fast >= 10, fast
    assert values['resets'] == '1', values
    assert [v.double_value for v in got] == [0.1, 1e4]
    assert rc == 0, err
    assert 'estimator.gap_min=10000: the estimator starts afresh' in err


# ------------------------------------------------------------------ signals
NODES = {
    'estimator': (node_cmd('nodes.estimator', SIM1), 'stamped input on'),
    'demo_lqr': (node_cmd('nodes.demo_lqr', SIM1), 'LQR demo:'),
    'robot_planner': (node_cmd('nodes.robot_planner', CONFIG / 'ur5.yaml'), 'robot planner:'),
    'lifecycle_estimator': (node_cmd('nodes.lifecycle_estimator', SIM1),
                            'waiting for configure'),
}


@pytest.mark.parametrize('name', sorted(NODES))
def test_two_sigints_3ms_apart_and_sigterm_exit_0(name, tmp_path):
    """As ``ros2 launch`` on Ctrl-C (the terminal's SIGINT and the one launch forwards):
    exit 0, no traceback, no abort, three times each; and SIGTERM."""
    domain = 226
    if name == 'robot_planner':
        pytest.importorskip('crocoddyl')
    args, ready = NODES[name]
    for sigs in [[signal.SIGINT, signal.SIGINT]] * 3 + [[signal.SIGTERM]]:
        proc = spawn(args, domain, tmp_path)
        lines = []
        end = time.monotonic() + 60
        while time.monotonic() < end and proc.poll() is None:
            line = proc.stderr.readline().decode(errors='replace')
            lines.append(line)
            if ready in line:
                break
        assert proc.poll() is None, ''.join(lines)
        time.sleep(0.3)  # spinning (publishing, for the demo)
        for i, sig in enumerate(sigs):
            if i:
                time.sleep(0.003)
            proc.send_signal(sig)
        rc, _, err = finish(proc, timeout=20, fail_on_hang=True)
        assert rc == 0, (sigs, err[-3000:])
        assert 'Traceback' not in err and 'Fatal' not in err, err


# ------------------------------------------------------------------ wrong type
def test_wrong_type_publisher_is_named_in_the_log_and_diagnostics(tmp_path):
    domain = 227
    proc = spawn(node_cmd('nodes.estimator', SIM1, '-p', 'diagnostics.period:=0.2'),
                 domain, tmp_path)
    ros = RosNode('wrong_type', domain, tmp_path)
    diags = []
    ros.node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 100)
    pub = ros.node.create_publisher(Float64MultiArray, '/state', 10)
    try:
        assert wait_heard(ros, diags, 30)

        def reported():
            values, _ = diag_values(diags[-1], ': input')
            # named once discovery has the node's name (a first report may lack it)
            return values is not None and '/wrong_type' in values.get(
                'incompatible_type./state', '')

        assert ros.spin_until(lambda: diags and reported(), 20)
        values, status = diag_values(diags[-1], ': input')
        ros.node.destroy_publisher(pub)

        def cleared():
            values, _ = diag_values(diags[-1], ': input')
            return 'incompatible_type./state' not in values

        assert ros.spin_until(cleared, 20)
    finally:
        ros.close()
        rc, _, err = finish(proc, signal.SIGINT)
    assert status.level == b'\x02'
    assert 'wrong message type on /state' in status.message
    assert values['incompatible_type./state'] == '/wrong_type (std_msgs/msg/Float64MultiArray)'
    assert rc == 0
    assert ('/state: publisher of the wrong type: /wrong_type (std_msgs/msg/Float64MultiArray)'
            '; expected sensor_msgs/msg/JointState') in err


# ------------------------------------------------------------------ ~/estimate
def test_stamped_estimate_carries_everything(tmp_path):
    """One ~/estimate per identification, stamped with the identifying pair's stamp,
    with the labels, the weights (= ~/weights), dim and certified (the exact-data
    estimator: no std or covariance keys)."""
    domain = 228
    problem = load_problem(SIM1)
    model = problem.linear
    q = np.array(problem.params['demo.q_true'])
    K = dlqr_gain(model, q)
    X, U = simulate_lqr(model, K, np.array(problem.params['demo.x0']), 30)
    proc = spawn(node_cmd('nodes.estimator', SIM1, '-p', 'diagnostics.period:=0.2'),
                 domain, tmp_path)
    ros = RosNode('estimate_check', domain, tmp_path)
    got, weights, diags = [], [], []
    qos = latched_qos()
    qos.depth = 100
    ros.node.create_subscription(DiagnosticArray, '/sioc_estimator/estimate', got.append, qos)
    ros.node.create_subscription(Float64MultiArray, '/sioc_estimator/weights',
                                 weights.append, qos)
    ros.node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 100)
    state = ros.node.create_publisher(type(joint_states(0)), '/state', 100)
    control = ros.node.create_publisher(type(joint_states(0)), '/control', 100)
    try:
        assert wait_heard(ros, diags, 30)
        assert ros.spin_until(lambda: state.get_subscription_count() >= 1
                              and control.get_subscription_count() >= 1, 20)
        for k in range(len(U)):
            state.publish(joint_states(T0 + k * PERIOD, x=X[k]))
            control.publish(joint_states(T0 + k * PERIOD, u=U[k]))
            ros.spin_for(0.01)
        ros.spin_until(lambda: len(got) >= 3 and len(weights) >= 3, 20)
    finally:
        ros.close()
        rc, _, err = finish(proc, signal.SIGINT)
    assert rc == 0, err
    assert len(got) >= 3 and len(got) == len(weights), (len(got), len(weights), err)
    first = read_estimate(got[0])
    assert first['labels'] == list(model.labels)
    assert first['dim'] == 1
    # the first identification has no earlier one to agree with (docs/numerics.md, the
    # agreement check): certified from the second on
    assert [read_estimate(m)['certified'] for m in got][1:] == [True] * (len(got) - 1)
    steps = [read_estimate(m)['step'] for m in got]
    assert steps == sorted(steps) and len(set(steps)) == len(steps)
    for msg, w in zip(got, weights, strict=False):
        e = read_estimate(msg)
        assert e['stamp'] == T0 + e['step'] * PERIOD  # the identifying pair's stamp
        assert e['weights'] == list(w.data)
        assert np.linalg.norm(np.array(e['weights']) - q) <= 1e-6 * np.linalg.norm(q)
        assert e['std'] is None and e['covariance'] is None  # exact-data estimator
        assert set(e['stats']) == {'sigma_ratio', 'rel_residual'}  # docs/comparison.md
        assert e['stats']['sigma_ratio'] >= 1e3  # estimator.gap_min: a clear decision


# ------------------------------------------------------------------ clock jumps
def test_looped_bag_with_clock_is_estimated_after_each_loop(tmp_path):
    """``sioc bag play --loop --clock`` and an estimator with ``use_sim_time``: each jump
    back of /clock resets the estimator (logged, ``clock_jumps`` counted), and every
    loop identifies the weights again (no ``stamp_backwards`` pile-up)."""
    from sioc_ros.pipeline import bag

    domain = 229
    problem = load_problem(SIM1)
    q = np.array(problem.params['demo.q_true'])
    X, U = simulate_lqr(problem.linear, dlqr_gain(problem.linear, q),
                        np.array(problem.params['demo.x0']), 25)
    path = bag.write_trajectory(tmp_path / 'loop.mcap', X, U, progress=False)
    est = spawn(node_cmd('nodes.estimator', SIM1, '-p', 'use_sim_time:=true',
                         '-p', 'diagnostics.period:=0.2', '-p', 'node.executor:=single'),
                domain, tmp_path)
    ros = RosNode('loop_check', domain, tmp_path)
    got, diags = [], []
    qos = latched_qos()
    qos.depth = 1000
    ros.node.create_subscription(DiagnosticArray, '/sioc_estimator/estimate', got.append, qos)
    ros.node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 100)
    player = None
    try:
        assert wait_heard(ros, diags, 30)
        player = spawn(['-m', 'sioc_ros.cli', 'bag', 'play', str(path), '--loop', '--clock',
                        '100', '-r', '2', '--wait-for-subscribers', '1'], domain, tmp_path)

        def jumps():
            values, _ = diag_values(diags[-1], ': estimate')
            return int(values['clock_jumps'])

        assert ros.spin_until(lambda: jumps() >= 3, 60)
        ros.spin_for(0.6)  # the last loop's identifications
        values, _ = diag_values(diags[-1], ': estimate')
        inputs, _ = diag_values(diags[-1], ': input')
    finally:
        ros.close()
        rc_play = finish(player, signal.SIGINT)[0] if player is not None else None
        rc, _, err = finish(est, signal.SIGINT)
    assert rc == 0 and rc_play == 0, err
    assert 'the ROS clock jumped back' in err
    stamps = [read_estimate(m)['stamp'] for m in got]
    loops = 1 + sum(b < a for a, b in itertools.pairwise(stamps))
    assert loops >= int(values['clock_jumps']) >= 3, err[-3000:]  # again after each jump
    for m in got:
        w = np.array(read_estimate(m)['weights'])
        assert np.linalg.norm(w - q) <= 1e-6 * np.linalg.norm(q)
    # a few samples may arrive before the /clock that jumped: not one per loop's pair
    assert int(inputs['rejected.stamp_backwards']) <= 4 * int(values['clock_jumps'])


# ------------------------------------------------------------------ lifecycle
def test_lifecycle_estimator_through_its_transitions(tmp_path):
    """Over the lifecycle services: unconfigured (no estimator topics) → configure
    (parameters read; still no topics) → activate (subscribes, estimates) → deactivate
    (topics gone) → cleanup → configure → activate (estimates again) → shutdown (exit 0).
    A bad parameter makes configure fail, naming it."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState

    domain = 230
    problem = load_problem(SIM1)
    q = np.array(problem.params['demo.q_true'])
    X, U = simulate_lqr(problem.linear, dlqr_gain(problem.linear, q),
                        np.array(problem.params['demo.x0']), 10)
    proc = spawn(node_cmd('nodes.lifecycle_estimator', SIM1, '-p', 'diagnostics.period:=0.2'),
                 domain, tmp_path)
    ros = RosNode('lifecycle_check', domain, tmp_path)
    got = []
    qos = latched_qos()
    qos.depth = 100
    est_sub = ros.node.create_subscription(DiagnosticArray, '/sioc_estimator/estimate',
                                           got.append, qos)
    state = ros.node.create_publisher(type(joint_states(0)), '/state', 100)
    control = ros.node.create_publisher(type(joint_states(0)), '/control', 100)
    change = ros.node.create_client(ChangeState, '/sioc_estimator/change_state')
    get = ros.node.create_client(GetState, '/sioc_estimator/get_state')

    def transition(tid):
        return call(ros, change, ChangeState.Request(transition=Transition(id=tid))).success

    def label():
        return call(ros, get, GetState.Request()).current_state.label

    def feed(t0):
        assert ros.spin_until(lambda: state.get_subscription_count() >= 1
                              and control.get_subscription_count() >= 1, 20)
        ros.spin_for(0.5)
        count = len(got)
        for k in range(len(U)):
            state.publish(joint_states(t0 + k * PERIOD, x=X[k]))
            control.publish(joint_states(t0 + k * PERIOD, u=U[k]))
            ros.spin_for(0.01)
        return ros.spin_until(lambda: len(got) > count, 20)

    try:
        assert label() == 'unconfigured'
        assert est_sub.get_publisher_count() == 0
        assert transition(Transition.TRANSITION_CONFIGURE) and label() == 'inactive'
        ros.spin_for(0.5)
        assert est_sub.get_publisher_count() == 0 and state.get_subscription_count() == 0
        assert transition(Transition.TRANSITION_ACTIVATE) and label() == 'active'
        assert feed(T0)
        assert transition(Transition.TRANSITION_DEACTIVATE) and label() == 'inactive'
        assert ros.spin_until(lambda: state.get_subscription_count() == 0
                              and est_sub.get_publisher_count() == 0, 20)
        assert transition(Transition.TRANSITION_CLEANUP) and label() == 'unconfigured'
        assert transition(Transition.TRANSITION_CONFIGURE) and label() == 'inactive'
        assert transition(Transition.TRANSITION_ACTIVATE) and label() == 'active'
        assert feed(T0 + 10**9)
        assert transition(Transition.TRANSITION_ACTIVE_SHUTDOWN)
        assert ros.spin_until(lambda: proc.poll() is not None, 20)
    finally:
        ros.close()
        rc, _, err = finish(proc, signal.SIGINT)
    assert rc == 0 and 'Traceback' not in err, err
    for msg in got:
        w = np.array(read_estimate(msg)['weights'])
        assert np.linalg.norm(w - q) <= 1e-6 * np.linalg.norm(q)
    # a bad parameter: configure fails (the node stays unconfigured), naming it
    bad = spawn(node_cmd('nodes.lifecycle_estimator', SIM1, '-p', 'input.buffer:=0'), domain,
                tmp_path)
    ros = RosNode('lifecycle_bad', domain, tmp_path)
    change = ros.node.create_client(ChangeState, '/sioc_estimator/change_state')
    get = ros.node.create_client(GetState, '/sioc_estimator/get_state')
    try:
        assert not transition(Transition.TRANSITION_CONFIGURE)
        assert label() == 'unconfigured'
    finally:
        ros.close()
        rc, _, err = finish(bad, signal.SIGINT)
    assert rc == 0 and 'configure failed: bad parameter input.buffer' in err, err


# ------------------------------------------------------------------ /robot_description
def test_urdf_from_robot_description(tmp_path):
    """``system.urdf_topic: /robot_description``: the estimator waits for the latched
    URDF (published after it started, transient-local as robot_state_publisher does)
    and builds the model from it: the UR5's n = 12, m = 6, its joints on joint_states."""
    import yaml

    pytest.importorskip('pinocchio')
    from std_msgs.msg import String

    from sioc_core.robots import example_urdf
    from sioc_core.schema import load_params

    params = {k: v for k, v in load_params(CONFIG / 'ur5.yaml').items()
              if k != 'system.urdf' and not k.startswith('demo.')}
    params['system.urdf_topic'] = '/robot_description'
    nested: dict = {}
    for key, value in params.items():
        *head, last = key.split('.')
        d = nested
        for part in head:
            d = d.setdefault(part, {})
        d[last] = value
    config = tmp_path / 'ur5_topic.yaml'
    config.write_text(yaml.safe_dump({'/**': {'ros__parameters': nested}}))
    domain = 229
    proc = spawn(node_cmd('nodes.estimator', config), domain, tmp_path)
    ros = RosNode('robot_description', domain, tmp_path)
    try:
        assert ros.spin_until(lambda: ros.node.count_subscribers('/robot_description') >= 1,
                              60)
        ros.spin_for(1.0)  # it waits
        assert proc.poll() is None
        pub = ros.node.create_publisher(String, '/robot_description', latched_qos())
        pub.publish(String(data=example_urdf('ur5').read_text()))
        ok = ros.spin_until(lambda: ros.node.count_subscribers('/joint_states') >= 1
                            or proc.poll() is not None, 60)
        assert ok and proc.poll() is None, finish(proc)[2]
        names, values = dump(ros, '/sioc_estimator')
    finally:
        ros.close()
        rc, _, err = finish(proc, signal.SIGINT)
    assert rc == 0, err
    assert 'waiting for the URDF on /robot_description' in err
    assert 'joint_states input on /joint_states' in err and 'n=12, m=6' in err, err
    got = dict(zip(names, values, strict=True))
    assert got['system.urdf_topic'].string_value == '/robot_description'
    assert 'system.urdf' not in got


# ------------------------------------------------------------------ small things
def bash_block(doc, first):
    """The ```bash block of ``doc`` (relative to the repo) holding a line starting ``first``."""
    from helpers_nodes import ROOT

    text = (ROOT / doc).read_text()
    for block in text.split('```bash\n')[1:]:
        body = block.split('```', 1)[0]
        if any(line.startswith(first) for line in body.splitlines()):
            return body
    pytest.fail(f'{doc}: no bash block with a line {first!r}')
    return ''


def test_colcon_block_run_twice_leaves_no_symlink_in_the_repo(tmp_path):
    """docs/nodes.md's workspace link, run twice from the repo root: one link, in ws/src
    (``ln -s`` alone put a second one into the linked directory: the repo root)."""
    import subprocess

    line = next(x for x in bash_block('docs/nodes.md', 'mkdir -p ws/src').splitlines()
                if x.startswith('mkdir -p ws/src'))
    link = line.split(' && cd ws')[0]
    repo = tmp_path / 'repo'
    repo.mkdir()
    for _ in range(2):
        subprocess.run(['bash', '-c', link], cwd=repo, check=True)
    assert [p.name for p in repo.iterdir() if p.is_symlink()] == []
    assert (repo / 'ws' / 'src' / 'sioc_ros').resolve() == repo.resolve()


def test_readme_bag_block_then_bags_md_block_write_different_files():
    """The README's bag block and docs/bags.md's first block run one after the other in
    one directory: no file is written by both (``run.mcap exists already``)."""
    import re

    def written(body):
        return set(re.findall(r'(?:--out|-o|record)\s+(\S+\.mcap)', body))

    readme = written(bash_block('README.md', 'sioc bag info run.mcap'))
    bags = written(bash_block('docs/bags.md', 'sioc bag info rec.mcap'))
    assert readme and bags
    assert not readme & bags, (readme, bags)


def test_docs_say_what_in_netns_isolates_and_how_to_reach_a_robot():
    from helpers_nodes import ROOT

    text = (ROOT / 'docs' / 'nodes.md').read_text()
    section = text.split('## Against a real robot (no `in_netns`)', 1)[1].split('\n## ', 1)[0]
    assert 'private network namespace' in section and 'never reaches' in section
    assert 'ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET' in section and 'ROS_DOMAIN_ID' in section


def test_estimate_message_round_trip_with_std_and_covariance():
    """The noisy estimator's record: std and covariance survive ~/estimate exactly
    (17 significant digits), with the pair's stamp, dim and certified flag."""
    from sioc_ros.nodes.outputs import estimate_message

    problem = load_problem(SIM1)
    labels = list(problem.model.labels)
    rng = np.random.default_rng(3)
    cov = rng.normal(size=(5, 5))
    cov = cov @ cov.T
    rec = problem.estimator().batch(*simulate_lqr(
        problem.linear, dlqr_gain(problem.linear, np.array(problem.params['demo.q_true'])),
        np.array(problem.params['demo.x0']), 8))[-1]
    rec = rec._replace(std=np.sqrt(np.diag(cov)), covariance=cov)
    got = read_estimate(estimate_message(rec, T0 + 7, labels, '/ns/sioc_estimator', 8))
    assert got['stamp'] == T0 + 7 and got['step'] == rec.step
    assert got['labels'] == labels and got['certified'] == bool(rec.certified)
    assert got['dim'] == (8 if rec.dim is None else rec.dim)
    assert got['weights'] == [float(w) for w in rec.weights]
    assert got['std'] == [float(v) for v in np.sqrt(np.diag(cov))]
    assert np.array_equal(np.array(got['covariance']), cov)
    assert rec.stats and got['stats'] == dict(rec.stats)  # %.17g: every bit back
