"""The nodes' ``main()``: init, build, spin, clean shutdown (:func:`run`), and its signal flag."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

from sioc_core.errors import ConfigError
from sioc_ros.nodes.common.params_files import check_params_files, explain_params_files
from sioc_ros.nodes.signals import Stop

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    from rclpy.executors import Executor
    from rclpy.node import Node

__all__ = ['SPIN_TIMEOUT', 'STOP', 'run']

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
    import rclpy.logging  # noqa: PLC0415
    from rclpy.exceptions import (  # noqa: PLC0415
        InvalidParameterTypeException,
        InvalidParameterValueException,
    )
    from rclpy.executors import ExternalShutdownException  # noqa: PLC0415
    from rclpy.utilities import ok  # noqa: PLC0415

    argv = list(sys.argv if args is None else args)
    if not _init(argv, name):
        return 2
    logger = rclpy.logging.get_logger(name)
    node: Node | None = None
    executor: Executor | None = None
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
        while not STOP and ok() and not getattr(node, 'finished', False):
            executor.spin_once(timeout_sec=SPIN_TIMEOUT)
        return int(getattr(node, 'exit_code', 0))
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except Exception:
        # a context shut down from outside (another rclpy.shutdown): RCLError in a call
        if STOP or not ok():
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


def _executor(node: Node) -> Executor:
    """The executor :func:`run` spins ``node`` with (``node.executor_kind``), node added.

    ``'single'`` (default), ``'events'`` or ``'multi'`` (docs/nodes.md, "Executor and
    overload"); the estimator puts inputs and diagnostics/reset in two callback groups
    for ``'multi'``.
    """
    kind = getattr(node, 'executor_kind', 'single')
    executor: Executor
    if kind == 'events':
        from rclpy.experimental.events_executor import EventsExecutor  # noqa: PLC0415

        executor = EventsExecutor()
    elif kind == 'multi':
        from rclpy.executors import MultiThreadedExecutor  # noqa: PLC0415

        executor = MultiThreadedExecutor(num_threads=2)
    else:
        from rclpy.executors import SingleThreadedExecutor  # noqa: PLC0415

        executor = SingleThreadedExecutor()
    executor.add_node(node)
    return executor


def _cleanup(executor: Executor | None, node: Node | None) -> None:
    """Shut the executor down, destroy the node, shut rclpy down.

    The executor first: the C++ EventsExecutor left to the interpreter's exit, its node
    already gone, aborted the process (``pybind11::error_already_set``, exit 134). Then
    further signals are ignored (:meth:`~sioc_ros.nodes.signals.Stop.ignore_further`):
    launch's forwarded second SIGINT can land after the cleanup, in the interpreter's exit,
    which has put the default handler back (exit -2, seen in CI with the lifecycle node).
    """
    from rclpy.utilities import try_shutdown  # noqa: PLC0415

    if executor is not None:
        executor.shutdown(timeout_sec=1.0)
    if node is not None:
        node.destroy_node()
    try_shutdown()
    STOP.ignore_further()
