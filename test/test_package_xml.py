"""package.xml declares every third-party module that sioc_core, sioc_ros and the tests import.

The imports are read from the sources with ``ast``: top-level and function-level imports,
and ``import_module('name')``-style calls with a literal name (not code inside strings).
A module is a ROS package when the installed ROS knows it (its ament index: this venv's
``share/``, ``AMENT_PREFIX_PATH``); its dependency is then the package of that name. Any
other module needs its rosdep key in ``MODULE_KEY`` (checked in ros/rosdistro, see
package.xml's header) or, where rosdistro has no key, ``None`` and a comment in
package.xml that names it.
"""

from __future__ import annotations

import ast
import os
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from helpers_nodes import ROOT

PACKAGE_XML = ROOT / 'package.xml'
SOURCES = ('sioc_core', 'sioc_ros', 'test')
RUNTIME = ('sioc_core', 'sioc_ros')
RUN_TAGS = {'depend', 'exec_depend'}
TEST_TAGS = RUN_TAGS | {'test_depend'}

#: module → rosdep key (ros/rosdistro rosdep/python.yaml), or None: no key exists.
MODULE_KEY: dict[str, str | None] = {
    'numpy': 'python3-numpy',
    'scipy': 'python3-scipy',
    'yaml': 'python3-yaml',
    'matplotlib': 'python3-matplotlib',
    'tqdm': 'python3-tqdm',
    'control': 'python-control-pip',
    'rosbags': 'python3-rosbags-pip',
    'pytest': 'python3-pytest',
    'hypothesis': 'python3-hypothesis',
    'mypy': 'python3-mypy',
    # released Jazzy packages (jazzy/distribution.yaml); from PyPI as pin / crocoddyl
    'pinocchio': 'pinocchio',
    'crocoddyl': 'crocoddyl',
    'example_robot_data': None,
    # the fleet extra (sioc fleet): no rosdep keys exist
    'dask': None,
    'distributed': None,
    'pyarrow': None,
    # a Jazzy release (ros2/launch), not on PyPI as a ROS wheel: test/launch_runner.py
    'launch': 'launch',
}
#: declared keys that are no ROS package installed here: verified rosdep keys or Jazzy
#: releases not on PyPI as ROS wheels (launch, ros2cli).
VERIFIED_KEYS = {key for key in MODULE_KEY.values() if key} | {
    'python3-colcon-common-extensions', 'launch_ros', 'launch_xml', 'ros2launch'}


def ament_packages() -> set[str]:
    """Names of the ROS packages in the ament index of this environment."""
    prefixes = [Path(sys.prefix)]
    prefixes += [Path(p) for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    names = set()
    for prefix in prefixes:
        index = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
        if index.is_dir():
            names |= {p.name for p in index.iterdir()}
    return names


def local_modules() -> set[str]:
    """This repository's own top-level modules (the packages, the test helpers and the
    test packages such as ``core`` and ``ros``, test/README.md)."""
    names = {'sioc_core', 'sioc_ros'}
    names |= {p.stem for p in (ROOT / 'test').glob('*.py')}
    names |= {p.parent.name for p in (ROOT / 'test').glob('*/__init__.py')}
    return names


def dynamic_import(node: ast.AST) -> str | None:
    """The module of ``import_module('m')``, ``__import__('m')`` or a helper
    ``_import('m')`` / ``optional_module('m', ...)``."""
    if not isinstance(node, ast.Call) or not node.args:
        return None
    func = node.func
    name = func.id if isinstance(func, ast.Name) else getattr(func, 'attr', '')
    arg = node.args[0]
    if (name in ('import_module', '__import__', 'optional_module')
            or name.endswith('_import')) and isinstance(
            arg, ast.Constant) and isinstance(arg.value, str):
        return arg.value
    return None


def imports(paths) -> dict[str, set[str]]:
    """``{top-level module: files importing it}`` for the third-party imports of paths."""
    found: dict[str, set[str]] = {}
    skip = set(sys.stdlib_module_names) | local_modules() | {'__future__'}
    for path in paths:
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            elif (dynamic := dynamic_import(node)) is not None:
                names = [dynamic]
            else:
                continue
            for name in names:
                top = name.split('.')[0]
                if top not in skip:
                    found.setdefault(top, set()).add(str(path.relative_to(ROOT)))
    return found


def declared() -> dict[str, set[str]]:
    """``{dependency: tags}`` of package.xml."""
    root = ET.parse(PACKAGE_XML).getroot()  # noqa: S314 (our own file)
    assert root.tag == 'package' and root.get('format') == '3'
    deps: dict[str, set[str]] = {}
    for elem in root:
        if isinstance(elem.tag, str) and elem.tag.endswith('depend'):
            deps.setdefault((elem.text or '').strip(), set()).add(elem.tag)
    return deps


def says_no_key(module: str) -> bool:
    """Whether one comment of package.xml names ``module`` and says it has no rosdep key."""
    return any(module in text and 'no rosdep key' in text
               for text in re.findall(r'<!--(.*?)-->', PACKAGE_XML.read_text(), re.DOTALL))


def sources(dirs):
    return [p for d in dirs for p in sorted((ROOT / d).rglob('*.py'))]


RUNTIME_IMPORTS = imports(sources(RUNTIME))
ALL_IMPORTS = imports(sources(SOURCES))
ROS_PACKAGES = ament_packages()


def test_the_scan_sees_the_imports():
    """The scan finds what the code is known to import (also imports inside functions)."""
    assert {'numpy', 'scipy', 'yaml', 'rclpy', 'rosbags', 'std_msgs',
            'rcl_interfaces'} <= set(RUNTIME_IMPORTS)
    assert {'pinocchio', 'crocoddyl', 'example_robot_data'} <= set(RUNTIME_IMPORTS)  # lazy
    assert {'pytest', 'hypothesis', 'control'} <= set(ALL_IMPORTS) - set(RUNTIME_IMPORTS)
    assert not {'os', 'sys', 'sioc_core', 'helpers_nodes', '__future__'} & set(ALL_IMPORTS)
    assert {'rclpy', 'std_msgs', 'rcl_interfaces'} <= ROS_PACKAGES  # the index is found


@pytest.mark.parametrize('module', sorted(ALL_IMPORTS))
def test_every_imported_module_is_declared(module):
    deps = declared()
    users = ', '.join(sorted(ALL_IMPORTS[module]))
    tags = RUN_TAGS if module in RUNTIME_IMPORTS else TEST_TAGS
    if module in ROS_PACKAGES:
        key = module
    else:
        assert module in MODULE_KEY, (
            f'{module} (imported by {users}) is neither a ROS package nor in MODULE_KEY: '
            'add its rosdep key from ros/rosdistro rosdep/*.yaml, or None, and declare it')
        key = MODULE_KEY[module]
    if key is None:
        assert says_no_key(module), f'package.xml must say that {module} has no rosdep key'
        return
    tag = 'exec_depend' if module in RUNTIME_IMPORTS else 'test_depend'
    assert key in deps, f'package.xml lacks <{tag}>{key}</{tag}> ({users})'
    assert deps[key] & tags, f'{key}: declared as {deps[key]}, needed as one of {tags}'


def test_declared_dependencies_are_known():
    """Each declared dependency is an installed ROS package or a key checked in rosdistro."""
    unknown = set(declared()) - ROS_PACKAGES - VERIFIED_KEYS
    assert not unknown, f'unverified keys in package.xml: {sorted(unknown)}'


def test_missing_keys_are_commented():
    for module, key in MODULE_KEY.items():
        if key is None:
            assert says_no_key(module), module
