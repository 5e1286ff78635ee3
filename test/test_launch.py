"""The launch files: what they name exists and validates, and they run under launch.

``ros2 launch`` (launch_ros) is not installable from the package registry. The first
tests read the XML as the frontend would: ``$(var NAME)`` from the ``<arg>`` defaults,
``$(find-pkg-share sioc_ros)`` as the package's share directory (whose files come from
setup.py's ``data_files``, mapped back to the checkout), ``<param from=FILE>`` then
``<param name= value=>`` overrides (values parsed as YAML, as launch_ros does).

The last ones run the files with launch's own ``LaunchService`` (test/launch_runner.py)
over DDS in the namespace (domain 232), from launch's Jazzy sources installed by
``bash scripts/launch_env.sh LAUNCH_SRC LAUNCH_ROS_SRC`` into build/launch (or
``SIOC_LAUNCH_PATH``), with a package prefix made here (share/sioc_ros → the checkout,
lib/sioc_ros/<exe> → ``python -m sioc_ros.nodes.<exe>``).
"""

from __future__ import annotations

import importlib
import os
import re
import runpy
import signal
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from unittest import mock

import pytest
import yaml
from helpers_nodes import CONFIG, ROOT, RosNode, finish, latched_qos, spawn

from sioc_core.schema import load_params
from sioc_ros.pipeline.params import KEYS, problem_from_params

LAUNCH = ROOT / 'launch' / 'demo.launch.xml'
FILES = sorted((ROOT / 'launch').glob('*.launch.xml'))
SUBST = re.compile(r'\$\(([a-z-]+)\s*([^)]*)\)')


def setup_kwargs():
    """``console_scripts`` and ``data_files`` of setup.py (run with ``setup`` captured)."""
    captured = {}
    cwd = os.getcwd()
    os.chdir(ROOT)  # setup.py globs relative paths
    try:
        with mock.patch('setuptools.setup', lambda **kw: captured.update(kw)):
            runpy.run_path(str(ROOT / 'setup.py'))
    finally:
        os.chdir(cwd)
    scripts = captured['entry_points']['console_scripts']
    data_files = [(dest, ROOT / f) for dest, files in captured['data_files'] for f in files]
    return dict(s.split(' = ') for s in scripts), data_files


SCRIPTS, DATA_FILES = setup_kwargs()
SHARE = {f'{dest}/{path.name}': path for dest, path in DATA_FILES}


def resolve(text, args):
    """Apply the substitutions the file may use; anything else is an error."""
    def sub(match):
        kind, arg = match.group(1), match.group(2).strip()
        if kind == 'var':
            assert arg in args, f'$(var {arg}) has no <arg>'
            return args[arg]
        if kind == 'find-pkg-share':
            assert arg == 'sioc_ros', f'unknown package {arg}'
            return '@share/sioc_ros'
        pytest.fail(f'unsupported substitution $({kind} {arg})')
        return ''

    for _ in range(5):  # an <arg> default may itself hold substitutions
        text, count = SUBST.subn(sub, text)
        if not count:
            return text
    pytest.fail(f'substitutions do not terminate: {text}')
    return text


def share_file(path):
    """The checkout file installed at ``share/...`` (from data_files)."""
    assert path.startswith('@share/'), f'{path}: not in the package share directory'
    key = path[1:]
    assert key in SHARE, f'{key} is not installed by setup.py data_files'
    return SHARE[key]


def conditions_hold(element, args):
    """``if``/``unless`` of an element (``true``/``false`` or the input_mode eval)."""
    def truth(text):
        if text.startswith('$(eval'):
            inner = re.sub(r'\$\(var\s+([^)]*)\)', lambda m: args[m.group(1).strip()], text)
            expr = inner[len('$(eval'):-1].strip()[1:-1].replace("\\'", "'")
            return bool(eval(expr))  # noqa: S307 - our own launch file's expression
        return resolve(text, args).lower() == 'true'

    if element.get('if') is not None and not truth(element.get('if')):
        return False
    return not (element.get('unless') is not None and truth(element.get('unless')))


def launched(path, overrides=None):
    """The nodes a launch file starts with its defaults (+ ``overrides``): (node, flat)."""
    root = ET.parse(path).getroot()  # noqa: S314 - our own file
    args = {a.get('name'): a.get('default') for a in root.iter('arg')}
    args.update(overrides or {})

    def walk(element):
        for child in element:
            if not conditions_hold(child, args):
                continue
            if child.tag == 'node':
                yield child
            else:
                yield from walk(child)

    out = []
    for node in walk(root):
        flat = {}
        for param in node.iter('param'):
            if param.get('from') is not None:
                path_ = share_file(resolve(param.get('from'), args))
                assert path_.is_file()
                flat.update(load_params(path_, node.get('name')))
            else:
                name = param.get('name')
                assert name in KEYS or name == 'use_sim_time', name
                if name in KEYS:
                    flat[name] = yaml.safe_load(resolve(param.get('value'), args))
        out.append((node, flat))
    return out


@pytest.mark.parametrize('path', FILES, ids=lambda p: p.name)
def test_every_launch_file_names_existing_things(path):
    """Every node's executable is a console script whose module names the node so, and
    every parameter validates; each arg is used and declared."""
    overrides = {'config': '$(find-pkg-share sioc_ros)/config/sim1.yaml'} if (
        path.name == 'estimator.launch.xml') else {}
    nodes = launched(path, overrides)
    assert nodes
    for node, flat in nodes:
        module, func = SCRIPTS[node.get('exec')].split(':')
        mod = importlib.import_module(module)
        assert callable(getattr(mod, func))
        assert mod.NODE_NAME == node.get('name')
        problem_from_params(flat)
    text = path.read_text()
    used = {m.group(2).strip() for m in SUBST.finditer(text) if m.group(1) == 'var'}
    declared = {a.get('name') for a in ET.parse(path).getroot().iter('arg')}  # noqa: S314
    assert used == declared
    assert SHARE[f'share/sioc_ros/launch/{path.name}'] == path


def test_input_mode_comes_from_the_config_unless_given():
    """demo.launch.xml: no input_mode → the config's mode for both nodes; given → it."""
    for config, mode in (('demo.yaml', 'stamped'), ('ur5.yaml', 'joint_states')):
        cfg = {'config': f'$(find-pkg-share sioc_ros)/config/{config}'}
        nodes = launched(ROOT / 'launch' / 'demo.launch.xml', cfg)
        assert len(nodes) == 2
        assert {problem_from_params(flat).params['input.mode'] for _, flat in nodes} == {mode}
    nodes = launched(ROOT / 'launch' / 'demo.launch.xml', {'input_mode': 'array'})
    assert len(nodes) == 2
    assert all(problem_from_params(flat).params['input.mode'] == 'array' for _, flat in nodes)
    robot = launched(ROOT / 'launch' / 'robot_demo.launch.xml')
    assert {n.get('exec') for n, _ in robot} == {'estimator', 'robot_planner'}
    assert all(problem_from_params(f).params['input.mode'] == 'joint_states' for _, f in robot)


@pytest.fixture(scope='module')
def launch():
    root = ET.parse(LAUNCH).getroot()  # noqa: S314 - our own file
    assert root.tag == 'launch'
    args = {a.get('name'): a.get('default') for a in root.iter('arg')}
    return root, args


def test_launch_file_is_installed():
    assert SHARE['share/sioc_ros/launch/demo.launch.xml'] == LAUNCH
    assert SHARE['share/sioc_ros/config/demo.yaml'] == ROOT / 'config' / 'demo.yaml'


def test_every_arg_is_used_and_every_var_declared(launch):
    root, args = launch
    text = LAUNCH.read_text()
    used = {m.group(2).strip() for m in SUBST.finditer(text) if m.group(1) == 'var'}
    assert used == set(args)
    assert all(a.get('default') is not None for a in root.iter('arg'))
    assert args['input_mode'] == ''  # the config's input.mode


# ------------------------------------------------------------------ under launch
LAUNCH_PATH = Path(os.environ.get('SIOC_LAUNCH_PATH', ROOT / 'build' / 'launch'))
#: where scripts/setup.sh installs launch (third_party/README.md): the tests below need
#: it and fail, never skip, without it
needs_launch = pytest.mark.usefixtures('launch_installed')


@pytest.fixture
def launch_installed():
    assert (LAUNCH_PATH / 'launch_ros').is_dir(), (
        f'launch/launch_ros not installed in {LAUNCH_PATH}: bash scripts/setup.sh installs '
        'the vendored Jazzy sources (third_party/), or set SIOC_LAUNCH_PATH')


DOMAIN = 232


def package_prefix(tmp_path):
    """A prefix where launch_ros finds sioc_ros: share (→ checkout), lib/sioc_ros/<exe>."""
    prefix = tmp_path / 'prefix'
    index = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
    index.mkdir(parents=True)
    (index / 'sioc_ros').touch()
    for name in ('config', 'launch'):
        (prefix / 'share' / 'sioc_ros' / name).parent.mkdir(parents=True, exist_ok=True)
        (prefix / 'share' / 'sioc_ros' / name).symlink_to(ROOT / name)
    lib = prefix / 'lib' / 'sioc_ros'
    lib.mkdir(parents=True)
    for exe, target in SCRIPTS.items():
        script = lib / exe
        script.write_text(f'#!/bin/sh\nexec {sys.executable} -m {target.split(":")[0]} "$@"\n')
        script.chmod(0o755)
    return prefix


def ros2_launch(tmp_path, file, *args):
    prefix = package_prefix(tmp_path)
    extra = {'PYTHONPATH': os.pathsep.join([str(LAUNCH_PATH), str(ROOT)]),
             'AMENT_PREFIX_PATH': os.pathsep.join([str(prefix), str(LAUNCH_PATH)])}
    return spawn([str(ROOT / 'test' / 'launch_runner.py'), str(ROOT / 'launch' / file), *args],
                 DOMAIN, tmp_path, env_extra=extra)


@pytest.mark.ros
@needs_launch
def test_estimator_launch_namespace_remaps_sim_time_and_ctrl_c(tmp_path):
    """estimator.launch.xml config:= namespace:= use_sim_time:= state:= control:=: the
    node in the namespace, on the remapped topics, with the config's parameters; Ctrl-C
    (SIGINT to launch, which forwards it to the node) ends it cleanly: exit 0, no
    traceback."""
    from rcl_interfaces.srv import GetParameters

    proc = ros2_launch(tmp_path, 'estimator.launch.xml', f'config:={CONFIG / "sim1.yaml"}',
                       'namespace:=robot1', 'use_sim_time:=true', 'state:=/arm/x',
                       'control:=/arm/u')
    ros = RosNode('launch_check', DOMAIN, tmp_path)
    try:
        assert ros.spin_until(lambda: ros.node.count_subscribers('/arm/x') >= 1
                              and ros.node.count_subscribers('/arm/u') >= 1, 60)
        assert ros.spin_until(lambda: ('sioc_estimator', '/robot1')
                              in ros.node.get_node_names_and_namespaces(), 30)
        client = ros.node.create_client(GetParameters, '/robot1/sioc_estimator/get_parameters')
        assert client.wait_for_service(timeout_sec=20)
        future = client.call_async(GetParameters.Request(names=['use_sim_time', 'system.A']))
        assert ros.spin_until(future.done, 10)
        sim_time, A = future.result().values
        proc.send_signal(signal.SIGINT)  # launch forwards it to the node
        rc, out, err = finish(proc, timeout=30, fail_on_hang=True)
    finally:
        ros.close()
        if proc.poll() is None:  # SIGINT first: a killed launch orphans its nodes
            finish(proc, signal.SIGINT, timeout=30)
    assert sim_time.bool_value is True
    assert list(A.double_array_value) == load_params(CONFIG / 'sim1.yaml')['system.A']
    text = out + err
    assert rc == 0, text
    assert 'Traceback' not in text, text
    assert 'process has finished cleanly' in text, text


@pytest.mark.ros
@needs_launch
def test_demo_launch_runs_with_the_configs_mode(tmp_path):
    """demo.launch.xml with its defaults: both nodes in /sioc_demo, stamped (the
    config's mode), estimating; Ctrl-C ends both cleanly."""
    from diagnostic_msgs.msg import DiagnosticArray

    proc = ros2_launch(tmp_path, 'demo.launch.xml', 'rate:=100.0')
    ros = RosNode('launch_demo_check', DOMAIN, tmp_path)
    got = []
    qos = latched_qos()
    ros.node.create_subscription(DiagnosticArray, '/sioc_demo/sioc_estimator/estimate',
                                 got.append, qos)
    try:
        assert ros.spin_until(lambda: got, 90)
        proc.send_signal(signal.SIGINT)
        rc, out, err = finish(proc, timeout=30, fail_on_hang=True)
    finally:
        ros.close()
        if proc.poll() is None:  # SIGINT first: a killed launch orphans its nodes
            finish(proc, signal.SIGINT, timeout=30)
    text = out + err
    assert rc == 0 and 'Traceback' not in text, text
    assert text.count('process has finished cleanly') == 2, text
    assert 'stamped input on /sioc_demo/state, /sioc_demo/control' in text
