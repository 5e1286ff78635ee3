"""What both nodes share: parameters → problem, QoS choices, the weights message, ``main``.

Imports rclpy (only the node modules, the demo launcher and tests import this).
"""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING, Any

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from sioc_core.errors import ConfigError
from sioc_ros.pipeline.params import KEYS, problem_from_params

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    import numpy as np
    from numpy.typing import NDArray
    from rcl_interfaces.msg import SetParametersResult
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from sioc_core.problem import Problem

__all__ = [
    'DIAGNOSTICS_QOS',
    'LATCHED_QOS',
    'ROS_OWNED',
    'collect_params',
    'data_qos',
    'explain_params_files',
    'labels_of',
    'node_problem',
    'refuse_changes',
    'run',
    'weights_message',
]

#: Parameters rclpy declares on every node; they are not problem-file keys.
ROS_OWNED = ('use_sim_time', 'start_type_description_service')

#: ``~/weights`` and ``true_weights``: RELIABLE + TRANSIENT_LOCAL, depth 1, so a late
#: subscriber gets the latest estimate (it must ask for TRANSIENT_LOCAL too).
LATCHED_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: ``/diagnostics``: reliable, depth 10, volatile (as diagnostic_updater's defaults).
DIAGNOSTICS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def data_qos(depth: int) -> QoSProfile:
    """State, control and ``~/intersection_dim``: RELIABLE, KEEP_LAST ``depth``, volatile.

    Reliable so that no pair is lost on a healthy link (a lost sample is a missing
    step, which costs a whole cycle); a RELIABLE publisher also serves BEST_EFFORT
    subscribers. Overridable per topic with ``qos_overrides.<topic>.subscription.*``.
    """
    return QoSProfile(depth=int(depth), history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE)


def collect_params(node: Node) -> dict[str, Any]:
    """The node's parameters as the flat dotted mapping of a problem file.

    rclpy's own parameters (:data:`ROS_OWNED`) are left out; ``qos_overrides.*`` stay
    (the problem file accepts them as foreign keys).
    """
    return {name: param.value for name, param in node.get_parameters_by_prefix('').items()
            if name not in ROS_OWNED}


def node_problem(node: Node) -> Problem:
    """Validate the node's parameters into a :class:`~sioc_core.problem.Problem`.

    Raises
    ------
    ConfigError
        Naming the first bad parameter (the same message as the ``sioc`` CLI).
    """
    return problem_from_params(collect_params(node))


def refuse_changes(node: Node) -> None:
    """Make every problem-file parameter read-only after start (an on-set callback).

    The estimator and the demo are built once from their parameters; a later change
    would silently do nothing, so it is refused with a reason naming the parameter.
    """
    from rcl_interfaces.msg import SetParametersResult  # noqa: PLC0415

    def callback(params: list[Parameter]) -> SetParametersResult:
        for param in params:
            if param.name in KEYS:
                return SetParametersResult(
                    successful=False,
                    reason=f'{param.name}: read at start only; restart the node to change it')
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(callback)


def weights_message(q: NDArray[np.float64] | Sequence[float],
                    labels: Sequence[str]) -> Float64MultiArray:
    """A ``Float64MultiArray`` of weights, one layout label per weight.

    Layout: ``dim[0] = (label='q', size=n_f, stride=n_f)`` then one
    ``(label=<feature label>, size=1, stride=1)`` per weight: a valid 1-D layout of
    shape ``(n_f, 1, …, 1)`` that generic consumers read as ``n_f`` values.
    """
    values = [float(v) for v in q]
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label='q', size=len(values), stride=len(values))]
    msg.layout.dim += [MultiArrayDimension(label=str(label), size=1, stride=1)
                       for label in labels]
    msg.layout.data_offset = 0
    msg.data = values
    return msg


def labels_of(msg: Float64MultiArray) -> list[str]:
    """The per-weight labels of a :func:`weights_message` (empty if it has none)."""
    return [d.label for d in msg.layout.dim[1:]]


def explain_params_files(argv: Sequence[str], name: str) -> str | None:
    """Why the ``--params-file`` files of ``argv`` are bad, naming the key; ``None`` if fine.

    rcl's own parser refuses some files (mixed-type lists, YAML syntax) and rclpy some
    values (an empty list has no parameter type) without naming the key; this reads the
    files as the ``sioc`` CLI does (:func:`sioc_core.schema.load_params` for the node
    ``name``, then :func:`sioc_core.schema.validate`) to say which key is wrong.
    """
    from sioc_core.schema import load_params, validate  # noqa: PLC0415

    files = [argv[i + 1] for i, arg in enumerate(argv[:-1]) if arg == '--params-file']
    for path in files:
        try:
            validate(load_params(path, name), KEYS)
        except ConfigError as exc:
            return f'{exc} (in {path})'
    return None


def run(factory: Callable[[], Node], name: str, args: Sequence[str] | None = None) -> int:
    """Jazzy ``main()`` pattern: init, build, spin, clean shutdown; returns the exit code.

    - a bad parameter (:class:`ConfigError`, or a parameter rclpy refuses) logs the
      message, which names the parameter, and returns 2 with no traceback;
    - SIGINT and SIGTERM end the spin (``ExternalShutdownException``): return 0;
    - a node may end itself by setting ``node.finished = True`` (its ``exit_code``,
      default 0, is returned);
    - ``node.executor_kind == 'events'`` spins it with rclpy's C++
      ``rclpy.experimental.EventsExecutor`` (about half the per-message overhead of
      the ``SingleThreadedExecutor``, the default).
    """
    import rclpy  # noqa: PLC0415
    from rclpy.exceptions import (  # noqa: PLC0415
        InvalidParameterTypeException,
        InvalidParameterValueException,
    )
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor  # noqa: PLC0415

    argv = list(sys.argv if args is None else args)
    try:
        rclpy.init(args=argv)
    except Exception as exc:  # noqa: BLE001 - rcl raises RCLError/RuntimeError on bad --ros-args
        why = explain_params_files(argv, name)  # rcl's parser names no key: ours does
        print(f'[FATAL] [{name}]: bad ROS arguments: {why or exc}', file=sys.stderr)
        return 2
    logger = rclpy.logging.get_logger(name)
    node: Any = None
    try:
        try:
            node = factory()
        except ConfigError as exc:
            logger.fatal(f'bad parameter {exc}')
            return 2
        except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
            logger.fatal(f'bad parameter: {exc}')
            return 2
        except ValueError as exc:  # rclpy refusing an override, e.g. an untyped empty list
            logger.fatal(f'bad parameter {explain_params_files(argv, name) or exc}')
            return 2
        if getattr(node, 'executor_kind', 'single') == 'events':
            from rclpy.experimental import EventsExecutor  # noqa: PLC0415

            executor = EventsExecutor()
        else:
            executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not getattr(node, 'finished', False):
            executor.spin_once(timeout_sec=0.2)
        return int(getattr(node, 'exit_code', 0))
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
