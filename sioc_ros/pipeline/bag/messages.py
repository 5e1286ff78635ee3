"""The messages of a bag: default topics and types, and CDR-serialised messages."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from sioc_ros.pipeline.bag.storage import typestore

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import NDArray

    Array = NDArray[np.float64]

__all__ = ['CONTROL_TOPIC', 'JOINT_STATE', 'JOINT_STATES_TOPIC', 'MODE_TYPES', 'MULTIARRAY',
           'STATE_TOPIC', 'joint_state_cdr', 'multiarray_cdr']

#: Default topics (the estimator node's ``state``/``control`` at the root namespace).
STATE_TOPIC = '/state'
CONTROL_TOPIC = '/control'
JOINT_STATE = 'sensor_msgs/msg/JointState'
MULTIARRAY = 'std_msgs/msg/Float64MultiArray'
#: Message types each ``input.mode`` reads.
MODE_TYPES = {'stamped': JOINT_STATE, 'joint_states': JOINT_STATE, 'array': MULTIARRAY}
#: The one topic of ``input.mode: joint_states`` (``state_topic`` chooses another).
JOINT_STATES_TOPIC = '/joint_states'


def _time(ns: int) -> Any:
    store = typestore()
    return store.types['builtin_interfaces/msg/Time'](sec=int(ns // 1_000_000_000),
                                                      nanosec=int(ns % 1_000_000_000))


def joint_state_cdr(stamp: int, names: Sequence[str], position: Array | None = None,
                    effort: Array | None = None, frame_id: str = '') -> bytes:
    """A ``sensor_msgs/msg/JointState`` serialised as CDR (what rosbag2 stores)."""
    store = typestore()
    empty = np.zeros(0, dtype=np.float64)
    msg = store.types[JOINT_STATE](
        header=store.types['std_msgs/msg/Header'](stamp=_time(stamp), frame_id=frame_id),
        name=list(names),
        position=empty if position is None else np.asarray(position, dtype=np.float64),
        velocity=empty,
        effort=empty if effort is None else np.asarray(effort, dtype=np.float64))
    return bytes(store.serialize_cdr(msg, JOINT_STATE))


def multiarray_cdr(values: Array) -> bytes:
    """A ``std_msgs/msg/Float64MultiArray`` (empty layout) serialised as CDR."""
    store = typestore()
    layout = store.types['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0)
    msg = store.types[MULTIARRAY](layout=layout, data=np.asarray(values, dtype=np.float64))
    return bytes(store.serialize_cdr(msg, MULTIARRAY))
