"""rosbag2 I/O through ``rosbags``: write trajectories, read pairs, estimate offline.

All bag reading and writing of the project lives here (``sioc bag record/play`` in
:mod:`sioc_ros.nodes.bag_tools` use these helpers too). No rosbag2 C++ and no rclpy: this module
works on a machine without ROS.

Bag layout written and read by default (the estimator node's inputs at the root
namespace):

- ``/state`` — ``sensor_msgs/msg/JointState``, the state ``x_k`` in ``position``
  (names ``x1 … xn``), ``header.stamp`` = time of step k;
- ``/control`` — ``sensor_msgs/msg/JointState``, the control ``u_k`` in ``effort``
  (names ``u1 … um``), the same stamp as its state.

A path ending in ``.mcap`` or ``.db3`` is one storage file (rosbag2 keeps its metadata
inside the file; ``ros2 bag info/play FILE`` opens it); any other path is a rosbag2
directory with ``metadata.yaml`` (what ``ros2 bag record -o DIR`` writes). Metadata is
rosbag2 version 9 (what Jazzy writes): ``cdr`` serialisation, full type names, QoS
profiles with string enums, message definitions and type hashes.

Offline estimation (:func:`estimate_bag`) feeds the messages, in the bag's
(receive-time) order, to :class:`sioc_ros.pipeline.live.LiveEstimator`, the very object the live
node runs: the same message checks (:mod:`sioc_ros.pipeline.convert`), the same pairing
(:class:`sioc_core.pairing.StampPairer` on ``header.stamp`` in ``input.mode: stamped``,
arrival order with ``std_msgs/msg/Float64MultiArray`` in ``array`` mode), the same
missing-step decisions (:class:`sioc_core.pairing.StepClock`) and counters.

The code is one small module per role: :mod:`.storage` (type store, plugins, QoS),
:mod:`.writer` and :mod:`.reader`, :mod:`.messages` (topics, types, CDR) and
:mod:`.trajectory`, :mod:`.info`, :mod:`.samples` and :mod:`.offline` (estimation),
:mod:`.clock` (the player's) and :mod:`.progress`. Every name is re-exported here.
"""

from __future__ import annotations

from sioc_ros.pipeline.bag.clock import PlayClock
from sioc_ros.pipeline.bag.errors import BagError, BagWriteError
from sioc_ros.pipeline.bag.info import bag_info, embedded_distro, qos_text
from sioc_ros.pipeline.bag.messages import (
    CONTROL_TOPIC,
    JOINT_STATE,
    JOINT_STATES_TOPIC,
    MODE_TYPES,
    MULTIARRAY,
    STATE_TOPIC,
    joint_state_cdr,
    multiarray_cdr,
)
from sioc_ros.pipeline.bag.offline import estimate_bag, run_bag
from sioc_ros.pipeline.bag.progress import PROGRESS_MIN_MESSAGES, Progress, make_progress
from sioc_ros.pipeline.bag.reader import bag_messages, list_topics, open_reader, read_error
from sioc_ros.pipeline.bag.samples import Sample, read_samples
from sioc_ros.pipeline.bag.storage import (
    INFINITE,
    VERSION,
    default_qos,
    qos_time,
    storage_of,
    typestore,
)
from sioc_ros.pipeline.bag.trajectory import DEFAULT_START_NS, BagLayout, write_trajectory
from sioc_ros.pipeline.bag.writer import BagWriter

__all__ = [
    'CONTROL_TOPIC',
    'DEFAULT_START_NS',
    'INFINITE',
    'JOINT_STATE',
    'JOINT_STATES_TOPIC',
    'MODE_TYPES',
    'MULTIARRAY',
    'PROGRESS_MIN_MESSAGES',
    'STATE_TOPIC',
    'VERSION',
    'BagError',
    'BagLayout',
    'BagWriteError',
    'BagWriter',
    'PlayClock',
    'Progress',
    'Sample',
    'bag_info',
    'bag_messages',
    'default_qos',
    'embedded_distro',
    'estimate_bag',
    'joint_state_cdr',
    'list_topics',
    'make_progress',
    'multiarray_cdr',
    'open_reader',
    'qos_text',
    'qos_time',
    'read_error',
    'read_samples',
    'run_bag',
    'storage_of',
    'typestore',
    'write_trajectory',
]
