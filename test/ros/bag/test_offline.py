"""Offline rosbag2 support (no DDS): writing, reading, estimation, errors.

Bags come from three writers: the project's (``write_trajectory``, ``sioc simulate``),
plain ``rosbags`` ``Writer`` calls made here, and directory bags laid out the way
``ros2 bag record`` (rosbag2 C++) lays them out: ``NAME_0.mcap``, ``NAME_1.mcap`` … and
its own ``metadata.yaml`` (split files, extra topics, version-8 QoS strings).
"""

from __future__ import annotations

import io
import itertools
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from sioc_core.data import write_csv
from sioc_core.paper import config_path
from sioc_core.problem import load_problem
from sioc_core.simulate import dlqr_gain, simulate_lqr
from sioc_ros.cli import main as cli
from sioc_ros.pipeline import bag
from sioc_ros.pipeline.live import LiveEstimator

TS = get_typestore(Stores.ROS2_JAZZY)
JS = 'sensor_msgs/msg/JointState'
SIM1 = config_path('sim1')
T0 = 1_750_000_000_123_456_789  # an arbitrary epoch stamp (ns)


# ----------------------------------------------------------------------------- helpers
@pytest.fixture(scope='module')
def problem():
    return load_problem(SIM1)


def trajectory(problem, x0=(1.0, 1.0, 1.0), steps=50):
    demo = problem.demo()
    gain = dlqr_gain(problem.linear, demo.q_true)
    return simulate_lqr(problem.linear, gain, np.asarray(x0, float), steps, problem.box, 0.0,
                        np.random.default_rng(0))


def max_rel_error(records, q_true):
    errs = [np.linalg.norm(r.weights - q_true) / np.linalg.norm(q_true)
            for r in records if r.identified]
    assert errs, 'nothing identified'
    return max(errs)


def dicts(records):
    return [r.to_dict() for r in records]


def joint_state(stamp, names, position=(), effort=()):
    t = TS.types['builtin_interfaces/msg/Time'](sec=stamp // 10**9, nanosec=stamp % 10**9)
    return TS.types[JS](
        header=TS.types['std_msgs/msg/Header'](stamp=t, frame_id='base'), name=list(names),
        position=np.asarray(position, float), velocity=np.zeros(0),
        effort=np.asarray(effort, float))


def independent_bag(path, xs, us, storage, state_topic='/robot/joint_states',
                    control_topic='/robot/effort', period_ns=20_000_000):
    """A bag made with plain rosbags calls: JointState state (position) and control
    (effort), stamped, received with jitter, control often arriving before its state."""
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    rng = np.random.default_rng(7)
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        cs = writer.add_connection(state_topic, JS, typestore=TS)
        cc = writer.add_connection(control_topic, JS, typestore=TS)
        out = []
        for k, (x, u) in enumerate(zip(xs, us, strict=True)):
            stamp = T0 + k * period_ns
            names = [f'joint{i}' for i in range(len(x))]
            out.append((stamp + int(rng.integers(200_000, 900_000)), cs,
                        joint_state(stamp, names, position=x)))
            out.append((stamp + int(rng.integers(100_000, 900_000)), cc,
                        joint_state(stamp, [f'motor{i}' for i in range(len(u))], effort=u)))
        for recv, conn, msg in sorted(out, key=lambda t: t[0]):
            writer.write(conn, recv, TS.serialize_cdr(msg, JS))


def qos_v8_string():
    """QoS as ``ros2 bag record`` stored it up to version 8 (a YAML string of ints)."""
    return ('- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n  deadline:\n'
            '    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n'
            '    nsec: 854775807\n  liveliness: 1\n  liveliness_lease_duration:\n'
            '    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false')


def rosbag2_style_dir(root: Path, xs, us, storage: str, version: int, parts=2):
    """A directory bag as rosbag2 C++ writes it: split in ``parts`` files named
    ``NAME_i.EXT``, extra topics (/rosout, /parameter_events) and rosbag2's metadata."""
    name = root.name
    root.mkdir()
    ext = 'mcap' if storage == 'mcap' else 'db3'
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    chunks = np.array_split(np.arange(len(xs)), parts)
    files, counts = [], {'/state': 0, '/control': 0}
    for i, idx in enumerate(chunks):
        tmp = root.parent / f'{name}-part{i}'
        with Writer(tmp, version=9, storage_plugin=plugin) as writer:
            cs = writer.add_connection('/state', JS, typestore=TS)
            cc = writer.add_connection('/control', JS, typestore=TS)
            writer.add_connection('/rosout', 'rcl_interfaces/msg/Log', typestore=TS)
            writer.add_connection('/parameter_events', 'rcl_interfaces/msg/ParameterEvent',
                                  typestore=TS)
            for k in idx:
                stamp = T0 + int(k) * 100_000_000
                writer.write(cs, stamp + 50_000, TS.serialize_cdr(
                    joint_state(stamp, ['a', 'b', 'c'], position=xs[k]), JS))
                writer.write(cc, stamp + 70_000, TS.serialize_cdr(
                    joint_state(stamp, ['a', 'b'], effort=us[k]), JS))
                counts['/state'] += 1
                counts['/control'] += 1
        dst = root / f'{name}_{i}.{ext}'
        (tmp / f'{tmp.name}.{ext}').rename(dst)
        files.append({'path': dst.name,
                      'starting_time': {'nanoseconds_since_epoch': T0 + int(idx[0]) * 10**8},
                      'duration': {'nanoseconds': (int(idx[-1]) - int(idx[0])) * 10**8},
                      'message_count': 2 * len(idx)})
    if version >= 9:
        qos = [{'history': 'unknown', 'depth': 0, 'reliability': 'reliable',
                'durability': 'volatile', 'deadline': {'sec': 9223372036, 'nsec': 854775807},
                'lifespan': {'sec': 9223372036, 'nsec': 854775807}, 'liveliness': 'automatic',
                'liveliness_lease_duration': {'sec': 9223372036, 'nsec': 854775807},
                'avoid_ros_namespace_conventions': False}]
    else:
        qos = qos_v8_string()
    topics = []
    for topic, typ, count in [('/state', JS, counts['/state']),
                              ('/control', JS, counts['/control']),
                              ('/rosout', 'rcl_interfaces/msg/Log', 0),
                              ('/parameter_events', 'rcl_interfaces/msg/ParameterEvent', 0)]:
        topics.append({'topic_metadata': {
            'name': topic, 'type': typ, 'serialization_format': 'cdr',
            'offered_qos_profiles': qos, 'type_description_hash': TS.hash_rihs01(typ)},
            'message_count': count})
    meta = {'rosbag2_bagfile_information': {
        'version': version, 'storage_identifier': storage,
        'duration': {'nanoseconds': (len(xs) - 1) * 10**8},
        'starting_time': {'nanoseconds_since_epoch': T0},
        'message_count': 2 * len(xs), 'topics_with_message_count': topics,
        'compression_format': '', 'compression_mode': '',
        'relative_file_paths': [f['path'] for f in files], 'files': files,
        'custom_data': None, 'ros_distro': 'jazzy'}}
    (root / 'metadata.yaml').write_text(yaml.safe_dump(meta, sort_keys=False))
    return root


def run_cli(argv, capsys):
    rc = cli.main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def assert_clean_error(rc, out, err, *needles):
    assert rc == 2
    assert out == ''
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith('sioc: error: ')
    assert 'Traceback' not in err
    for needle in needles:
        assert needle in lines[0], lines[0]


# ----------------------------------------------------------------------------- writing
@pytest.mark.parametrize('name', ['run.mcap', 'run.db3', 'dir_mcap', 'dir_sqlite3'])
def test_project_bag_estimates_like_csv(tmp_path, problem, name):
    xs, us = trajectory(problem, x0=(-0.5, 2.0, 0.3))
    storage = 'sqlite3' if name == 'dir_sqlite3' else None
    path = bag.write_trajectory(tmp_path / name, xs, us, storage=storage)
    records = bag.estimate_bag(problem, problem.estimator(), path)
    assert max_rel_error(records, problem.demo().q_true) <= 1e-6
    # the same records as the CSV path on the same pairs
    assert dicts(records) == dicts(problem.estimator().batch(xs, us))
    # a single file, or a directory with metadata.yaml and one storage file
    if path.suffix:
        assert path.is_file()
        assert not list(tmp_path.glob('.*'))  # no temporary left behind
    else:
        assert sorted(p.name for p in path.iterdir())[-1] == 'metadata.yaml'


def test_metadata_is_what_jazzy_rosbag2_reads(tmp_path, problem):
    xs, us = trajectory(problem)
    path = bag.write_trajectory(tmp_path / 'run', xs, us)
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['message_count'] == 100
    assert info['relative_file_paths'] == ['run.mcap']
    assert info['starting_time']['nanoseconds_since_epoch'] == bag.DEFAULT_START_NS
    assert info['duration']['nanoseconds'] == 49 * 100_000_000
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert set(topics) == {'/state', '/control'}
    for entry in topics.values():
        meta = entry['topic_metadata']
        assert entry['message_count'] == 50
        assert meta['type'] == JS
        assert meta['serialization_format'] == 'cdr'
        assert meta['type_description_hash'] == TS.hash_rihs01(JS)
        (qos,) = meta['offered_qos_profiles']  # version 9: a list of maps, string enums
        assert qos['history'] == 'keep_last' and qos['depth'] == 10
        assert qos['reliability'] == 'reliable' and qos['durability'] == 'volatile'
        assert qos['liveliness'] == 'automatic'
        assert qos['deadline'] == {'sec': 9223372036, 'nsec': 854775807}
    # the storage file carries the definitions ros2 bag play needs
    with Reader(path / 'run.mcap') as reader:
        for conn in reader.connections:
            assert conn.msgtype == JS
            assert 'float64[] position' in conn.msgdef.data
            assert conn.ext.offered_qos_profiles[0].depth == 10
        (first, stamp, raw), = list(reader.messages())[:1]
        msg = TS.deserialize_cdr(raw, JS)
        assert stamp == bag.DEFAULT_START_NS == msg.header.stamp.sec * 10**9
        assert list(msg.name) == ['x1', 'x2', 'x3']
        np.testing.assert_array_equal(msg.position, xs[0])
        assert first.topic == '/state'


def test_rclpy_reads_the_bytes_written(tmp_path, problem):
    """What is stored is plain CDR that rclpy deserialises (play publishes it as is)."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    xs, us = trajectory(problem, steps=3)
    path = bag.write_trajectory(tmp_path / 'run.mcap', xs, us,
                                layout=bag.BagLayout(period=0.02, start_ns=T0))
    with Reader(path) as reader:
        msgs = [(c.topic, t, deserialize_message(bytes(raw), JointState))
                for c, t, raw in reader.messages()]
    assert [m[0] for m in msgs] == ['/state', '/control'] * 3
    _, t, ctrl = msgs[3]
    assert t == T0 + 20_000_000 == ctrl.header.stamp.sec * 10**9 + ctrl.header.stamp.nanosec
    np.testing.assert_array_equal(ctrl.effort, us[1])
    assert list(ctrl.name) == ['u1', 'u2'] and list(ctrl.position) == []


def test_writer_refuses_to_overwrite_and_bad_storage(tmp_path, problem):
    xs, us = trajectory(problem, steps=2)
    path = bag.write_trajectory(tmp_path / 'a.mcap', xs, us)
    with pytest.raises(bag.BagError, match='exists already'):
        bag.write_trajectory(path, xs, us)
    with pytest.raises(bag.BagError, match='sqlite3'):
        bag.write_trajectory(tmp_path / 'b.mcap', xs, us, storage='sqlite3')
    with pytest.raises(bag.BagError, match='period'):
        bag.write_trajectory(tmp_path / 'c.mcap', xs, us, layout=bag.BagLayout(period=0.0))


# ----------------------------------------------------------------------------- reading
@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
@pytest.mark.parametrize('x0', [(1.0, 1.0, 1.0), (0.2, -1.5, 3.0)])
def test_independent_rosbags_bag(tmp_path, problem, storage, x0):
    xs, us = trajectory(problem, x0=x0)
    path = tmp_path / f'indep_{storage}'
    independent_bag(path, xs, us, storage)
    records = bag.estimate_bag(problem, problem.estimator(), path,
                               state_topic='/robot/joint_states', control_topic='robot/effort')
    assert len(records) == 50
    assert max_rel_error(records, problem.demo().q_true) <= 1e-6
    assert dicts(records) == dicts(problem.estimator().batch(xs, us))


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
@pytest.mark.parametrize('version', [8, 9])
def test_rosbag2_record_layout_loads(tmp_path, problem, storage, version):
    xs, us = trajectory(problem, x0=(2.0, -0.3, 0.7))
    path = rosbag2_style_dir(tmp_path / 'rosbag2_2026_12_13-10_00_00', xs, us, storage,
                             version, parts=3)
    assert len(list(path.glob(f'*_?.{"mcap" if storage == "mcap" else "db3"}'))) == 3
    records = bag.estimate_bag(problem, problem.estimator(), path)
    assert dicts(records) == dicts(problem.estimator().batch(xs, us))
    assert max_rel_error(records, problem.demo().q_true) <= 1e-6


def test_same_pairing_as_the_node(tmp_path, problem, capsys):
    """Holes, unpaired and duplicate messages: bag results equal LiveEstimator's."""
    xs, us = trajectory(problem, steps=60)
    keep = [k for k in range(60) if k not in (20, 21, 40)]  # two holes
    path = tmp_path / 'holes.mcap'
    bag.write_trajectory(path, xs[keep], us[keep], steps=keep,
                         layout=bag.BagLayout(period=0.05))
    # extra: a state with no control, and a duplicated control
    with Reader(path) as reader:
        items = [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]
    path.unlink()
    items.insert(5, ('/state', items[4][1] + 1, bag.joint_state_cdr(
        items[4][1] + 25_000_000, ['x1', 'x2', 'x3'], position=[1.0, 2.0, 3.0])))
    items.insert(12, items[11])
    with bag.BagWriter(path) as writer:
        writer.add_topic('/state', JS)
        writer.add_topic('/control', JS)
        for topic, t, raw in items:
            writer.write(topic, t, raw)
    stream = io.StringIO()
    records, live = bag.run_bag(problem, problem.estimator(), path, stream=stream)
    # the node's own object on the same samples, in the same order
    node = LiveEstimator(problem)
    expected = []
    for topic, _, raw in items:
        msg = TS.deserialize_cdr(raw, JS)
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        out = (node.state(stamp, np.asarray(msg.position)) if topic == '/state'
               else node.control(stamp, np.asarray(msg.effort)))
        expected += [p.estimate for p in out]
    assert [{**d, 'step': 0} for d in dicts(records)] == [
        {**d, 'step': 0} for d in dicts(expected)]
    assert live.rejected == node.rejected
    assert live.rejected['duplicate_stamp'] == 1
    assert live.missing_steps == 2 == node.missing_steps
    # step labels count time steps across the holes, like the CSV with the same labels
    csv = tmp_path / 'holes.csv'
    write_csv(csv, xs[keep], us[keep], np.array(keep))
    rc, out, err = run_cli(['estimate', str(SIM1), '--data', str(csv)], capsys)
    assert rc == 0
    assert [r.step for r in records] == keep
    assert [json.dumps(d) for d in dicts(records)] == out.splitlines()  # the CSV's records
    # and the CLI tells what was dropped, on stderr
    rc, out, err = run_cli(['estimate', str(SIM1), '--data', str(path)], capsys)
    assert rc == 0 and 'duplicate_stamp 1' in err and 'missing steps 2' in err
    assert len(out.splitlines()) == len(keep)


def test_array_mode_bag(tmp_path, problem):
    cfg = tmp_path / 'array.yaml'
    doc = yaml.safe_load(Path(SIM1).read_text())
    doc['/**']['ros__parameters']['input'] = {'mode': 'array'}
    cfg.write_text(yaml.safe_dump(doc))
    array_problem = load_problem(cfg)
    xs, us = trajectory(problem)
    path = bag.write_trajectory(tmp_path / 'arr.mcap', xs, us, layout=bag.BagLayout(mode='array'))
    records = bag.estimate_bag(array_problem, array_problem.estimator(), path)
    assert dicts(records) == dicts(problem.estimator().batch(xs, us))
    # a stamped problem refuses the array bag with the reason
    with pytest.raises(bag.BagError,
                       match=r"input\.mode 'stamped' reads sensor_msgs/msg/JointState"):
        bag.estimate_bag(problem, problem.estimator(), path)


# ----------------------------------------------------------------------------- the CLI
def test_simulate_writes_a_bag_and_estimate_reads_it(tmp_path, capsys):
    out_csv, out_bag = tmp_path / 'run.csv', tmp_path / 'run.mcap'
    assert run_cli(['simulate', str(SIM1), '--out', str(out_csv)], capsys)[0] == 0
    rc, _, err = run_cli(['simulate', str(SIM1), '--out', str(out_bag)], capsys)
    assert rc == 0 and 'run.mcap' in err
    rc1, from_csv, _ = run_cli(['estimate', str(SIM1), '--data', str(out_csv)], capsys)
    rc2, from_bag, err = run_cli(['estimate', str(SIM1), '--data', str(out_bag),
                                  '--state-topic', '/state', '--control-topic', 'control'],
                                 capsys)
    assert rc1 == rc2 == 0
    assert from_bag == from_csv  # byte for byte the same jsonl
    assert err == ''


def test_progress_goes_to_stderr_only(tmp_path, problem, capsys, monkeypatch):
    rng = np.random.default_rng(3)
    xs, us = rng.normal(size=(300, 3)), rng.normal(size=(300, 2))
    path = bag.write_trajectory(tmp_path / 'long.mcap', xs, us)
    monkeypatch.setattr(bag.progress, 'PROGRESS_MIN_MESSAGES', 100)
    rc, out, err = run_cli(['estimate', str(SIM1), '--data', str(path)], capsys)
    assert rc == 0
    lines = out.splitlines()
    assert len(lines) == 300
    assert all(json.loads(line)['step'] == k for k, line in enumerate(lines))
    assert 'bag:' not in out
    progress = [line for line in err.splitlines() if line.startswith('bag: ')]
    assert re.fullmatch(r'bag: 100\.0% 600/600 msgs, \d+ msgs/s, ETA 0:00:00', progress[-1])
    assert 3 <= len(progress) <= 11  # one line per 10 % when stderr is not a terminal
    # below the threshold: no bar
    monkeypatch.setattr(bag.progress, 'PROGRESS_MIN_MESSAGES', 10_000)
    rc, out, err = run_cli(['estimate', str(SIM1), '--data', str(path)], capsys)
    # random pairs: the only other line says they do not follow the model's dynamics
    assert rc == 0 and err.splitlines() == [
        f'sioc: warning: {path}: 299 of 299 pairs off the dynamics '
        + err.split(' pairs off the dynamics ', 1)[1].rstrip('\n')]
    assert 'the model does not match the data' in err


def test_progress_bar_on_a_terminal():
    class Tty(io.StringIO):
        def isatty(self):
            return True

    stream = Tty()
    bar = bag.Progress(1000, stream)
    for k in range(1, 1001):
        bar.update(k, final=k == 1000)
    last = stream.getvalue().split('\r')[-1]  # tqdm redraws in place
    # the bar, the count, the elapsed time, the ETA and the rate
    pattern = r'bag: 100%\|.*\| 1000/1000 \[\d\d:\d\d<\d\d:\d\d, +[\d.]+[k ]? ?msgs/s\]\n'
    assert re.fullmatch(pattern, last), last
    assert stream.getvalue().count('\n') == 1


# ----------------------------------------------------------------------------- errors
@pytest.fixture
def good_bags(tmp_path, problem):
    xs, us = trajectory(problem)
    return {ext: bag.write_trajectory(tmp_path / f'good.{ext}', xs, us)
            for ext in ('mcap', 'db3')}


@pytest.mark.parametrize('ext', ['mcap', 'db3'])
def test_truncated_bag(tmp_path, good_bags, capsys, ext):
    data = good_bags[ext].read_bytes()
    cut = tmp_path / f'cut.{ext}'
    cut.write_bytes(data[: len(data) // 2])
    rc, out, err = run_cli(['estimate', str(SIM1), '--data', str(cut)], capsys)
    # an MCAP cut short (a killed recorder) names the repair
    needles = ('truncated MCAP', 'sioc bag reindex') if ext == 'mcap' else (
        'truncated or corrupted',)
    assert_clean_error(rc, out, err, str(cut), *needles)


@pytest.mark.parametrize('ext', ['mcap', 'db3'])
def test_corrupted_bag(tmp_path, good_bags, capsys, ext):
    data = bytearray(good_bags[ext].read_bytes())
    mid = len(data) // 3
    if ext == 'db3':
        # sqlite has no checksums: a scribble inside a message's payload is undetectable;
        # one over a b-tree page header (a torn or lost disk write) is detected
        page = int.from_bytes(data[16:18], 'big')
        mid = len(data) // 2 // page * page
    data[mid:mid + 64] = bytes(range(64, 128))  # scribble over the middle
    bad = tmp_path / f'bad.{ext}'
    bad.write_bytes(bytes(data))
    # (a scribble inside one message's payload makes it malformed: counted, unless strict)
    rc, out, err = run_cli(['estimate', str(SIM1), '--data', str(bad), '--strict'], capsys)
    assert_clean_error(rc, out, err, str(bad))
    assert 'corrupted' in err


@pytest.mark.parametrize('content', [b'', b'not a bag at all\n' * 10])
@pytest.mark.parametrize('ext', ['mcap', 'db3'])
def test_not_a_bag(tmp_path, capsys, content, ext):
    bad = tmp_path / f'junk.{ext}'
    bad.write_bytes(content)
    rc, out, err = run_cli(['estimate', str(SIM1), '--data', str(bad)], capsys)
    assert_clean_error(rc, out, err, str(bad))


def test_broken_directory_bags(tmp_path, good_bags, capsys):
    nometa = tmp_path / 'nometa'
    nometa.mkdir()
    (nometa / 'x.mcap').write_bytes(good_bags['mcap'].read_bytes())
    (nometa / 'metadata.yaml').write_text('rosbag2_bagfile_information: [')
    rc, out, err = run_cli(['estimate', str(SIM1), '--data', str(nometa)], capsys)
    assert_clean_error(rc, out, err, 'nometa')
    (nometa / 'metadata.yaml').write_text('rosbag2_bagfile_information: {version: 9}\n')
    rc, out, err = run_cli(['estimate', str(SIM1), '--data', str(nometa)], capsys)
    assert_clean_error(rc, out, err, 'nometa')
    missing = tmp_path / 'missing.mcap'
    rc, out, err = run_cli(['estimate', str(SIM1), '--data', str(missing)], capsys)
    assert_clean_error(rc, out, err, 'no such bag')


def test_missing_topic_lists_the_topics(good_bags, capsys):
    rc, out, err = run_cli(['estimate', str(SIM1), '--data', str(good_bags['mcap']),
                            '--state-topic', '/joint_states'], capsys)
    assert_clean_error(rc, out, err, "no state topic '/joint_states'", '--state-topic',
                       '/control [sensor_msgs/msg/JointState, 50 msgs]',
                       '/state [sensor_msgs/msg/JointState, 50 msgs]')


def test_wrong_message_type(tmp_path, capsys):
    path = tmp_path / 'strings.mcap'
    with bag.BagWriter(path) as writer:
        writer.add_topic('/state', 'std_msgs/msg/String')
        writer.add_topic('/control', JS)
        writer.write('/state', T0, TS.serialize_cdr(
            TS.types['std_msgs/msg/String'](data='hello'), 'std_msgs/msg/String'))
    rc, out, err = run_cli(['estimate', str(SIM1), '--data', str(path)], capsys)
    assert_clean_error(rc, out, err, "topic '/state' has type std_msgs/msg/String",
                       'sensor_msgs/msg/JointState')


def test_wrong_dimension_names_the_reason(tmp_path, capsys):
    rng = np.random.default_rng(0)
    path = bag.write_trajectory(tmp_path / 'n2.mcap', rng.normal(size=(5, 2)),
                                rng.normal(size=(5, 2)))
    rc, out, err = run_cli(['estimate', str(SIM1), '--data', str(path)], capsys)
    assert_clean_error(rc, out, err, 'no (state, control) pair', 'wrong_length 5')


def test_undecodable_message_is_counted_as_malformed(tmp_path, capsys):
    """A message that does not deserialise is dropped and counted, as the node does."""
    path = tmp_path / 'garbled.db3'
    with bag.BagWriter(path) as writer:
        writer.add_topic('/state', JS)
        writer.add_topic('/control', JS)
        writer.write('/state', T0, b'\x00\x01\x00\x00garbage')
    rc, out, err = run_cli(['estimate', str(SIM1), '--data', str(path)], capsys)
    assert_clean_error(rc, out, err, 'no (state, control) pair', 'malformed 1')
    rc, out, err = run_cli(['estimate', str(SIM1), '--data', str(path), '--strict'], capsys)
    assert_clean_error(rc, out, err, "message 1 on '/state'", 'malformed')


def test_console_script_exit_code_and_no_traceback(tmp_path):
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(b'\x89MCAP0\r\n' + b'\x00' * 40)
    proc = subprocess.run([sys.executable, '-m', 'sioc_ros.cli', 'estimate', str(SIM1),
                           '--data', str(bad)], capture_output=True, text=True, timeout=120,
                          check=False)
    assert proc.returncode == 2
    assert proc.stdout == ''
    assert proc.stderr.startswith('sioc: error: ') and 'Traceback' not in proc.stderr


# ----------------------------------------------------------------------------- play clock
def test_play_clock_never_passes_the_next_message():
    """``/clock`` during play, the player late by random stalls (CPU load) at rate 3 with
    200 Hz ticks: monotonic, never beyond the message still to be published, within the
    bag, and each message's own time right before it."""
    rng = np.random.default_rng(1)
    stamps = T0 + np.cumsum(rng.integers(1, 40_000_000, size=400))  # bag times, ns
    start, end = int(stamps[0]), int(stamps[-1])
    clock = bag.PlayClock(start, end, 3.0, steady=100.0)
    now, tick, published = 100.0, 1 / 200, []
    for stamp in map(int, stamps):
        due = clock.due(stamp)
        while now < due:  # ticks until the message is due, some of them late
            now += tick + (rng.exponential(0.05) if rng.random() < 0.1 else 0.0)
            value = clock.tick(now, stamp)
            assert value <= stamp  # never past the next message
            published.append(value)
        published.append(clock.reached(stamp))
        assert published[-1] == stamp
    assert all(b >= a for a, b in itertools.pairwise(published))
    assert start <= min(published) and max(published) == end
    # a late player: the projection would be past the message; the clock holds there
    late = bag.PlayClock(0, 10**9, 1.0, steady=0.0)
    assert late.tick(5.0, 2 * 10**8) == 2 * 10**8 and late.reached(2 * 10**8) == 2 * 10**8
    assert late.tick(0.1, 3 * 10**8) == 2 * 10**8  # never backwards
    assert late.tick(50.0, 10**10) == 10**9  # never past the bag's end


# ----------------------------------------------------------------------------- bag info
def sioc_cli(*args, tz='UTC'):
    import os

    env = {**os.environ, 'TZ': tz}
    return subprocess.run([sys.executable, '-m', 'sioc_ros.cli', *args], capture_output=True,
                          text=True, timeout=120, check=False, env=env)


def test_bag_info_prints_what_ros2_bag_info_prints(tmp_path, problem):
    xs, us = trajectory(problem, steps=20)
    path = bag.write_trajectory(tmp_path / 'run.mcap', xs, us, layout=bag.BagLayout(period=0.05))
    proc = sioc_cli('bag', 'info', str(path))
    assert proc.returncode == 0 and proc.stderr == '', proc.stderr
    size = path.stat().st_size
    assert proc.stdout == f"""
Files:             run.mcap
Bag size:          {size / 1024:.1f} KiB
Storage id:        mcap
ROS Distro:        jazzy
Duration:          0.950000000s
Start:             Nov 14 2023 22:13:20.000000000 (1700000000.000000000)
End:               Nov 14 2023 22:13:20.950000000 (1700000000.950000000)
Messages:          40
Topic information: Topic: /state | Type: sensor_msgs/msg/JointState | Count: 20 | Serialization Format: cdr
                   Topic: /control | Type: sensor_msgs/msg/JointState | Count: 20 | Serialization Format: cdr
Service:           0
Service information: {""}
Offered QoS:       /state: reliable, volatile, keep_last 10 (1 publisher)
                   /control: reliable, volatile, keep_last 10 (1 publisher)
"""  # noqa: E501 - ros2 bag info's lines
    assert sioc_cli('bag', 'info', '-t', str(path)).stdout == '/state\n/control\n'
    # local time, as rosbag2 prints it
    assert 'Start:             Nov 14 2023 23:13:20.000000000 (1700000000.000000000)' in (
        sioc_cli('bag', 'info', str(path), tz='CET-1').stdout)


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_bag_info_of_a_split_rosbag2_directory(tmp_path, problem, storage):
    xs, us = trajectory(problem, x0=(2.0, -0.3, 0.7))
    path = rosbag2_style_dir(tmp_path / 'rosbag2_2026_12_13-10_00_00', xs, us, storage, 9,
                             parts=3)
    out = sioc_cli('bag', 'info', str(path)).stdout
    suffix = 'mcap' if storage == 'mcap' else 'db3'
    files = [f'rosbag2_2026_12_13-10_00_00_{k}.{suffix}' for k in range(3)]
    assert out.splitlines()[1:4] == [f'Files:             {files[0]}',
                                     f'                   {files[1]}',
                                     f'                   {files[2]}']
    assert f'Storage id:        {storage}\n' in out
    with Reader(path) as reader:
        for conn in reader.connections:
            line = (f'Topic: {conn.topic} | Type: {conn.msgtype} | Count: {conn.msgcount} | '
                    'Serialization Format: cdr')
            assert line in out
            profiles = '; '.join(dict.fromkeys(bag.qos_text(q)
                                               for q in conn.ext.offered_qos_profiles))
            assert f'{conn.topic}: {profiles} (' in out


def test_bag_info_of_a_bad_bag_exit_2(tmp_path):
    proc = sioc_cli('bag', 'info', str(tmp_path / 'nope.mcap'))
    assert proc.returncode == 2 and proc.stdout == '' and 'Traceback' not in proc.stderr
    assert proc.stderr.startswith('sioc: error: ') and 'no such bag' in proc.stderr
