"""The environment a user gets from the scripts, tried from fresh shells.

``env -i`` shells with only ``PATH``, ``HOME`` (and ``SIOC_VENV`` naming the venv running
these tests, which is ``.venv`` unless set otherwise) source ``scripts/rosenv.sh`` and run
the README's commands; ``scripts/demo.sh`` runs isolated by default and visible to the
user's own nodes with ``--no-netns``. Domain ids: 186-188 and the checkout's own default.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from helpers_nodes import CONFIG, ROOT, RosNode, finish

VENV = Path(sys.prefix)
SHELL_PATH = '/usr/local/bin:/usr/bin:/bin'


def fresh_shell(script, home, cwd=ROOT, extra=None, **kw):
    """``bash --noprofile --norc -c SCRIPT`` in an empty environment (PATH, HOME, SIOC_VENV)."""
    env = {'PATH': SHELL_PATH, 'HOME': str(home), 'SIOC_VENV': str(VENV), **(extra or {})}
    return subprocess.Popen(['env', '-i', *(f'{k}={v}' for k, v in env.items()),
                             'bash', '--noprofile', '--norc', '-c', script],
                            cwd=str(cwd), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            **kw)


def run_shell(script, home, timeout=120, **kw):
    rc, out, err = finish(fresh_shell(script, home, **kw), timeout=timeout, fail_on_hang=True)
    return rc, out, err


def test_rosenv_puts_the_venv_first_and_sets_the_rule(tmp_path):
    script = ('. scripts/rosenv.sh\n'
              'for c in estimator demo_lqr sioc python colcon; do command -v "$c"; done\n'
              'echo "range=$ROS_AUTOMATIC_DISCOVERY_RANGE domain=$ROS_DOMAIN_ID"\n'
              'echo "logdir=$ROS_LOG_DIR"\n'
              '. scripts/rosenv.sh\n'  # sourcing twice adds nothing to PATH
              'echo "path=$PATH"\n')
    rc, out, err = run_shell(script, tmp_path)
    assert rc == 0, err
    lines = out.splitlines()
    for cmd, where in zip(['estimator', 'demo_lqr', 'sioc', 'python', 'colcon'], lines,
                          strict=False):
        assert where == str(VENV / 'bin' / cmd)
    assert lines[5].startswith('range=LOCALHOST domain=')
    domain = int(lines[5].split('domain=')[1])
    assert 101 <= domain <= 200
    assert Path(lines[6].removeprefix('logdir=')).is_dir()
    assert lines[7] == f'path={VENV}/bin:{SHELL_PATH}'
    # another fresh shell, sourcing from another directory: the same checkout's domain id
    rc, out, _ = run_shell(f'. {ROOT}/scripts/rosenv.sh; echo $ROS_DOMAIN_ID; command -v sioc',
                           tmp_path, cwd=tmp_path)
    assert rc == 0 and out.split() == [str(domain), str(VENV / 'bin' / 'sioc')]
    # a chosen id is kept
    rc, out, _ = run_shell('. scripts/rosenv.sh; echo $ROS_DOMAIN_ID', tmp_path,
                           extra={'ROS_DOMAIN_ID': '186'})
    assert out.strip() == '186'


def test_readme_commands_from_a_fresh_shell(tmp_path):
    """``sioc simulate/estimate``, and the node entry points (refusing a missing file)."""
    script = (f'. scripts/rosenv.sh && cd {tmp_path}\n'
              f'sioc simulate {CONFIG / "sim1.yaml"} --out traj.csv\n'
              f'sioc estimate {CONFIG / "sim1.yaml"} --data traj.csv --format jsonl | tail -1\n'
              'for c in estimator "python -m sioc_ros.nodes.estimator" '
              '"python -m sioc_ros.nodes.demo_lqr"; do\n'
              '  $c --ros-args --params-file missing.yaml 2>/dev/null; echo "rc $?"\n'
              'done\n')
    rc, out, err = run_shell(script, tmp_path)
    assert rc == 0, err
    lines = out.splitlines()
    last = json.loads(lines[-4])
    assert last['step'] == 49 and last['weights'] is not None
    assert max(abs(w - q) for w, q in zip(last['weights'], [1, 4, 2, 3, 1], strict=True)) < 1e-6
    assert lines[-3:] == ['rc 2'] * 3  # started, refused the file (demo_lqr: next test)


@pytest.mark.ros
def test_nodes_from_two_fresh_shells_meet(tmp_path):
    """``estimator`` in one shell, ``demo_lqr`` in another: same default domain, they talk."""
    _, out, _ = run_shell('. scripts/rosenv.sh; echo $ROS_DOMAIN_ID', tmp_path)
    domain = int(out)
    cfg = CONFIG / 'demo.yaml'
    est = fresh_shell(f'. scripts/rosenv.sh; exec estimator --ros-args --params-file {cfg}',
                      tmp_path)
    ros = RosNode('env_listener', domain, tmp_path / 'log')
    demo = None
    dims = []
    try:
        from std_msgs.msg import UInt32

        sub = ros.node.create_subscription(UInt32, '/sioc_estimator/intersection_dim',
                                           lambda m: dims.append(m.data), 100)
        assert ros.spin_until(lambda: sub.get_publisher_count() > 0, 20)  # matched
        demo = fresh_shell(f'. scripts/rosenv.sh; exec demo_lqr --ros-args --params-file {cfg}'
                           ' -p demo.max_steps:=60 -p demo.wait_for_subscribers:=1'
                           ' -p demo.rate:=100.0', tmp_path)
        assert ros.spin_until(lambda: demo.poll() is not None and len(dims) >= 60, 40), dims
    finally:
        ros.close()
        rc_demo = finish(demo)[0] if demo is not None else None
        rc_est, _, err_est = finish(est, signal.SIGINT)
    assert rc_demo == 0 and rc_est == 0, err_est
    assert len(dims) == 60 and dims[:6] == [8, 5, 4, 3, 2, 1]  # sim 1's first cycle


def can_unshare():
    return os.geteuid() == 0 and shutil.which('unshare') is not None and subprocess.run(
        ['unshare', '-n', 'true'], check=False).returncode == 0


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize('flag', [[], ['--no-netns']], ids=['default', 'no-netns'])
def test_demo_isolated_by_default_visible_with_no_netns(tmp_path, flag):
    """A node of this process hears the demo only with ``--no-netns``; it runs either way."""
    domain = 188
    ros = RosNode('env_watcher', domain, tmp_path / 'log')
    heard = []
    try:
        from std_msgs.msg import UInt32

        ros.node.create_subscription(UInt32, '/sioc_demo/sioc_estimator/intersection_dim',
                                     lambda m: heard.append(m.data), 100)
        # 120 pairs at 30 Hz: 4 s, so that this node's discovery of the demo's estimator
        # (not waited for: the demo waits for its own listeners only) is well inside the run
        demo = fresh_shell(f'exec bash scripts/demo.sh {" ".join(flag)} --steps 120 --rate 30 '
                           f'--figures {tmp_path}', tmp_path,
                           extra={'ROS_DOMAIN_ID': str(domain)})
        ros.spin_until(lambda: demo.poll() is not None, 90)
        ros.spin_for(0.5)
    finally:
        ros.close()
    rc, out, err = finish(demo, timeout=10, fail_on_hang=True)
    assert rc == 0, out + err
    assert 'pairs processed: 120 of 120' in out
    assert f'ROS_DOMAIN_ID={domain}, discovery LOCALHOST' in out
    if flag:
        assert '--no-netns' in err and f'export ROS_DOMAIN_ID={domain}' in err
        # a dim per pair from the moment this node is matched (the last ones, at least;
        # the first may go by during discovery on a loaded machine), identifications among
        assert len(heard) >= 30 and heard.count(1) >= 5, heard
    elif can_unshare():
        assert heard == []  # the demo's DDS lived in a namespace of its own
    else:
        assert 'no private network namespace' in err
