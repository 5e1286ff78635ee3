"""Crash-safe recording: ``kill -9`` and a full disk keep what was written (issue 19, item 2).

- the writer alone (no ROS): a child process writes 1000 messages, is SIGKILLed after
  500; ``sioc bag reindex`` makes the bag readable by the rosbags library, which then
  reads at least 90 % of the 500;
- ``sioc bag record`` over DDS (domains 229-230): the same with a real recorder;
- a full disk: a 1 MiB tmpfs mounted in a private mount namespace (``unshare -m``, root):
  the recording stops with exit 3 and a clear message, the bag is readable.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from rosbags.rosbag2 import Reader

from sioc_ros.cli.main import main as sioc_main
from sioc_ros.nodes.bag_tools import WRITE_FAILED
from sioc_ros.pipeline import bag
from sioc_ros.pipeline.recording import CHUNK_MESSAGES, recover

ROOT = Path(__file__).resolve().parents[3]
SENT, KILL_AT = 1000, 500
STRING = 'std_msgs/msg/String'

#: A child that writes messages ``data=<k>`` to the bag ``argv[1]``; after ``KILL_AT``
#: messages it says so on stdout and waits to be killed.
WRITER = textwrap.dedent(f"""
    import sys, time
    from sioc_ros.pipeline import bag
    store = bag.typestore()
    writer = bag.BagWriter(sys.argv[1]).open()
    writer.add_topic('/text', {STRING!r})
    for k in range({SENT}):
        data = store.serialize_cdr(store.types[{STRING!r}](data=str(k)), {STRING!r})
        writer.write('/text', 1_000_000_000 + k * 1_000_000, data)
        if k + 1 == {KILL_AT}:
            print('ready', flush=True)
            time.sleep(60)
""")


def read_back(path: Path) -> list[str]:
    """Every message the rosbags library reads from ``path`` (String data)."""
    store = bag.typestore()
    with Reader(path) as reader:
        return [store.deserialize_cdr(raw, conn.msgtype).data
                for conn, _, raw in reader.messages()]


def reindex(path: Path) -> None:
    assert sioc_main(['bag', 'reindex', str(path)]) == 0


@pytest.mark.parametrize('name', ['run.mcap', 'run.db3', 'dir_mcap', 'dir_sqlite3'])
def test_writer_killed_midway_keeps_what_it_wrote(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    if name.startswith('dir_'):
        storage = name.removeprefix('dir_')
        script = WRITER.replace('bag.BagWriter(sys.argv[1])',
                                f'bag.BagWriter(sys.argv[1], {storage!r})')
    else:
        script = WRITER
    child = subprocess.Popen([sys.executable, '-c', script, str(path)], cwd=str(ROOT),
                             stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None
        assert child.stdout.readline().strip() == 'ready'
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(10)
    # the bag is where it was asked for, nothing hidden beside it
    assert path.exists()
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith('.')) == []
    assert (path / 'reserve').exists() or path.with_name(f'{name}-reserve').exists()
    reindex(path)
    assert not (path / 'reserve').exists() and not path.with_name(f'{name}-reserve').exists()
    got = read_back(path)
    assert len(got) >= 0.9 * KILL_AT, len(got)
    assert len(got) >= KILL_AT - CHUNK_MESSAGES
    assert got == [str(k) for k in range(len(got))]  # in order, none corrupted
    reindex(path)  # a second time: nothing to do, nothing lost
    assert read_back(path) == got


def test_bag_truncated_to_its_magic_bytes_says_so(tmp_path: Path, capsys) -> None:
    path = tmp_path / 'cut.mcap'
    path.write_bytes(b'\x89MCAP0\r\n')
    rc = sioc_main(['bag', 'info', str(path)])
    err = capsys.readouterr().err
    assert rc == 2 and 'Traceback' not in err
    assert str(path) in err and 'truncated' in err and 'ord()' not in err, err
    assert 'sioc bag reindex' in err
    assert sioc_main(['bag', 'reindex', str(path)]) == 2
    assert 'nothing was recorded' in capsys.readouterr().err


def test_a_closed_bag_needs_no_reindex(tmp_path: Path) -> None:
    for name in ('a.mcap', 'b.db3'):
        path = bag.write_trajectory(tmp_path / name, *([[[1.0, 2.0, 3.0]] * 4] * 2))
        before = path.read_bytes()
        assert 'nothing to do' in recover(path)
        assert path.read_bytes() == before


# ------------------------------------------------------------------ full disk
FULL_DISK = textwrap.dedent(f"""
    set -e
    mount -t tmpfs -o size=8m tmpfs "$DIR"
    set +e
    "$PY" -c "
    import sys
    from sioc_ros.pipeline import bag
    store = bag.typestore()
    writer = bag.BagWriter(sys.argv[1]).open()
    writer.add_topic('/text', {STRING!r})
    k = 0
    try:
        while True:
            data = store.serialize_cdr(store.types[{STRING!r}](data=str(k) + 'x' * 900),
                                       {STRING!r})
            writer.write('/text', 1_000_000_000 + k, data)
            k += 1
    except bag.BagWriteError as exc:
        print('stopped at', k, file=sys.stderr)
    try:
        writer.close()
    except bag.BagWriteError as exc:
        print('closed:', exc, file=sys.stderr)
    import os
    from rosbags.rosbag2 import Reader
    with Reader(sys.argv[1]) as reader:
        print(sum(1 for _ in reader.messages()))
    " "$DIR/$NAME"
""")


@pytest.mark.skipif(os.geteuid() != 0 or not shutil.which('unshare'),
                    reason='mounting a tmpfs needs root and unshare')  # CI runs as root
@pytest.mark.parametrize('name', ['full.mcap', 'full.db3'])
def test_full_disk_stops_and_keeps_a_readable_bag(tmp_path: Path, name: str) -> None:
    mnt = tmp_path / 'mnt'
    mnt.mkdir()
    env = {**os.environ, 'DIR': str(mnt), 'NAME': name, 'PY': sys.executable}
    proc = subprocess.run(['unshare', '-m', '--propagation', 'private', 'bash', '-c',
                           FULL_DISK], env=env, capture_output=True, text=True, timeout=120,
                          cwd=str(ROOT), check=False)
    assert proc.returncode == 0, proc.stderr
    assert 'stopped at' in proc.stderr and 'Traceback' not in proc.stderr, proc.stderr
    stopped = int(proc.stderr.split('stopped at', 1)[1].split()[0])
    assert 'No space left on device' in proc.stderr or 'full' in proc.stderr, proc.stderr
    assert 'kept what was written' in proc.stderr, proc.stderr
    readable = int(proc.stdout.split()[-1])
    # 8 MiB of ~1 KB messages: thousands written; all but the last chunk's are kept
    assert stopped > 3000 and readable >= stopped - CHUNK_MESSAGES, (stopped, readable)


# ------------------------------------------------------------------ over DDS
@pytest.mark.ros
@pytest.mark.parametrize(('name', 'domain'), [('rec.mcap', 229), ('rec.db3', 230)])
def test_sioc_bag_record_killed_at_500_of_1000(tmp_path: Path, name: str,
                                               domain: int) -> None:
    from helpers_nodes import RosNode, deep_qos, finish, spawn
    from std_msgs.msg import String

    out = tmp_path / name
    ros = RosNode('kill_recorder', domain, tmp_path)
    recorder = None
    try:
        pub = ros.node.create_publisher(String, '/text', deep_qos(1000))
        recorder = spawn(['-m', 'sioc_ros.cli', 'bag', 'record', str(out), '--topics',
                          '/text'], domain, tmp_path)
        assert ros.spin_until(lambda: pub.get_subscription_count() >= 1, 30)
        ros.spin_for(0.5)
        for k in range(SENT):
            pub.publish(String(data=str(k)))
            ros.spin_for(0.002)  # 500 msg/s
            if k + 1 == KILL_AT:
                ros.spin_for(0.2)  # (in flight: delivered)
                recorder.send_signal(signal.SIGKILL)
                recorder.wait(10)
    finally:
        ros.close()
        if recorder is not None:
            finish(recorder, signal.SIGKILL)
    assert out.exists()
    reindex(out)
    got = read_back(out)
    assert len(got) >= 0.9 * KILL_AT, len(got)
    assert got == [str(k) for k in range(len(got))]


@pytest.mark.ros
@pytest.mark.skipif(os.geteuid() != 0, reason='mounting a tmpfs needs root')
def test_sioc_bag_record_on_a_full_disk_exits_3(tmp_path: Path) -> None:
    """The recorder itself on a 256 KiB tmpfs: a clear message, exit 3, a readable bag."""
    from helpers_nodes import RosNode, deep_qos
    from rclpy.duration import Duration
    from std_msgs.msg import String

    from sioc_ros.cli.rosenv import ros_env

    mnt = tmp_path / 'mnt'
    mnt.mkdir()
    ros = RosNode('full_recorder', 229, tmp_path)
    env = {**ros_env(229, str(tmp_path / 'roslog')), 'DIR': str(mnt), 'PY': sys.executable}
    script = ('mount -t tmpfs -o size=4m tmpfs "$DIR" && '
              'exec "$PY" -m sioc_ros.cli bag record "$DIR/rec.mcap" --topics /text')
    recorder = subprocess.Popen(['unshare', '-m', '--propagation', 'private', 'bash', '-c',
                                 script], env=env, stderr=subprocess.PIPE, text=True,
                                cwd=str(ROOT))
    try:
        pub = ros.node.create_publisher(String, '/text', deep_qos(1000))
        assert ros.spin_until(lambda: pub.get_subscription_count() >= 1, 30)
        k = 0
        while recorder.poll() is None and k < 20000:
            pub.publish(String(data=f'{k} ' + 'x' * 1000))
            k += 1
            ros.spin_for(0.001)
        pub.wait_for_all_acked(Duration(seconds=2))
        rc = recorder.wait(30)
        err = recorder.stderr.read() if recorder.stderr else ''
    finally:
        ros.close()
        if recorder.poll() is None:
            recorder.kill()
    assert rc == WRITE_FAILED, err
    assert 'recording stopped' in err and 'No space left on device' in err, err
    assert 'Traceback' not in err
    assert 'kept what was written' in err, err


@pytest.mark.parametrize(('name', 'storage'), [('a.mcap', None), ('a.db3', None),
                                               ('dir_mcap', 'mcap'), ('dir_db3', 'sqlite3')])
def test_the_metadata_says_jazzy(tmp_path, name, storage, capsys):
    """As Jazzy's rosbag2 writes it (rosbags writes ``rosbags``): the metadata record of an
    MCAP, the schema and metadata tables of a db3, a directory bag's metadata.yaml."""
    store = bag.typestore()
    path = tmp_path / name
    with bag.BagWriter(path, storage) as writer:
        writer.add_topic('/text', STRING)
        writer.write('/text', 1_000_000_000, store.serialize_cdr(
            store.types[STRING](data='x'), STRING))
    with Reader(path) as reader:  # rosbags reads the distro from metadata.yaml only
        assert reader.ros_distro == ('jazzy' if storage else None)
        assert reader.message_count == 1
    assert bag.embedded_distro(path) == (None if storage else 'jazzy')
    if storage is not None:
        assert 'ros_distro: jazzy' in (path / 'metadata.yaml').read_text()
        assert bag.embedded_distro(next(path.glob('*.*3')) if storage == 'sqlite3'
                                   else next(path.glob('*.mcap'))) == 'jazzy'
    assert sioc_main(['bag', 'info', str(path)]) == 0
    assert 'ROS Distro:        jazzy' in capsys.readouterr().out
