"""What both nodes share: parameters → problem, QoS choices, the weights message, ``main``.

Imports rclpy (only the node modules, the demo launcher and tests import this).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from sioc_core.errors import ConfigError
from sioc_core.schema import REQUIRED
from sioc_ros.nodes.signals import Stop
from sioc_ros.pipeline.params import KEYS, problem_from_params

if TYPE_CHECKING:
    from collections.abc import Callable, Collection, Mapping, Sequence

    from numpy.typing import NDArray
    from rclpy.node import Node

    from sioc_core.problem import Problem
    from sioc_core.schema import Key

__all__ = [
    'DIAGNOSTICS_QOS',
    'LATCHED_QOS',
    'ROS_OWNED',
    'check_params_files',
    'collect_params',
    'covariance_message',
    'data_qos',
    'declare_problem_parameters',
    'descriptor_of',
    'explain_params_files',
    'input_qos',
    'labels_of',
    'matrix_of',
    'node_problem',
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

#: ``/diagnostics``: reliable, volatile, KEEP_LAST 10. diagnostic_updater (ros2-jazzy)
#: publishes with depth 1 and takes its period from its parameter
#: ``diagnostic_updater.period``; here the period is ``diagnostics.period`` and the depth
#: 10, so that a subscriber that is briefly slow does not lose a status. Both are
#: reliable and volatile, so every /diagnostics subscriber matches either.
DIAGNOSTICS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def data_qos(depth: int) -> QoSProfile:
    """Publishers of pairs and ``~/intersection_dim``: RELIABLE, KEEP_LAST ``depth``, volatile.

    A RELIABLE publisher serves both RELIABLE and BEST_EFFORT subscribers, and a
    RELIABLE subscriber gets lost samples retransmitted.
    """
    return QoSProfile(depth=int(depth), history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE)


def input_qos(depth: int, reliability: str = 'best_effort') -> QoSProfile:
    """The estimator's input subscriptions: KEEP_LAST ``depth``, volatile, ``reliability``.

    ``best_effort`` (default, as ``qos_profile_sensor_data`` and robot drivers' joint
    states) matches every publisher: a BEST_EFFORT subscription receives from RELIABLE
    and BEST_EFFORT publishers alike, while a RELIABLE one never matches a BEST_EFFORT
    publisher (no data at all). The price: a sample the network loses is not
    retransmitted; the estimator then sees a missing step and starts a new cycle
    (counted in ``missing_steps``), which on loopback or a wired link is rare.
    ``reliable`` gets retransmissions when every publisher is reliable. rosbag2's
    alternative, adapting to the publishers present at subscription time, misses
    publishers that start later, which is the normal order for a node started first.
    Volatile durability and the default deadline and liveliness match any publisher.
    """
    policy = (ReliabilityPolicy.RELIABLE if reliability == 'reliable'
              else ReliabilityPolicy.BEST_EFFORT)
    return QoSProfile(depth=int(depth), history=HistoryPolicy.KEEP_LAST, reliability=policy,
                      durability=DurabilityPolicy.VOLATILE)


def collect_params(node: Node) -> dict[str, Any]:
    """The node's parameters as the flat dotted mapping of a problem file.

    rclpy's own parameters (:data:`ROS_OWNED`) are left out; ``qos_overrides.*`` stay
    (the problem file accepts them as foreign keys).
    """
    return {name: param.value for name, param in node.get_parameters_by_prefix('').items()
            if name not in ROS_OWNED}


#: rclpy parameter type of each :class:`sioc_core.schema.Key` kind.
PARAMETER_TYPES = {'int': Parameter.Type.INTEGER, 'float': Parameter.Type.DOUBLE,
                   'str': Parameter.Type.STRING, 'choice': Parameter.Type.STRING,
                   'bool': Parameter.Type.BOOL, 'floats': Parameter.Type.DOUBLE_ARRAY,
                   'vector': Parameter.Type.DOUBLE_ARRAY, 'strs': Parameter.Type.STRING_ARRAY}


def _constraints(key: Key, runtime: bool = False) -> str:
    """The key's rule in words, for ``ros2 param describe`` (ranges say it only closed)."""
    parts = []
    if key.choices:
        parts.append(f"one of: {', '.join(key.choices)}")
    if key.low is not None or key.high is not None:
        low = '-inf' if key.low is None else f'{key.low:g}'
        high = 'inf' if key.high is None else f'{key.high:g}'
        each = 'each element ' if key.kind in ('floats', 'vector') else ''
        parts.append(f"{each}in {'(' if key.low_open else '['}{low}, {high}"
                     f"{']' if key.high is not None else ')'}")
    if key.kind == 'vector':
        parts.append('a number or a list of numbers (stored as a list)')
    if key.kind in ('float', 'floats', 'vector'):
        parts.append('finite' if not key.allow_inf else '.inf allowed')
    if key.default is REQUIRED:
        parts.append('required')
    elif key.default is None:
        parts.append('optional (unset by default)')
    parts.append('settable while the node runs (ros2 param set), validated' if runtime
                 else 'read at start: restart the node to change it')
    return '; '.join(parts)


def descriptor_of(key: Key, runtime: bool = False) -> ParameterDescriptor:
    """A ``ParameterDescriptor`` for a problem-file key, read-only unless ``runtime``.

    Description from the key's doc, its type, and for numbers a range that rclpy
    enforces (closed: rclpy has no open bounds, which the validation keeps checking;
    an unbounded side is ±inf). ``additional_constraints`` states the exact rule.
    """
    desc = ParameterDescriptor(name=key.name, type=PARAMETER_TYPES[key.kind].value,
                               description=key.doc, read_only=not runtime,
                               additional_constraints=_constraints(key, runtime))
    if key.kind == 'int' and (key.low is not None or key.high is not None):
        desc.integer_range = [IntegerRange(
            from_value=-(2**63) if key.low is None else math.ceil(key.low),
            to_value=2**63 - 1 if key.high is None else math.floor(key.high), step=1)]
    elif key.kind == 'float' and (key.low is not None or key.high is not None):
        desc.floating_point_range = [FloatingPointRange(
            from_value=-math.inf if key.low is None else float(key.low),
            to_value=math.inf if key.high is None else float(key.high), step=0.0)]
    return desc


def _ros_value(value: Any) -> Any:
    """A validated value as rclpy stores it (arrays become lists of floats)."""
    if isinstance(value, np.ndarray):
        return [float(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def declare_problem_parameters(node: Node, params: dict[str, Any],
                               keys: Mapping[str, Key] | None = None,
                               runtime: Collection[str] = ()) -> None:
    """Declare the node's problem-file keys that have a value, typed, described, read-only.

    ``params`` is the validated mapping (:attr:`sioc_core.problem.Problem.params`).
    Each key of ``keys`` (default every key of :data:`sioc_ros.pipeline.params.KEYS`;
    the estimator passes its own, without ``demo.*``) that has a value (given or
    default) is declared with it, in its canonical type (``1`` given for a float key
    is ``1.0``). An optional key left unset is *not* declared: rclpy answers a
    ``get_parameters`` request naming an unset parameter with no values at all, so
    ``ros2 param dump``, rqt_reconfigure and Foxglove (which ask for every listed name
    in one request) would show nothing. The keys of :data:`KEYS` outside ``keys``
    (auto-declared from a shared params file) are undeclared. ``system.params.*`` (a
    user model's factory arguments) are made read-only too. Every key is read-only
    (rclpy refuses a change: ``Trying to set a read-only parameter``) except those in
    ``runtime``, which the node validates and applies itself.
    """
    keys = KEYS if keys is None else keys
    for name, key in KEYS.items():
        if node.has_parameter(name) and not node.describe_parameter(name).read_only:
            node.undeclare_parameter(name)
        value = params.get(name)
        if name not in keys or value is None or node.has_parameter(name):
            continue  # (already declared read-only: a lifecycle node configured again)
        node.declare_parameter(name, _ros_value(value), descriptor_of(key, name in runtime),
                               ignore_override=True)
    for name, value in params.items():
        if (name.startswith('system.params.') and node.has_parameter(name)
                and not node.describe_parameter(name).read_only):
            node.undeclare_parameter(name)
            node.declare_parameter(name, _ros_value(value), ParameterDescriptor(
                name=name, description='argument of the user model factory (system.model)',
                read_only=True), ignore_override=True)


def node_problem(node: Node, argv: Sequence[str] | None = None,
                 keys: Mapping[str, Key] | None = None,
                 runtime: Collection[str] = (),
                 urdf: Callable[[str], str] | None = None) -> Problem:
    """Validate the node's parameters into a Problem, then declare every problem-file key.

    The declaration is :func:`declare_problem_parameters` (``keys``, ``runtime``: see
    there). Every key is validated, also those not declared. Unknown keys, bad types and
    ranges are refused by the validation first, with the same messages as the ``sioc``
    CLI; the descriptors' ranges are rclpy's second line.

    A relative path (``system.urdf``) is relative to the directory of the
    ``--params-file`` of ``argv`` (default ``sys.argv``) that set it, as the ``sioc``
    CLI reads it; given with ``-p``, to the working directory.

    Raises
    ------
    ConfigError
        Naming the first bad parameter.
    """
    params = collect_params(node)
    argv = list(sys.argv if argv is None else argv)
    files = [argv[i + 1] for i, arg in enumerate(argv[:-1]) if arg == '--params-file']
    params = _paths_from_files(params, files, node.get_name())
    allow_code = params.get('node.allow_code') is True
    topic = params.get('system.urdf_topic')
    if topic is None or urdf is None:
        problem = problem_from_params(params, allow_code=allow_code)
    else:
        problem = _problem_from_topic(params, str(topic), urdf, allow_code)
    declare_problem_parameters(node, problem.params, keys, runtime)
    return problem


def _problem_from_topic(params: dict[str, Any], topic: str,
                        urdf: Callable[[str], str], allow_code: bool) -> Problem:
    """``system.urdf_topic``: validate, wait for the URDF text, build from a file of it."""
    import shutil  # noqa: PLC0415

    from sioc_ros.nodes.outputs import urdf_file  # noqa: PLC0415

    if params.get('system.urdf') is not None:
        raise ConfigError('system.urdf_topic', 'give either system.urdf (a file) or '
                                               'system.urdf_topic, not both')
    from sioc_core.schema import validate  # noqa: PLC0415

    validate(params, KEYS)  # types and names first: a bad file fails before the wait
    path = urdf_file(urdf(topic), topic)
    try:
        problem = problem_from_params({**params, 'system.urdf': path},
                                      allow_code=allow_code)
    finally:
        shutil.rmtree(Path(path).parent, ignore_errors=True)
    problem.params['system.urdf'] = None  # the file is gone; system.urdf_topic says where
    return problem


def _paths_from_files(params: dict[str, Any], files: Sequence[str],
                      name: str) -> dict[str, Any]:
    """Resolve each relative path key against the last params file that gave its value."""
    from sioc_core.schema import PATH_KEYS, load_params, relative_to  # noqa: PLC0415

    out = dict(params)
    for key in PATH_KEYS:
        value = out.get(key)
        for path in reversed(files):
            try:
                raw = load_params(path, name, resolve=False).get(key)
            except ConfigError:
                continue  # rcl read it; a file that only rcl understands sets no path here
            if raw is not None:
                if raw == value:
                    out[key] = relative_to({key: value}, Path(path).parent)[key]
                break
    return out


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


def covariance_message(C: NDArray[np.float64], labels: Sequence[str]) -> Float64MultiArray:
    """A ``Float64MultiArray`` of an ``n_f × n_f`` covariance, row-major, labelled.

    Layout: ``dim[0] = (label='row', size=n_f, stride=n_f²)``, ``dim[1] = (label='column',
    size=n_f, stride=n_f)``, then one ``(label=<feature label>, size=1, stride=1)`` per
    weight (the row and column order): a valid layout of shape ``(n_f, n_f, 1, …, 1)``
    that generic consumers read as the ``n_f × n_f`` matrix.
    """
    size = len(labels)
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label='row', size=size, stride=size * size),
                      MultiArrayDimension(label='column', size=size, stride=size)]
    msg.layout.dim += [MultiArrayDimension(label=str(label), size=1, stride=1)
                       for label in labels]
    msg.layout.data_offset = 0
    msg.data = [float(v) for v in np.asarray(C, dtype=float).reshape(-1)]
    return msg


def matrix_of(msg: Float64MultiArray) -> NDArray[np.float64]:
    """The matrix of a :func:`covariance_message` (rows × columns from its layout)."""
    rows, cols = msg.layout.dim[0].size, msg.layout.dim[1].size
    return np.asarray(msg.data, dtype=float).reshape(rows, cols)


def labels_of(msg: Float64MultiArray) -> list[str]:
    """The per-weight labels of a :func:`weights_message` or :func:`covariance_message`."""
    first = 2 if len(msg.layout.dim) > 1 and msg.layout.dim[0].label == 'row' else 1
    return [d.label for d in msg.layout.dim[first:]]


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


def check_params_files(argv: Sequence[str]) -> str | None:
    """Why a ``--params-file`` of ``argv`` is beyond the problem-file limits, or ``None``.

    :func:`sioc_core.schema.read_yaml` bounds the file size, the nesting depth and the
    aliases (an alias bomb, 500 nested lists); the message names the file.
    """
    from sioc_core.limits import read_yaml  # noqa: PLC0415

    files = [argv[i + 1] for i, arg in enumerate(argv[:-1]) if arg == '--params-file']
    for path in files:
        try:
            read_yaml(path)
        except ConfigError as exc:
            return str(exc)
    return None


#: Seconds a node's spin waits at most (also the longest delay from a signal to the end).
SPIN_TIMEOUT = 0.1


#: The signal flag of the running node (:func:`run`); a node that blocks in its
#: constructor (waiting for ``/robot_description``) polls it too.
STOP = Stop()


def run(factory: Callable[[], Node], name: str, args: Sequence[str] | None = None) -> int:
    """Jazzy ``main()`` pattern: init, build, spin, clean shutdown; returns the exit code.

    - a bad parameter (:class:`ConfigError`, or a parameter rclpy refuses) logs the
      message, which names the parameter, and returns 2 with no traceback;
    - SIGINT and SIGTERM end the spin: return 0, no traceback. rclpy's own handlers
      are not installed (``SignalHandlerOptions.NO``): they shut the context down from
      the signal and re-raise it as ``KeyboardInterrupt``, so a second signal a few ms
      later (``ros2 launch`` forwards the terminal's Ctrl-C: two SIGINTs) landed in the
      cleanup with a traceback or aborted the process. Here a signal only sets
      :data:`STOP`; the loop ends within one spin timeout and the node is destroyed
      once, further signals are ignored;
    - a node may end itself by setting ``node.finished = True`` (its ``exit_code``,
      default 0, is returned);
    - ``node.executor_kind`` picks the executor (:func:`_executor`): ``'single'``
      (default), ``'events'`` (rclpy's C++ ``EventsExecutor``, about half the
      per-message overhead, but a flood of input delays its timers and services by
      seconds) or ``'multi'`` (two threads).
    """
    import rclpy  # noqa: PLC0415
    from rclpy.exceptions import (  # noqa: PLC0415
        InvalidParameterTypeException,
        InvalidParameterValueException,
    )
    from rclpy.executors import ExternalShutdownException  # noqa: PLC0415

    argv = list(sys.argv if args is None else args)
    if not _init(argv, name):
        return 2
    logger = rclpy.logging.get_logger(name)
    node: Any = None
    executor: Any = None
    try:
        if STOP:
            return 0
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
        executor = _executor(node)
        while not STOP and rclpy.ok() and not getattr(node, 'finished', False):
            executor.spin_once(timeout_sec=SPIN_TIMEOUT)
        return int(getattr(node, 'exit_code', 0))
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except Exception:
        # a context shut down from outside (another rclpy.shutdown): RCLError in a call
        if STOP or not rclpy.ok():
            return 0
        raise
    finally:
        _cleanup(executor, node)


def _init(argv: list[str], name: str) -> bool:
    """Check the params files, catch the signals, ``rclpy.init``; False (said) on bad input."""
    import rclpy  # noqa: PLC0415
    from rclpy.signals import SignalHandlerOptions  # noqa: PLC0415

    too_much = check_params_files(argv)
    if too_much is not None:  # before rcl parses them: rcl has none of these limits
        print(f'[FATAL] [{name}]: bad parameters file {too_much}', file=sys.stderr)
        return False
    STOP.install()
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001 - rcl raises RCLError/RuntimeError on bad --ros-args
        why = explain_params_files(argv, name)  # rcl's parser names no key: ours does
        print(f'[FATAL] [{name}]: bad ROS arguments: {why or exc}', file=sys.stderr)
        STOP.restore()
        return False
    return True


def _executor(node: Node) -> Any:
    """The executor :func:`run` spins ``node`` with (``node.executor_kind``), node added.

    ``'single'`` (default), ``'events'`` or ``'multi'`` (docs/nodes.md, "Executor and
    overload"); the estimator puts inputs and diagnostics/reset in two callback groups
    for ``'multi'``.
    """
    kind = getattr(node, 'executor_kind', 'single')
    executor: Any
    if kind == 'events':
        from rclpy.experimental import EventsExecutor  # noqa: PLC0415

        executor = EventsExecutor()
    elif kind == 'multi':
        from rclpy.executors import MultiThreadedExecutor  # noqa: PLC0415

        executor = MultiThreadedExecutor(num_threads=2)
    else:
        from rclpy.executors import SingleThreadedExecutor  # noqa: PLC0415

        executor = SingleThreadedExecutor()
    executor.add_node(node)
    return executor


def _cleanup(executor: Any, node: Node | None) -> None:
    """Shut the executor down, destroy the node, shut rclpy down.

    The executor first: the C++ EventsExecutor left to the interpreter's exit, its node
    already gone, aborted the process (``pybind11::error_already_set``, exit 134). Then
    further signals are ignored (:meth:`~sioc_ros.nodes.signals.Stop.ignore_further`):
    launch's forwarded second SIGINT can land after the cleanup, in the interpreter's exit,
    which has put the default handler back (exit -2, seen in CI with the lifecycle node).
    """
    import rclpy  # noqa: PLC0415

    if executor is not None:
        executor.shutdown(timeout_sec=1.0)
    if node is not None:
        node.destroy_node()
    rclpy.try_shutdown()
    STOP.ignore_further()
