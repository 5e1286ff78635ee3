"""The weights and covariance messages (``std_msgs/Float64MultiArray``, labelled layouts)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import NDArray

__all__ = ['covariance_message', 'labels_of', 'matrix_of', 'weights_message']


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
