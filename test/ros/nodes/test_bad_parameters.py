"""Bad configuration at the nodes: refused at start, the parameter named.

The same sweep as ``test/ros/pipeline/test_params_bad_values.py`` (every key of ``KEYS``,
wrong type, length, range, non-finite), applied to the estimator node and the demo publisher as
rclpy parameter overrides in this process (one context, domain 161), then as real
processes started with ``--params-file`` / ``-p`` (domains 162-163): exit code 2,
the key in the log, no traceback. Needs the network rule (``scripts/test.sh``).
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path
from typing import Any

import pytest
from helpers_nodes import finish, node_cmd, spawn

from ros.pipeline.test_params_bad_values import (
    CASES,
    MODEL_KEYS,
    RELATED,
    base_params,
    write_params,
)
from sioc_core.errors import ConfigError

pytestmark = pytest.mark.ros

DOMAIN_INPROC, DOMAIN_EST, DOMAIN_DEMO = 161, 162, 163
#: keys the estimator node does not use (like ``sioc estimate``): their length is the demo's
DEMO_ONLY = ('demo.q_true', 'demo.x0')


def _representable(value: Any) -> bool:
    """Values an rclpy ``Parameter`` can hold (no maps, no empty or mixed lists)."""
    if isinstance(value, dict):
        return False
    if isinstance(value, list):
        return bool(value) and len({type(v) for v in value}) == 1
    return True


def _overrides(flat: dict[str, Any]) -> list[Any]:
    from rclpy.parameter import Parameter

    return [Parameter(k, value=v) for k, v in flat.items()]


@pytest.fixture(scope='module')
def context(tmp_path_factory: pytest.TempPathFactory) -> Any:
    import rclpy

    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_LOG_DIR', str(tmp_path_factory.mktemp('roslog')))
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_INPROC)
    yield ctx
    rclpy.try_shutdown(context=ctx)


INPROC = [c for c in CASES if _representable(c[2])]


@pytest.mark.parametrize('node', ['estimator', 'demo'])
def test_nodes_refuse_every_bad_value_naming_the_parameter(context: Any, node: str) -> None:
    """One node construction per case; each must raise ConfigError naming the key."""
    from sioc_ros.nodes.demo_lqr import DemoLqrNode
    from sioc_ros.nodes.estimator import EstimatorNode

    cls = EstimatorNode if node == 'estimator' else DemoLqrNode
    refused, failures = 0, []
    for key, what, value in INPROC:
        if node == 'demo' and key in MODEL_KEYS:
            continue  # the demo publisher needs a linear system (its own check)
        if node == 'estimator' and key in DEMO_ONLY and what.startswith('too'):
            continue  # lengths of the demo's vectors: checked by their user, the demo
        flat = base_params(key)
        flat[key] = value
        try:
            made = cls(context=context, parameter_overrides=_overrides(flat))
        except ConfigError as exc:
            named = (key, *RELATED.get(key, ()))
            if not any(k in str(exc) for k in named):
                failures.append(f'{key} ({what}): message names another key: {exc}')
            refused += 1
            continue
        made.destroy_node()
        failures.append(f'{key} = {value!r} ({what}) accepted by the {node} node')
    assert not failures, '\n'.join(failures)
    assert refused > 200


def test_good_base_parameters_start_both_nodes(context: Any) -> None:
    from sioc_ros.nodes.demo_lqr import DemoLqrNode
    from sioc_ros.nodes.estimator import EstimatorNode

    for cls in (EstimatorNode, DemoLqrNode):
        made = cls(context=context, parameter_overrides=_overrides(base_params('system.A')))
        made.destroy_node()


PROCESS_CASES = [  # (id, file flat edits or raw bytes, extra args, key expected in the log)
    ('str-for-int', {'system.n': 'seven'}, (), 'system.n'),
    ('nan-in-list', {'system.A': [1.0, float('nan')] + [0.0] * 7}, (), 'system.A[1]'),
    ('mixed-list', {'demo.x0': [1.0, 'a', 2.0]}, (), 'demo.x0[1]'),
    ('empty-list', {'demo.q_true': []}, (), 'demo.q_true'),
    ('out-of-range', {'estimator.gap_min': 0.5}, (), 'estimator.gap_min'),
    ('inf', {'input.max_age': float('inf')}, (), 'input.max_age'),
    ('wrong-length', {'system.B': [1.0, 2.0]}, (), 'system.B'),
    ('unknown-key', {'estimator.gapmin': 1e3}, (), 'estimator.gapmin'),
    ('override', {}, ('-p', 'input.buffer:=0'), 'input.buffer'),
    ('override-type', {}, ('-p', 'demo.rate:=fast'), 'demo.rate'),
    ('malformed', b'/**:\n  ros__parameters: {system: {n: 3\n', (), 'malformed YAML'),
    ('missing-file', None, (), 'cannot read the file'),
]


@pytest.mark.parametrize(('module', 'domain'), [('nodes.estimator', DOMAIN_EST),
                                                ('nodes.demo_lqr', DOMAIN_DEMO)])
def test_node_processes_exit_2_naming_the_parameter(tmp_path: Path, module: str,
                                                     domain: int) -> None:
    procs = []
    for case_id, edits, extra, _key in PROCESS_CASES:
        path = tmp_path / f'{case_id}.yaml'
        if isinstance(edits, bytes):
            path.write_bytes(edits)
        elif isinstance(edits, dict):
            flat = base_params('system.A')
            flat.update(edits)
            write_params(path, flat)
        procs.append(spawn(node_cmd(module, path, *extra), domain, tmp_path))
    failures = []
    for (case_id, _edits, _extra, key), proc in zip(PROCESS_CASES, procs, strict=True):
        try:
            rc, out, err = finish(proc, timeout=60)
        except subprocess.TimeoutExpired:  # pragma: no cover - finish kills on timeout
            rc, out, err = -1, '', 'timeout'
        log = out + err
        if rc != 2 or key not in log or 'Traceback' in log:
            failures.append(f'{module} {case_id}: rc={rc}, expected 2 naming {key!r}:\n{log}')
    assert not failures, '\n\n'.join(failures)
