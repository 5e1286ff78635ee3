"""Message ↔ array conversion, shared by the nodes and the bag tools.

Functions are duck-typed on the message fields, so they work alike on rclpy messages
(``sensor_msgs.msg.JointState``) and on the dataclasses ``rosbags`` deserialises. They
never import rclpy. A bad message raises :class:`MessageError` whose ``reason`` is
the counter name reported in diagnostics.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    'MAX_MAGNITUDE',
    'REASONS',
    'MessageError',
    'control_from_joint_state',
    'stamp_ns',
    'state_from_joint_state',
    'vector_from_multiarray',
]

#: Values beyond this magnitude are refused as absurd (their squares would overflow).
MAX_MAGNITUDE = 1e150

#: Every reason a message can be rejected for.
REASONS = ('wrong_length', 'non_finite', 'empty', 'absurd_magnitude',
           'name_length_mismatch')


class MessageError(ValueError):
    """A message that cannot become a state or control; ``reason`` is in :data:`REASONS`."""

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        super().__init__(f'{reason}: {detail}')


def _vector(values: Any, size: int, what: str) -> np.ndarray:
    vec = np.asarray(values, dtype=float).reshape(-1)
    if vec.size == 0:
        raise MessageError('empty', f'{what} is empty, expected {size} values')
    if vec.size != size:
        raise MessageError('wrong_length', f'{what} has {vec.size} values, expected {size}')
    if not np.isfinite(vec).all():
        raise MessageError('non_finite', f'{what} contains NaN or Inf')
    if np.abs(vec).max() > MAX_MAGNITUDE:
        raise MessageError('absurd_magnitude', f'{what} has a value above {MAX_MAGNITUDE:g}')
    return vec


def _check_names(msg: Any, field: str) -> None:
    names = list(getattr(msg, 'name', []) or [])
    values = getattr(msg, field)
    if names and len(names) != len(values):
        raise MessageError('name_length_mismatch',
                           f'{len(names)} names but {len(values)} {field} values')


def state_from_joint_state(msg: Any, n: int, with_velocity: bool = False) -> np.ndarray:
    """State ``x`` from ``position`` (then ``velocity`` when ``with_velocity``)."""
    _check_names(msg, 'position')
    if not with_velocity:
        return _vector(msg.position, n, 'position')
    if n % 2:
        raise MessageError('wrong_length', f'position+velocity state needs an even n, got {n}')
    _check_names(msg, 'velocity')
    half = n // 2
    return np.concatenate((_vector(msg.position, half, 'position'),
                           _vector(msg.velocity, half, 'velocity')))


def control_from_joint_state(msg: Any, m: int) -> np.ndarray:
    """Control ``u`` from ``effort``."""
    _check_names(msg, 'effort')
    return _vector(msg.effort, m, 'effort')


def vector_from_multiarray(msg: Any, size: int, what: str = 'data') -> np.ndarray:
    """Vector from a ``std_msgs/Float64MultiArray`` (its ``data``)."""
    return _vector(msg.data, size, what)


def stamp_ns(header: Any) -> int:
    """``builtin_interfaces/Time`` of a header as integer nanoseconds."""
    stamp = header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
