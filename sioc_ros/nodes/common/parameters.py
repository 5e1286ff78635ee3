"""A node's parameters: the problem they describe, declared back typed and read-only.

:func:`node_problem` validates the node's parameters into a
:class:`~sioc_core.problem.Problem` (relative paths against the ``--params-file`` that
gave them, a URDF from a topic), then :func:`declare_problem_parameters` declares every
key with its descriptor (:mod:`.descriptors`).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor

from sioc_core.errors import ConfigError
from sioc_ros.nodes.common.descriptors import descriptor_of
from sioc_ros.nodes.common.params_files import params_files
from sioc_ros.pipeline.params import KEYS, problem_from_params

if TYPE_CHECKING:
    from collections.abc import Callable, Collection, Mapping, Sequence

    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from sioc_core.problem import Problem
    from sioc_core.schema import Key

__all__ = ['ROS_OWNED', 'collect_params', 'declare_problem_parameters', 'node_problem']

#: Parameters rclpy declares on every node; they are not problem-file keys.
ROS_OWNED = ('use_sim_time', 'start_type_description_service')


def collect_params(node: Node) -> dict[str, Any]:
    """The node's parameters as the flat dotted mapping of a problem file.

    rclpy's own parameters (:data:`ROS_OWNED`) are left out; ``qos_overrides.*`` stay
    (the problem file accepts them as foreign keys).
    """
    # rclpy (Jazzy) annotates the values as parameter values: they are Parameter objects
    params = cast('dict[str, Parameter]', node.get_parameters_by_prefix(''))
    return {name: param.value for name, param in params.items() if name not in ROS_OWNED}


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
    params = _paths_from_files(params, params_files(argv), node.get_name())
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
