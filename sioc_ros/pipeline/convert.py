"""Message ↔ array conversion, shared by the nodes and the bag tools.

Functions are duck-typed on the message fields, so they work alike on rclpy messages
(``sensor_msgs.msg.JointState``, whose ``float64[]`` fields are ``array.array``) and on
the dataclasses ``rosbags`` deserialises (numpy arrays). They never import rclpy. A bad
message raises :class:`MessageError` whose ``reason`` is the counter name reported in
diagnostics.

The checks run once per message, so they are written for small vectors: one pass over
the values (``sum(abs(v))``, which is NaN, ∞ or huge exactly when a value may be bad)
decides; only a message that fails it is looked at element by element.
"""

from __future__ import annotations

import struct
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import NDArray

    Array = NDArray[np.float64]

__all__ = [
    'MAX_MAGNITUDE',
    'REASONS',
    'JointStateReader',
    'JointStateView',
    'MessageError',
    'control_from_joint_state',
    'parse_joint_state',
    'stamp_ns',
    'state_from_joint_state',
    'vector_from_multiarray',
]

#: Values beyond this magnitude are refused as absurd (their squares would overflow).
MAX_MAGNITUDE = 1e150

#: Every reason a message can be rejected for.
REASONS = ('wrong_length', 'non_finite', 'empty', 'absurd_magnitude',
           'name_length_mismatch', 'missing_joint', 'malformed')


class MessageError(ValueError):
    """A message that cannot become a state or control; ``reason`` is in :data:`REASONS`."""

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        super().__init__(f'{reason}: {detail}')


def _check_values(values: Any, what: str) -> None:
    """Refuse NaN, ±∞ and values above :data:`MAX_MAGNITUDE`.

    ``sum(|v|)`` is at most ``MAX_MAGNITUDE`` for every good vector of reasonable size
    and is NaN or above it whenever a value is bad, so one pass decides the common case;
    a vector of many huge but legal values only costs the exact check.
    """
    if sum(map(abs, values)) <= MAX_MAGNITUDE:
        return
    vec = np.asarray(values, dtype=float)
    if not np.isfinite(vec).all():
        raise MessageError('non_finite', f'{what} contains NaN or Inf')
    if np.abs(vec).max() > MAX_MAGNITUDE:
        raise MessageError('absurd_magnitude', f'{what} has a value above {MAX_MAGNITUDE:g}')


def _vector(values: Any, size: int, what: str) -> Array:
    count = len(values)
    if count != size:
        if count == 0:
            raise MessageError('empty', f'{what} is empty, expected {size} values')
        raise MessageError('wrong_length', f'{what} has {count} values, expected {size}')
    _check_values(values, what)
    return np.array(values, dtype=float)


def _check_names(msg: Any, field: str) -> None:
    names = msg.name
    if len(names) and len(names) != len(getattr(msg, field)):
        raise MessageError('name_length_mismatch',
                           f'{len(names)} names but {len(getattr(msg, field))} {field} values')


def state_from_joint_state(msg: Any, n: int, with_velocity: bool = False) -> Array:
    """State ``x`` from ``position`` (then ``velocity`` when ``with_velocity``), by position."""
    _check_names(msg, 'position')
    if not with_velocity:
        return _vector(msg.position, n, 'position')
    if n % 2:
        raise MessageError('wrong_length', f'position+velocity state needs an even n, got {n}')
    _check_names(msg, 'velocity')
    half = n // 2
    return np.concatenate((_vector(msg.position, half, 'position'),
                           _vector(msg.velocity, half, 'velocity')))


def control_from_joint_state(msg: Any, m: int) -> Array:
    """Control ``u`` from ``effort``, by position."""
    _check_names(msg, 'effort')
    return _vector(msg.effort, m, 'effort')


def vector_from_multiarray(msg: Any, size: int, what: str = 'data') -> Array:
    """Vector from a ``std_msgs/Float64MultiArray`` (its ``data``)."""
    return _vector(msg.data, size, what)


def stamp_ns(header: Any) -> int:
    """``builtin_interfaces/Time`` of a header as integer nanoseconds."""
    stamp = header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class JointStateReader:
    """``x`` and ``u`` from ``sensor_msgs/JointState`` messages, joints matched by name.

    ``x`` is the ``position`` of ``state_joints`` in that order, then their ``velocity``
    when ``velocity``; ``u`` the ``effort`` of ``control_joints``. A message may list
    its joints in any order and hold others; only the selected values are checked
    (robots often publish NaN for the effort of passive joints). Without joint names
    (``None``) a vector is read by position, as :func:`state_from_joint_state` does.

    The name → index lookup is made once per distinct ``name`` list and cached
    (at most ``cache_size`` lists; a publisher keeps one order), so a message costs a
    tuple hash and one list comprehension per field.

    Parameters
    ----------
    n, m : int
        State and control dimensions (checked against the joint lists).
    state_joints, control_joints : sequence of str, optional
    velocity : bool
    """

    def __init__(self, n: int, m: int, state_joints: Sequence[str] | None = None,
                 control_joints: Sequence[str] | None = None, velocity: bool = False,
                 cache_size: int = 16) -> None:
        self.n, self.m, self.velocity = int(n), int(m), bool(velocity)
        self.state_joints = None if state_joints is None else tuple(state_joints)
        self.control_joints = None if control_joints is None else tuple(control_joints)
        self.cache_size = int(cache_size)
        self._state: dict[tuple[str, ...], list[int] | str] = {}
        self._control: dict[tuple[str, ...], list[int] | str] = {}

    @staticmethod
    def _lookup(cache: dict[tuple[str, ...], list[int] | str], names: Sequence[str],
                wanted: tuple[str, ...], size: int) -> list[int]:
        key = tuple(names)
        found = cache.get(key)
        if found is None:
            index: dict[str, int] = {}
            for i, name in enumerate(key):
                index.setdefault(name, i)  # a repeated name: its first occurrence
            missing = [w for w in wanted if w not in index]
            found = ([index[w] for w in wanted] if not missing else
                     f"no joint {', '.join(map(repr, missing))} among {len(key)} names")
            if len(cache) >= size:
                cache.clear()
            cache[key] = found
        if isinstance(found, str):
            raise MessageError('missing_joint', found)
        return found

    @staticmethod
    def _select(msg: Any, field: str, idx: list[int]) -> list[float]:
        values = getattr(msg, field)
        count, names = len(values), len(msg.name)
        if count != names:
            if count == 0:
                raise MessageError('empty', f'{field} is empty, expected {names} values')
            raise MessageError('name_length_mismatch',
                               f'{names} names but {count} {field} values')
        return [values[i] for i in idx]

    def state(self, msg: Any) -> Array:
        """``x`` of a message (:class:`MessageError` if it cannot be read)."""
        joints = self.state_joints
        if joints is None:
            return state_from_joint_state(msg, self.n, self.velocity)
        idx = self._lookup(self._state, msg.name, joints, self.cache_size)
        values = self._select(msg, 'position', idx)
        if self.velocity:
            values += self._select(msg, 'velocity', idx)
        _check_values(values, 'state joints')
        return np.array(values, dtype=float)

    def control(self, msg: Any) -> Array:
        """``u`` of a message (:class:`MessageError` if it cannot be read)."""
        joints = self.control_joints
        if joints is None:
            return control_from_joint_state(msg, self.m)
        idx = self._lookup(self._control, msg.name, joints, self.cache_size)
        values = self._select(msg, 'effort', idx)
        _check_values(values, 'control joints')
        return np.array(values, dtype=float)


class JointStateView:
    """The fields of a ``sensor_msgs/JointState`` that the estimator reads, from raw CDR.

    ``stamp_ns`` is ``header.stamp`` in nanoseconds; ``name`` a list of str; ``position``,
    ``velocity``, ``effort`` tuples of float. :class:`JointStateReader` reads it as it
    reads a message (duck typing).
    """

    __slots__ = ('effort', 'name', 'position', 'stamp_ns', 'velocity')

    def __init__(self, stamp_ns: int, name: list[str], position: Sequence[float],
                 velocity: Sequence[float], effort: Sequence[float]) -> None:
        self.stamp_ns = stamp_ns
        self.name = name
        self.position = position
        self.velocity = velocity
        self.effort = effort


_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')
_DOUBLES: dict[int, struct.Struct] = {}
_DOUBLES_CACHE = 64  # distinct array lengths kept (bad messages must not grow it)


def parse_joint_state(data: bytes) -> JointStateView | None:
    """A serialised JointState (little-endian plain CDR, what Fast DDS sends) as a view.

    Building the rclpy message (three Python objects and their fields) costs more than
    the estimator's own work on a pair; the node subscribes raw and reads the bytes
    here instead. Layout (XCDR1; alignment counted from the end of the 4-byte
    encapsulation header): ``header.stamp`` (int32 sec, uint32 nanosec),
    ``frame_id`` (uint32 length with NUL, bytes), ``name`` (uint32 count, then per
    string: align 4, uint32 length, bytes), then ``position``, ``velocity``, ``effort``
    (align 4, uint32 count, and for a non-empty array align 8 and the doubles).

    Returns ``None`` for any other encapsulation (big-endian, XCDR2) or bytes that do
    not parse; the caller then deserialises the message the usual way.
    """
    if len(data) < 16 or data[0] != 0 or data[1] != 1:
        return None
    try:
        sec, nanosec = _STAMP.unpack_from(data, 4)
        size = _U32.unpack_from(data, 12)[0]
        o = 16 + size  # after frame_id
        o += -(o - 4) % 4
        count = _U32.unpack_from(data, o)[0]
        o += 4
        names = []
        for _ in range(count):
            o += -(o - 4) % 4
            size = _U32.unpack_from(data, o)[0]
            o += 4
            if size < 1:
                return None
            names.append(data[o:o + size - 1].decode())
            o += size
        arrays: list[tuple[float, ...]] = []
        for _ in range(3):
            o += -(o - 4) % 4
            count = _U32.unpack_from(data, o)[0]
            o += 4
            if not count:
                arrays.append(())
                continue
            o += -(o - 4) % 8
            if o + 8 * count > len(data):  # a count the buffer cannot hold: not parsed
                return None
            doubles = _DOUBLES.get(count)
            if doubles is None:
                if len(_DOUBLES) >= _DOUBLES_CACHE:
                    _DOUBLES.clear()
                doubles = _DOUBLES.setdefault(count, struct.Struct(f'<{count}d'))
            arrays.append(doubles.unpack_from(data, o))
            o += 8 * count
    except (struct.error, UnicodeDecodeError, MemoryError):
        return None
    return JointStateView(sec * 1_000_000_000 + nanosec, names, *arrays)
