"""What the nodes share, one role a module (rclpy: only the node modules and tests import it).

- :mod:`.qos`: the QoS profiles (latched estimates, diagnostics, data out, inputs in);
- :mod:`.parameters`: a node's parameters → the problem, declared back read-only;
- :mod:`.descriptors`: the ``ParameterDescriptor`` of a problem-file key;
- :mod:`.params_files`: the ``--params-file`` files, checked and explained;
- :mod:`.messages`: the labelled weights and covariance messages;
- :mod:`.runner`: the nodes' ``main()`` (:func:`run`) and its signal flag :data:`STOP`.
"""

from sioc_ros.nodes.common.descriptors import PARAMETER_TYPES, descriptor_of
from sioc_ros.nodes.common.messages import (
    covariance_message,
    labels_of,
    matrix_of,
    weights_message,
)
from sioc_ros.nodes.common.parameters import (
    ROS_OWNED,
    collect_params,
    declare_problem_parameters,
    node_problem,
)
from sioc_ros.nodes.common.params_files import (
    check_params_files,
    explain_params_files,
    params_files,
)
from sioc_ros.nodes.common.qos import DIAGNOSTICS_QOS, LATCHED_QOS, data_qos, input_qos
from sioc_ros.nodes.common.runner import SPIN_TIMEOUT, STOP, run

__all__ = [
    'DIAGNOSTICS_QOS',
    'LATCHED_QOS',
    'PARAMETER_TYPES',
    'ROS_OWNED',
    'SPIN_TIMEOUT',
    'STOP',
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
    'params_files',
    'run',
    'weights_message',
]
