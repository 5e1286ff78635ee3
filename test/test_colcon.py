"""ROS packaging: ``colcon build`` → an install space where ``ros2 run`` resolves (domain 125).

ros2cli is not installable here, so ``ros2 run sioc_ros EXE`` is done as ros2run does
it: the package's prefix from the ament index (``get_package_prefix``) +
``lib/sioc_ros/EXE``, an executable file, run with the arguments.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from helpers_nodes import ROOT, RosNode, finish, latched_qos, rel_err

from sioc_ros.cli.rosenv import ros_env

pytestmark = [pytest.mark.ros, pytest.mark.slow]

COLCON = Path(sys.executable).with_name('colcon')


@pytest.fixture(scope='module')
def install(tmp_path_factory):
    """A workspace whose src/ links to the repo, built with colcon (not symlinked)."""
    if not COLCON.exists():
        pytest.fail('colcon is not installed: scripts/setup.sh installs colcon-common-extensions')
    ws = tmp_path_factory.mktemp('ws')
    (ws / 'src').mkdir()
    (ws / 'src' / 'sioc_ros').symlink_to(ROOT, target_is_directory=True)
    env = {k: v for k, v in os.environ.items()
           if k not in ('AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH', 'PYTHONPATH')}
    env['COLCON_LOG_PATH'] = str(ws / 'log')
    proc = subprocess.run([str(COLCON), 'build', '--base-paths', 'src'], cwd=ws, env=env,
                          capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'Finished <<< sioc_ros' in proc.stdout
    assert (ws / 'build' / 'sioc_ros').is_dir()  # built out of the source tree
    return ws / 'install'


def sourced_env(install, domain_id, log_dir):
    """The environment after ``source install/setup.bash`` (plus the network rule)."""
    base = {k: v for k, v in os.environ.items()
            if k not in ('AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH', 'PYTHONPATH')}
    out = subprocess.run(['bash', '-c', f'source {install}/setup.bash && '
                          f'{sys.executable} -c "import json, os; print(json.dumps(dict('
                          f'os.environ)))"'], env=base, capture_output=True, text=True,
                         check=True)
    env = json.loads(out.stdout.strip().splitlines()[-1])
    return ros_env(domain_id, str(log_dir), base=env)


def ros2_run(env, package, executable):
    """Resolve ``ros2 run PACKAGE EXECUTABLE`` as ros2run does; returns the path."""
    code = ('import os, sys\n'
            'from ament_index_python.packages import get_package_prefix\n'
            f'prefix = get_package_prefix({package!r})\n'
            f'path = os.path.join(prefix, "lib", {package!r}, {executable!r})\n'
            'ok = os.path.isfile(path) and os.access(path, os.X_OK)\n'
            'print(path if ok else "")\n')
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                         text=True, check=True)
    return out.stdout.strip()


def test_install_space_layout(install):
    share = install / 'sioc_ros' / 'share'
    assert (share / 'ament_index' / 'resource_index' / 'packages' / 'sioc_ros').is_file()
    pkg = share / 'sioc_ros'
    assert ET.parse(pkg / 'package.xml').getroot().findtext('name') == 'sioc_ros'  # noqa: S314
    configs = sorted(p.name for p in (pkg / 'config').glob('*.yaml'))
    assert configs == sorted(p.name for p in (ROOT / 'config').glob('*.yaml'))
    assert 'demo.yaml' in configs
    assert (pkg / 'launch' / 'demo.launch.xml').read_text() == (
        ROOT / 'launch' / 'demo.launch.xml').read_text()


def test_ros2_run_resolves_and_runs_both_executables(install, tmp_path):
    env = sourced_env(install, 125, tmp_path / 'log')
    assert env['AMENT_PREFIX_PATH'].split(os.pathsep)[0] == str(install / 'sioc_ros')
    paths = {exe: ros2_run(env, 'sioc_ros', exe) for exe in ('estimator', 'demo_lqr')}
    for exe, path in paths.items():
        assert path == str(install / 'sioc_ros' / 'lib' / 'sioc_ros' / exe)
    # the installed package is the one imported (PYTHONPATH of the install space)
    where = subprocess.run([sys.executable, '-c', 'import sioc_ros; print(sioc_ros.__file__)'],
                           env=env, capture_output=True, text=True, check=True,
                           cwd=tmp_path).stdout
    assert where.startswith(str(install))
    share_config = install / 'sioc_ros' / 'share' / 'sioc_ros' / 'config' / 'demo.yaml'
    # a bad parameter: exit 2 naming it, through the installed executable
    bad = subprocess.run([paths['estimator'], '--ros-args', '--params-file', str(share_config),
                          '-p', 'input.buffer:=0'], env=env, capture_output=True, text=True,
                         timeout=30, check=False, cwd=tmp_path)
    assert bad.returncode == 2 and 'input.buffer' in bad.stderr, bad.stderr
    # both executables live, over DDS, from the install space
    os.environ['ROS_LOG_DIR'] = str(tmp_path / 'log')
    ros = RosNode('colcon_check', 125, tmp_path)
    weights = []
    from std_msgs.msg import Float64MultiArray

    ros.node.create_subscription(Float64MultiArray, '/sioc_demo/sioc_estimator/weights',
                                 weights.append, latched_qos())
    common = ['--ros-args', '--params-file', str(share_config), '-r', '__ns:=/sioc_demo']
    est = subprocess.Popen([paths['estimator'], *common], env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, cwd=tmp_path)
    demo = subprocess.Popen([paths['demo_lqr'], *common, '-p', 'demo.max_steps:=30',
                             '-p', 'demo.rate:=100.0', '-p', 'demo.wait_for_subscribers:=1'],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            cwd=tmp_path)
    try:
        assert ros.spin_until(lambda: demo.poll() is not None, 40)
        assert ros.spin_until(lambda: weights, 10)
    finally:
        ros.close()
        rc_demo, _, err_demo = finish(demo)
        rc_est, _, err_est = finish(est, signal.SIGINT)
    assert rc_demo == 0 and rc_est == 0, err_demo + err_est
    assert rel_err(weights[-1].data, np.array([1.0, 4.0, 2.0, 3.0, 1.0])) <= 1e-6


def test_robot_planner_runs_the_installed_ur5_config_from_any_directory(install, tmp_path):
    """``ros2 run sioc_ros robot_planner`` with share/sioc_ros/config/ur5.yaml (domain 208)."""
    env = sourced_env(install, 208, tmp_path / 'log')
    path = ros2_run(env, 'sioc_ros', 'robot_planner')
    assert path == str(install / 'sioc_ros' / 'lib' / 'sioc_ros' / 'robot_planner')
    config = install / 'sioc_ros' / 'share' / 'sioc_ros' / 'config' / 'ur5.yaml'
    os.environ['ROS_LOG_DIR'] = str(tmp_path / 'log')
    ros = RosNode('colcon_robot_check', 208, tmp_path)
    from sensor_msgs.msg import JointState

    from sioc_core.robots import URDFModel

    states = []
    ros.node.create_subscription(JointState, '/joint_states', states.append, 100)
    proc = subprocess.Popen([path, '--ros-args', '--params-file', str(config),
                             '-p', 'demo.max_steps:=30', '-p', 'demo.wait_for_subscribers:=1'],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            cwd=tmp_path)
    try:
        assert ros.spin_until(lambda: proc.poll() is not None, 60)
        ros.spin_until(lambda: len(states) >= 30, 5)
    finally:
        ros.close()
        rc, _, err = finish(proc, signal.SIGINT)
    assert rc == 0, err
    model = URDFModel('example-robot-data:ur5', 0.01)
    assert len(states) == 30 and all(sorted(m.name) == sorted(model.joints) for m in states)
