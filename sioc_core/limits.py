"""Limits on what a problem file may hold: its size, YAML nesting and aliases, step counts.

A problem file comes from a user, or from anywhere: reading one must end within seconds
and a bounded amount of memory, with a :class:`~sioc_core.errors.ConfigError` naming the
file or the key, never a traceback (``RecursionError``, ``MemoryError``) or a hang.
:func:`read_yaml` is the one reader of problem files (the CLI through
:func:`sioc_core.schema.load_params`; the nodes check every ``--params-file`` with it
before rcl parses them).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from sioc_core.errors import ConfigError

__all__ = ['MAX_ALIASES', 'MAX_DEPTH', 'MAX_FILE_BYTES', 'MAX_NODES', 'MAX_STEPS',
           'MAX_VALUES', 'read_yaml']

#: Upper bound of every key that sizes an array by a count of steps (``demo.steps``,
#: ``estimator.window``, ...): 10^6 steps of a 100-dimensional system are 800 MB.
#: :func:`sioc_core.problem.problem_from_params` also bounds steps x (n + m).
MAX_STEPS = 1_000_000

#: Most values (steps x (n + m)) a generated trajectory may hold: 2^24 doubles, 128 MiB.
MAX_VALUES = 2**24

#: Largest problem file read (bytes). A problem file holds a model and a few sections;
#: a larger one (or a device such as ``/dev/zero``) is refused before it is parsed.
MAX_FILE_BYTES = 4 * 1024 * 1024

#: Deepest nesting of YAML collections. A problem file needs 5 levels (``/**``,
#: ``ros__parameters``, a section, a sub-section, a list); deeper ones would exhaust
#: Python's recursion (500 levels gave ``RecursionError``).
MAX_DEPTH = 32

#: Most YAML nodes a file may expand to once its aliases are followed. Anchors share
#: one object, but every consumer (flattening, validation, messages) walks the
#: expansion, which grows exponentially with nested aliases (a 1.3 KB "billion laughs"
#: file expands to ~10^9 nodes); the largest legitimate file, a 4 MB one without
#: aliases, has a few hundred thousand.
MAX_NODES = 1_000_000

#: Most aliases (``*name``) in one file.
MAX_ALIASES = 1000


class _BoundedLoader(yaml.SafeLoader):  # type: ignore[misc]  # (yaml is untyped)
    """``yaml.SafeLoader`` that refuses deep nesting and alias bombs while composing."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0
        self._aliases = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > MAX_ALIASES:
                raise _LimitError(f'more than {MAX_ALIASES} YAML aliases',
                                  self.peek_event().start_mark)
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                raise _LimitError(f'YAML nested deeper than {MAX_DEPTH} levels',
                                  self.peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


class _LimitError(yaml.YAMLError):  # type: ignore[misc]
    def __init__(self, problem: str, mark: Any) -> None:
        super().__init__(problem)
        self.problem, self.problem_mark = problem, mark


def _expanded_size(root: yaml.Node) -> int:
    """Nodes of ``root`` with every alias followed (memoised: linear in the distinct nodes)."""
    sizes: dict[int, int] = {}
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, done = stack.pop()
        if id(node) in sizes:
            continue
        children: list[yaml.Node] = []
        if isinstance(node, yaml.SequenceNode):
            children = list(node.value)
        elif isinstance(node, yaml.MappingNode):
            children = [item for pair in node.value for item in pair]
        if done or not children:
            sizes[id(node)] = 1 + sum(sizes[id(c)] for c in children)
            if sizes[id(node)] > MAX_NODES:
                return sizes[id(node)]
            continue
        stack.append((node, True))
        stack.extend((c, False) for c in children if id(c) not in sizes)
    return sizes[id(root)]


def read_yaml(path: str | Path) -> Any:
    """The YAML document of ``path``, read within the problem-file limits.

    The limits are :data:`MAX_FILE_BYTES`, :data:`MAX_DEPTH`, :data:`MAX_ALIASES` and
    :data:`MAX_NODES`; loading is safe (no Python objects).

    Raises
    ------
    ConfigError
        Unreadable, too large, not UTF-8, malformed or beyond a limit; the key named is
        the file path.
    """
    where = str(path)
    try:
        with Path(path).open('rb') as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ConfigError(where, f'cannot read the file ({exc.strerror or exc})') from None
    if len(raw) > MAX_FILE_BYTES:
        raise ConfigError(where, f'larger than {MAX_FILE_BYTES // (1024 * 1024)} MiB, the '
                                 'limit of a problem file') from None
    try:
        text = raw.decode('utf-8-sig')
    except UnicodeDecodeError as exc:  # a binary or non-UTF-8 file
        raise ConfigError(where, f'not a UTF-8 text file (byte {exc.start})') from None
    loader = _BoundedLoader(text)
    try:
        root = loader.get_single_node()
        if root is not None and _expanded_size(root) > MAX_NODES:
            raise ConfigError(where, f'its YAML aliases expand to more than {MAX_NODES} '
                                     'nodes (an alias bomb?)')
        return None if root is None else loader.construct_document(root)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        at = f' at line {mark.line + 1}' if mark is not None else ''
        what = 'refused' if isinstance(exc, _LimitError) else 'malformed YAML'
        raise ConfigError(where, f'{what}{at}: {getattr(exc, "problem", exc)}') from None
    finally:
        loader.dispose()
