"""launch/demo.launch.xml names only executables, parameters and files that exist.

``ros2 launch`` (launch_ros) is not installable here; this reads the XML as the
frontend would: ``$(var NAME)`` from the ``<arg>`` defaults, ``$(find-pkg-share
sioc_ros)`` as the package's share directory (whose files come from setup.py's
``data_files``, mapped back to the checkout), ``<param from=FILE>`` then ``<param
name= value=>`` overrides (values parsed as YAML, as launch_ros does).
"""

from __future__ import annotations

import importlib
import os
import re
import runpy
import xml.etree.ElementTree as ET
from unittest import mock

import pytest
import yaml
from helpers_nodes import ROOT

from sioc_core.schema import load_params
from sioc_ros.pipeline.params import KEYS, problem_from_params

LAUNCH = ROOT / 'launch' / 'demo.launch.xml'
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


@pytest.fixture(scope='module')
def launch():
    root = ET.parse(LAUNCH).getroot()  # noqa: S314 - our own file
    assert root.tag == 'launch'
    args = {a.get('name'): a.get('default') for a in root.iter('arg')}
    return root, args


def test_launch_file_is_installed():
    assert SHARE['share/sioc_ros/launch/demo.launch.xml'] == LAUNCH
    assert SHARE['share/sioc_ros/config/demo.yaml'] == ROOT / 'config' / 'demo.yaml'


def test_nodes_name_existing_executables(launch):
    root, _ = launch
    nodes = list(root.iter('node'))
    assert {(n.get('pkg'), n.get('exec'), n.get('name')) for n in nodes} == {
        ('sioc_ros', 'estimator', 'sioc_estimator'), ('sioc_ros', 'demo_lqr', 'demo_lqr')}
    for node in nodes:
        target = SCRIPTS[node.get('exec')]  # a console script of setup.py
        module, func = target.split(':')
        mod = importlib.import_module(module)
        assert callable(getattr(mod, func))
        assert mod.NODE_NAME == node.get('name')  # the name the node gives itself


def test_params_exist_and_validate(launch):
    root, args = launch
    for node in root.iter('node'):
        flat = {}
        for param in node.iter('param'):
            if param.get('from') is not None:
                path = share_file(resolve(param.get('from'), args))
                assert path.is_file()
                flat.update(load_params(path, node.get('name')))
            else:
                name = param.get('name')
                assert name in KEYS, f'{name} is not a problem-file key'
                flat[name] = yaml.safe_load(resolve(param.get('value'), args))
        problem = problem_from_params(flat)  # every value valid for the node
        if node.get('exec') == 'demo_lqr':
            assert problem.linear is not None
            problem.demo()
        assert problem.params['input.mode'] == args['input_mode']


def test_every_arg_is_used_and_every_var_declared(launch):
    root, args = launch
    text = LAUNCH.read_text()
    used = {m.group(2).strip() for m in SUBST.finditer(text) if m.group(1) == 'var'}
    assert used == set(args)
    assert all(a.get('default') is not None for a in root.iter('arg'))
    assert args['input_mode'] in KEYS['input.mode'].choices
