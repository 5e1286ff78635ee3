"""The problem-file keys the ROS layer owns: node input, diagnostics and executor.

:data:`KEYS` is the core's :data:`sioc_core.schema.KEYS` plus :data:`NODE_KEYS`; every
``sioc_ros`` entry point (the nodes, the ``sioc`` CLI, bag estimation) validates problem
files with it, so a misspelt ``input.*`` key is refused everywhere.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from sioc_core import problem as core
from sioc_core.schema import KEYS as CORE_KEYS
from sioc_core.schema import Key

if TYPE_CHECKING:
    from collections.abc import Mapping
    from pathlib import Path

__all__ = ['KEYS', 'NODE_KEYS', 'load_problem', 'problem_from_params']


#: The node-only keys (the estimator node's input and diagnostics, its executor).
NODE_KEYS: dict[str, Key] = {k.name: k for k in [
    Key('input.mode', 'choice', 'stamped',
       'stamped: JointState on state and control, paired by header.stamp | joint_states: '
       'one JointState topic (joint_states) holding x and u, selected by joint name | '
       'array: Float64MultiArray in arrival order',
       choices=('stamped', 'joint_states', 'array')),
    Key('input.state_joints', 'strs', None,
       'joint_states (required) and stamped modes: the joints whose position (then '
       'velocity with input.velocity) form x, in this order; matched by name (joint_states '
       'with system.urdf: default the URDF joints)'),
    Key('input.control_joints', 'strs', None,
       'joint_states (required) and stamped modes: the joints whose effort forms u, in '
       'this order; matched by name (joint_states with system.urdf: default the URDF '
       'joints)'),
    Key('input.velocity', 'bool', False,
       'state = JointState position then velocity (n/2 each) instead of position only'),
    Key('input.slop', 'float', 0.0,
       'largest state/control stamp difference (s) still paired; 0: exact match', low=0.0),
    Key('input.buffer', 'int', 10,
       'unpaired messages kept per stream; older ones are dropped and counted', low=1,
       high=100_000),
    Key('input.max_age', 'float', 1.0,
       'an unpaired message this much (s) older than the newest stamp is dropped, counted',
       low=0.0, low_open=True),
    Key('input.period', 'float', None,
       'sampling period (s) for missing-step detection; default: learned from the stream',
       low=0.0, low_open=True),
    Key('input.gap_factor', 'float', 1.5,
       'a stamp gap above gap_factor periods is a missing step (new cycle)',
       low=1.0, low_open=True),
    Key('input.reliability', 'choice', 'best_effort',
       'input subscriptions: best_effort matches reliable and best-effort publishers; '
       'reliable gets retransmissions but never matches a best-effort publisher',
       choices=('best_effort', 'reliable')),
    Key('input.qos_depth', 'int', 100,
       'depth (KEEP_LAST) of the input subscriptions and of ~/intersection_dim', low=1,
       high=100_000),
    Key('node.allow_code', 'bool', False,
       'let system.model import and run its Python factory (the problem file then runs '
       'code; a params file can set this too: use system.model only with files you '
       'trust)'),
    Key('node.executor', 'choice', 'single',
       'estimator node executor: single (SingleThreadedExecutor: /diagnostics and ~/reset '
       'stay responsive under any input rate) | events (rclpy.experimental.EventsExecutor: '
       'less CPU per message, but a flood delays diagnostics and ~/reset by seconds; '
       'stamped and joint_states modes, array mode uses single) | multi (two callback '
       'groups on a two-thread executor); docs/nodes.md, Executor and overload',
       choices=('single', 'events', 'multi')),
    Key('system.urdf_topic', 'str', None,
       'nodes: read the URDF from this latched std_msgs/String topic (e.g. '
       '/robot_description, as robot_state_publisher publishes it) instead of system.urdf; '
       'the node waits for it at start'),
    Key('diagnostics.period', 'float', 1.0, 'seconds between /diagnostics messages',
       low=0.0, low_open=True),
    Key('diagnostics.warn_after', 'float', 10.0,
       'WARN when no identification for this long (s, steady clock)', low=0.0,
       low_open=True),
]}

#: Every key a ``sioc_ros`` problem file may hold.
KEYS: dict[str, Key] = {**CORE_KEYS, **NODE_KEYS}


def problem_from_params(flat: Mapping[str, Any], *, allow_code: bool = False) -> core.Problem:
    """:func:`sioc_core.problem.problem_from_params` with the node keys."""
    return core.problem_from_params(flat, KEYS, allow_code=allow_code)


def load_problem(path: str | Path, node_name: str | None = None, *,
                 allow_code: bool = False) -> core.Problem:
    """:func:`sioc_core.problem.load_problem` with the node keys."""
    return core.load_problem(path, node_name, KEYS, allow_code=allow_code)
