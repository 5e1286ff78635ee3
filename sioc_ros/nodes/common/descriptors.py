"""The ``ParameterDescriptor`` of a problem-file key: type, doc, range, rule in words."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.parameter import Parameter

from sioc_core.schema import REQUIRED

if TYPE_CHECKING:
    from sioc_core.schema import Key

__all__ = ['PARAMETER_TYPES', 'descriptor_of']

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
