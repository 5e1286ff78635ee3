"""The estimator's stamped estimate message, and the latched text a node waits for.

``~/estimate`` (``diagnostic_msgs/DiagnosticArray``, transient-local, one per
identification) carries together what ``~/weights``, ``~/weights_std``,
``~/weights_covariance`` and ``~/intersection_dim`` publish apart: ``header.stamp`` is
the stamp of the pair that gave the estimate, and its one status
(``<node FQN>: estimate``, level OK when certified, else WARN) holds the key/values

``step``, ``dim``, ``certified`` (true/false), ``error_bound``, ``stats.<name>`` per
statistic of the method (``Estimate.stats``, docs/comparison.md), ``labels``
(space-separated, the order of every list), ``q.<label>`` per weight, ``std.<label>``
per weight and ``covariance`` (n_f² numbers, row-major, space-separated) when the
estimator gives an uncertainty, and ``reason``.

A custom interface package would type these fields, but it is an ``ament_cmake``
package built by rosidl with CMake and a C compiler and installed as compiled type
support: it cannot be a part of this ``ament_python`` package, nor be installed by
``pip`` alone, and every consumer (plot tools, bag readers) would need its definition.
A standard type reaches all of them; docs/nodes.md says so.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from sioc_core.errors import ConfigError

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    from rclpy.clock import TimeJump
    from rclpy.node import Node
    from rclpy.publisher import Publisher
    from rclpy.service import Service
    from rclpy.subscription import Subscription
    from rclpy.timer import Timer
    from rclpy.topic_endpoint_info import TopicEndpointInfo

    from sioc_core.records import Estimate
    from sioc_ros.pipeline.live import LiveEstimator

__all__ = ['check_types', 'clock_jumped', 'destroy_entities', 'estimate_message',
           'read_estimate', 'type_name', 'urdf_file', 'wait_for_string',
           'wrong_type_publishers']

#: Diagnostic levels (the byte values of ``diagnostic_msgs/DiagnosticStatus``).
_OK, _WARN = b'\x00', b'\x01'


def _num(value: float | None) -> str:
    return '' if value is None else f'{float(value):.17g}'


def estimate_message(est: Estimate, stamp: int, labels: Sequence[str], fqn: str,
                     size: int) -> DiagnosticArray:
    """The ``~/estimate`` message of an identification (module docstring).

    ``stamp`` is the pair's stamp (ns); ``size`` is ``N = n + n_f`` (the dim published
    when the cycle holds no constraint, as ``~/intersection_dim``).
    """
    weights = [] if est.weights is None else [float(v) for v in est.weights]
    values = [('step', str(est.step)), ('dim', str(size if est.dim is None else est.dim)),
              ('certified', 'true' if est.certified else 'false'),
              ('error_bound', _num(est.error_bound))]
    values += [(f'stats.{name}', _num(v)) for name, v in (est.stats or {}).items()]
    values.append(('labels', ' '.join(labels)))
    values += [(f'q.{label}', _num(w)) for label, w in zip(labels, weights, strict=False)]
    if est.std is not None:
        values += [(f'std.{label}', _num(s)) for label, s in zip(labels, est.std,
                                                                   strict=False)]
    if est.covariance is not None:
        values.append(('covariance', ' '.join(_num(c) for c in est.covariance.reshape(-1))))
    values.append(('reason', est.reason))
    msg = DiagnosticArray()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp), 1_000_000_000)
    msg.status = [DiagnosticStatus(
        level=_OK if est.certified else _WARN, name=f'{fqn}: estimate', hardware_id=fqn,
        message='certified' if est.certified else f'not certified: {est.reason}',
        values=[KeyValue(key=k, value=v) for k, v in values])]
    return msg


def read_estimate(msg: DiagnosticArray) -> dict[str, Any]:
    """An ``~/estimate`` message back as numbers.

    Keys: ``stamp`` (ns), ``step``, ``dim``, ``certified``, ``labels``, ``weights``,
    ``std`` and ``covariance`` (lists, ``None`` when absent), ``error_bound``, ``stats``
    (name → value, ``None`` when absent), ``reason``.
    """
    kv = {v.key: v.value for v in msg.status[0].values}
    labels = kv['labels'].split()

    def numbers(prefix: str) -> list[float] | None:
        if f'{prefix}{labels[0]}' not in kv:
            return None
        return [float(kv[f'{prefix}{label}']) for label in labels]

    cov = kv.get('covariance')
    n = len(labels)
    return {
        'stamp': msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
        'step': int(kv['step']), 'dim': int(kv['dim']), 'certified': kv['certified'] == 'true',
        'labels': labels, 'weights': numbers('q.'), 'std': numbers('std.'),
        'covariance': (None if cov is None else
                       [[float(v) for v in cov.split()[i * n:(i + 1) * n]] for i in range(n)]),
        'error_bound': float(kv['error_bound']) if kv['error_bound'] else None,
        'stats': {k[len('stats.'):]: float(v) for k, v in kv.items()
                  if k.startswith('stats.')} or None,
        'reason': kv['reason']}


#: Seconds between two "still waiting" log lines of :func:`wait_for_string`.
WAIT_LOG_EVERY = 5.0


def wait_for_string(node: Node, topic: str, stopped: Callable[[], bool]) -> str:
    """The latched ``std_msgs/String`` on ``topic``, waiting for it.

    As robot_state_publisher's ``/robot_description``: reliable, transient-local.
    The subscription is transient-local, so a publisher that started first is heard;
    one that starts later is waited for, logging every :data:`WAIT_LOG_EVERY` s.
    ``stopped()`` true (SIGINT / SIGTERM) ends the wait with ``KeyboardInterrupt``.
    """
    from rclpy.executors import SingleThreadedExecutor  # noqa: PLC0415
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: PLC0415
    from std_msgs.msg import String  # noqa: PLC0415

    got: list[str] = []
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    def heard(msg: String) -> None:
        got.append(msg.data)

    sub = node.create_subscription(String, topic, heard, qos)
    name = sub.topic_name
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    said = time.monotonic()
    node.get_logger().info(f'waiting for the URDF on {name}')
    try:
        while not got:
            if stopped():
                raise KeyboardInterrupt
            executor.spin_once(timeout_sec=0.1)
            if time.monotonic() - said > WAIT_LOG_EVERY:
                said = time.monotonic()
                node.get_logger().info(f'still waiting for the URDF on {name}')
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=0)
        node.destroy_subscription(sub)
    node.get_logger().info(f'URDF from {name}: {len(got[-1])} characters')
    return got[-1]


def urdf_file(text: str, topic: str) -> str:
    """Write a received URDF to a file of its own (the model loader reads files).

    The file lives in a fresh temporary directory for the node's lifetime.
    """
    if '<robot' not in text:
        raise ConfigError('system.urdf_topic', f'{topic}: the message is not a URDF '
                                               '(no <robot> element)')
    folder = Path(tempfile.mkdtemp(prefix='sioc-urdf-'))
    path = folder / 'robot_description.urdf'
    path.write_text(text)
    return str(path)


def type_name(msg_type: Any) -> str:
    """``pkg/msg/Name`` of an rclpy message class (as the graph reports types).

    (``Any``: the message packages are untyped, and rclpy annotates
    ``Subscription.msg_type`` with a type variable of no generic class.)
    """
    return f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"


def _node_of(info: TopicEndpointInfo) -> str:
    """The publishing node's full name in a graph entry (until discovered: says so)."""
    if info.node_name.startswith('_NODE_NAME_UNKNOWN'):
        return 'a node not yet discovered'
    return f"{info.node_namespace.rstrip('/')}/{info.node_name}"


def wrong_type_publishers(node: Node, sub: Subscription) -> str:
    """The publishers on ``sub``'s topic of another type: ``/ns/node (pkg/msg/T), ...``."""
    ours = type_name(sub.msg_type)
    return ', '.join(sorted({f'{_node_of(i)} ({i.topic_type})'
                             for i in node.get_publishers_info_by_topic(sub.topic_name)
                             if i.topic_type != ours}))


def destroy_entities(node: Node,
                     entities: Sequence[Subscription | Publisher | Service | Timer]) -> None:
    """Destroy subscriptions, publishers, services and timers of ``node``."""
    from rclpy.publisher import Publisher  # noqa: PLC0415
    from rclpy.service import Service  # noqa: PLC0415
    from rclpy.subscription import Subscription  # noqa: PLC0415

    for entity in entities:
        if isinstance(entity, Subscription):
            node.destroy_subscription(entity)
        elif isinstance(entity, Publisher):
            node.destroy_publisher(entity)
        elif isinstance(entity, Service):
            node.destroy_service(entity)
        else:
            node.destroy_timer(entity)


def check_types(node: Node, subs: Sequence[Subscription], found: dict[str, str],
                only: str | None = None) -> None:
    """Compare the publishers' types on each input with ours; keep ``found`` current.

    ``found`` (:attr:`LiveEstimator.type_incompatible`) maps a topic to its wrong-type
    publishers (an ERROR in the ``input`` status); a new or changed entry is logged,
    naming them. A publisher of another type never delivers. Run at every diagnostics
    report and on rclpy's incompatible-type event (``only``: that topic).
    """
    for sub in subs:
        topic = sub.topic_name
        if only is not None and topic != only:
            continue
        text = wrong_type_publishers(node, sub)
        if text and found.get(topic) != text:
            node.get_logger().error(f'{topic}: publisher of the wrong type: {text}; expected '
                                    f'{type_name(sub.msg_type)}: its messages never arrive')
        if text:
            found[topic] = text
        else:
            found.pop(topic, None)


def clock_jumped(node: Node, live: LiveEstimator | None, jump: TimeJump) -> None:
    """The ROS clock jumped back (a bag replayed again, ``--loop``): start afresh.

    Stamps before the newest one would be refused as ``stamp_backwards`` forever; as
    tf2's buffer, the estimator clears itself (:meth:`LiveEstimator.clock_jumped`,
    ``clock_jumps`` in diagnostics) and says so.
    """
    back = -jump.delta.nanoseconds
    if live is None or back <= 0:
        return
    pairs = live.counts['pairs'] - live.counts['pairs_at_reset']
    live.clock_jumped(time.monotonic(), node.get_clock().now().nanoseconds, back)
    node.get_logger().warning(
        f'the ROS clock jumped back {back * 1e-9:.3f} s: estimator reset after {pairs} '
        f'pairs (clock jump {live.counts["clock_jumps"]})')
