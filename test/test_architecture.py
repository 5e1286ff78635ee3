"""The architecture stays as documented: types, import graph, layers, the paper module.

- ``mypy --strict`` (configured in pyproject.toml) reports 0 errors on ``sioc_core`` and on
  ``sioc_ros``;
- no import cycle among ``sioc_core``'s modules, counting lazy and ``TYPE_CHECKING`` imports;
- no module imports another module's private (``_name``) attributes;
- only ``sioc_ros/nodes/`` imports rclpy or ROS message packages;
- the module that defines ``SIOC`` stays within 300 lines;
- every module of ``sioc_core`` and ``sioc_ros`` within 500 lines, every class within 300
  and every function within 80;
- one definition each of the shared pieces (central differences, the LQR gain, ...).
- the tests mirror the packages: ``test/core/`` for sioc_core, ``test/ros/`` for sioc_ros,
  only the repo-level checks directly in ``test/`` (test/README.md).
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ROS_MODULES = ('rclpy', 'std_msgs', 'sensor_msgs', 'diagnostic_msgs', 'std_srvs',
               'rosgraph_msgs', 'builtin_interfaces', 'rcl_interfaces', 'ament_index_python')


def _imports(path: Path) -> list[tuple[str, list[str]]]:
    """Every import of a file, at any depth: ``(module, [names])``."""
    package = '.'.join(path.relative_to(ROOT).with_suffix('').parts[:-1])
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
        if isinstance(node, ast.Import):
            out += [(alias.name, []) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            module = node.module or ''
            if node.level:  # relative import
                base = package.split('.')[:len(package.split('.')) - node.level + 1]
                module = '.'.join([*base, module] if module else base)
            out.append((module, [alias.name for alias in node.names]))
    return out


def _sources(*packages: str) -> list[Path]:
    return sorted(p for pkg in packages for p in (ROOT / pkg).rglob('*.py'))


def test_mypy_strict_on_both_packages_is_clean() -> None:
    # strict, on sioc_core and sioc_ros: pyproject.toml's [tool.mypy]
    proc = subprocess.run([sys.executable, '-m', 'mypy'], cwd=ROOT, capture_output=True,
                          text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    files = len(_sources('sioc_core', 'sioc_ros'))  # every module of both was checked
    assert f'Success: no issues found in {files} source files' in proc.stdout, proc.stdout


def test_sioc_core_has_no_import_cycle() -> None:
    graph: dict[str, set[str]] = {}
    for path in _sources('sioc_core'):
        parts = path.relative_to(ROOT).with_suffix('').parts
        name = '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)  # a package: its name
        deps = graph.setdefault(name, set())
        for module, names in _imports(path):
            if module.startswith('sioc_core'):  # from sioc_core[.pkg] import module / name
                deps.update(f'{module}.{n}' for n in names
                            if (ROOT / module.replace('.', '/') / f'{n}.py').exists()
                            or (ROOT / module.replace('.', '/') / n / '__init__.py').exists())
                deps.add(module)
    graph.pop('sioc_core', None)  # the top-level re-exports
    for deps in graph.values():
        deps.discard('sioc_core')
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for dep in sorted(graph.get(node, ())):
            if state.get(dep) == 1:
                cycle = [*stack[stack.index(dep):], dep]
                raise AssertionError('import cycle: ' + ' -> '.join(cycle))
            if dep not in state:
                visit(dep)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node)


def test_no_module_imports_private_names_of_another() -> None:
    bad = [f'{path.relative_to(ROOT)}: from {module} import {name}'
           for path in _sources('sioc_core', 'sioc_ros')
           for module, names in _imports(path) if module.startswith(('sioc_core', 'sioc_ros'))
           for name in names if name.startswith('_') and not name.startswith('__')]
    assert not bad, bad


def test_only_the_nodes_layer_imports_ros() -> None:
    bad = [f'{path.relative_to(ROOT)}: {module}'
           for path in _sources('sioc_core', 'sioc_ros')
           if 'nodes' not in path.relative_to(ROOT).parts
           for module, _names in _imports(path) if module.split('.')[0] in ROS_MODULES]
    assert not bad, bad


def test_the_paper_module_is_short() -> None:
    lines = (ROOT / 'sioc_core' / 'sioc.py').read_text(encoding='utf-8').splitlines()
    assert len(lines) <= 300
    assert any(line.startswith('class SIOC(') for line in lines)
    tagged: set[int] = set()
    for first, last in re.findall(r'eqs?\. \(?(\d+)\)?(?:\s*-\s*\(?(\d+)\)?)?', '\n'.join(lines)):
        tagged.update(range(int(first), int(last or first) + 1))
    assert set(range(7, 19)) <= tagged, sorted(set(range(7, 19)) - tagged)


# ------------------------------------------------------------------ sizes (issue 20)
#: Every module of the two packages is held to these limits (lines, counted from a
#: definition's ``def``/``class`` line to its last line; decorators excluded).
MODULE_LINES, CLASS_LINES, FUNCTION_LINES = 500, 300, 80


def _over_limits(text: str) -> dict[str, str]:
    """``{unit: why}`` for a module's source over a limit: ``''`` the module itself, else the
    qualified name of a class or function (``Class.method``, ``function.inner``)."""
    lines = len(text.splitlines())
    out = {} if lines <= MODULE_LINES else {'': f'{lines} lines > {MODULE_LINES}'}

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
                name = f'{prefix}{child.name}'
                limit = CLASS_LINES if isinstance(child, ast.ClassDef) else FUNCTION_LINES
                size = (child.end_lineno or child.lineno) - child.lineno + 1
                if size > limit:
                    out[name] = f'{size} lines > {limit}'
                visit(child, f'{name}.')
            else:
                visit(child, prefix)

    visit(ast.parse(text), '')
    return out


def test_every_module_keeps_to_the_size_limits() -> None:
    over = {}
    for path in _sources('sioc_core', 'sioc_ros'):
        where = str(path.relative_to(ROOT))
        for unit, why in _over_limits(path.read_text(encoding='utf-8')).items():
            over[f'{where}:{unit}' if unit else where] = why
    assert not over, f'over the size limits: {sorted(f"{u}: {w}" for u, w in over.items())}'


def test_the_size_check_counts_lines_as_documented() -> None:
    def function(name: str, lines: int, indent: str = '') -> str:  # ``lines`` in all
        body = ''.join(f'{indent}    x{i} = {i}\n' for i in range(lines - 1))
        return f'{indent}@staticmethod\n{indent}def {name}() -> None:\n{body}'

    method = function('long', FUNCTION_LINES + 1, '    ')
    source = f'class Big:\n{method}\n' + function('short', FUNCTION_LINES)
    source += 'x = 0\n' * (MODULE_LINES - len(source.splitlines()))  # exactly at the limit
    assert _over_limits(source) == {'Big.long': f'{FUNCTION_LINES + 1} lines > {FUNCTION_LINES}'}
    assert set(_over_limits(source + 'x = 1\n')) == {'', 'Big.long'}
    big = 'class Huge:\n' + ''.join(f'    x{i} = {i}\n' for i in range(CLASS_LINES))
    assert set(_over_limits(big)) == {'Huge'}


# ------------------------------------------------------------------ one of each (issue 20)
#: ``(what, the one module allowed, pattern)``: the pattern marks a definition of it.
ONE_OF_EACH = [
    ('a central difference', 'sioc_core/differences.py',
     r'/\s*\(\s*2(?:\.0)?\s*\*\s*\w+\s*\)'),
    ('the LQR gain (a Riccati solve)', 'sioc_core/lqr.py',
     r'solve_discrete_are\s*\(|\bdlqr\s*\(|import control\b'),
    ('a test of u against the bounds', 'sioc_core/constraints.py',
     r'u_min\s*\+|u_max\s*-'),
    ('the active-control margin (from the box tolerance)', 'sioc_core/active.py',
     r'box\.tolerance'),
    ('a check of the normalisation index', 'sioc_core/constraints.py',
     r'index\s*(?:<|>=)\s*(?:model\.)?n_f\b'),
    ('a check of the noise stds', 'sioc_core/noise_model.py',
     r'positive finite number or|positive finite stds|sigma_x and sigma_u must'),
]


def _code(path: Path) -> str:
    """The source without docstrings and comments (definitions, not their descriptions)."""
    tree = ast.parse(path.read_text(encoding='utf-8'))
    for node in ast.walk(tree):
        body = getattr(node, 'body', None)
        if (isinstance(body, list) and body and isinstance(body[0], ast.Expr)
                and isinstance(body[0].value, ast.Constant)
                and isinstance(body[0].value.value, str)):
            body[0] = ast.Pass()
    return ast.unparse(tree)


@pytest.mark.parametrize(('what', 'home', 'pattern'), ONE_OF_EACH,
                         ids=[w for w, _h, _p in ONE_OF_EACH])
def test_each_shared_definition_exists_once(what: str, home: str, pattern: str) -> None:
    found = sorted(str(p.relative_to(ROOT)) for p in _sources('sioc_core', 'sioc_ros')
                   if re.search(pattern, _code(p)))
    assert found == [home], f'{what}: defined in {found}, expected only in {home}'


def test_one_hamiltonian_hessian() -> None:
    found = sorted(f'{p.relative_to(ROOT)}:{node.name}'
                   for p in _sources('sioc_core', 'sioc_ros')
                   for node in ast.walk(ast.parse(p.read_text(encoding='utf-8')))
                   if isinstance(node, ast.FunctionDef) and 'hessian' in node.name.lower()
                   and not p.match('sioc_core/hamiltonian.py'))
    assert not found, found


# ------------------------------------------------------------------ the test tree (issue 20)
#: The repo-level checks (package.xml, launch/, docs, scripts, the colcon build, the
#: architecture): the only test files directly in test/. Any other test file lives under
#: the tree that mirrors the packages (test/README.md).
REPO_LEVEL = {'test_architecture.py', 'test_colcon.py', 'test_docs.py', 'test_env.py',
              'test_launch.py', 'test_package_xml.py'}
#: test/<top> → the package it mirrors; a directory below mirrors the subpackage of the
#: same path (test/core/noisy/ → sioc_core/noisy/) unless it is named in TEST_HOMES.
MIRRORS = {'core': 'sioc_core', 'ros': 'sioc_ros'}
#: test directories whose package is not at the same path: the bag tests gather
#: sioc_ros.pipeline.bag with the bag nodes and ``sioc bag`` (test/README.md).
TEST_HOMES = {'ros/bag': 'sioc_ros/pipeline/bag'}


def test_the_tests_mirror_the_packages() -> None:
    test = ROOT / 'test'
    flat = sorted(p.name for p in test.glob('test_*.py'))
    assert flat == sorted(REPO_LEVEL), (
        f'test files directly in test/ other than the repo-level checks: '
        f'{sorted(set(flat) - REPO_LEVEL)}; move them under test/core or test/ros '
        f'(test/README.md), or list a removed one: {sorted(REPO_LEVEL - set(flat))}')
    wrong = []
    for path in sorted(test.rglob('test_*.py')):
        where = path.parent.relative_to(test)
        if not where.parts:
            continue
        home = TEST_HOMES.get(where.as_posix())
        if where.parts[0] in MIRRORS and home is None:
            home = '/'.join([MIRRORS[where.parts[0]], *where.parts[1:]])
        packages = [test.joinpath(*where.parts[:i]) for i in range(1, len(where.parts) + 1)]
        if (home is None or not (ROOT / home / '__init__.py').is_file()
                or not all((d / '__init__.py').is_file() for d in packages)):
            wrong.append(str(path.relative_to(ROOT)))
    assert not wrong, (f'test files outside the mirrored tree (each directory a package '
                       f'with __init__.py, mirroring one of sioc_core/sioc_ros): {wrong}')
