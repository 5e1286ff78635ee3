"""A trajectory of pairs ``(x_k, u_k)`` written as a bag the estimator node reads."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

import numpy as np

from sioc_ros.pipeline.bag.errors import BagError
from sioc_ros.pipeline.bag.messages import (
    CONTROL_TOPIC,
    MODE_TYPES,
    STATE_TOPIC,
    joint_state_cdr,
    multiarray_cdr,
)
from sioc_ros.pipeline.bag.progress import make_progress
from sioc_ros.pipeline.bag.writer import BagWriter

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import NDArray

    Array = NDArray[np.float64]

__all__ = ['DEFAULT_START_NS', 'BagLayout', 'write_trajectory']

#: First stamp of :func:`write_trajectory` unless given: 2023-11-14T22:13:20Z, fixed so
#: that the same trajectory gives the same bag.
DEFAULT_START_NS = 1_700_000_000 * 1_000_000_000


@dataclass(frozen=True)
class BagLayout:
    """How :func:`write_trajectory` lays out the pairs in a bag.

    Attributes
    ----------
    state_topic, control_topic : str
        Topics (default ``/state``, ``/control``).
    period : float
        Sampling period (s): step k is stamped ``start_ns + k * period``.
    start_ns : int
        Stamp of step 0 (ns since the epoch).
    mode : {'stamped', 'array'}
        ``stamped``: ``sensor_msgs/msg/JointState``, x in ``position``, u in ``effort``,
        both stamped ``header.stamp``. ``array``: ``std_msgs/msg/Float64MultiArray``.
    state_names, control_names : tuple of str
        Joint names (empty: ``x1..xn`` and ``u1..um``).
    """

    state_topic: str = STATE_TOPIC
    control_topic: str = CONTROL_TOPIC
    period: float = 0.1
    start_ns: int = DEFAULT_START_NS
    mode: str = 'stamped'
    state_names: tuple[str, ...] = ()
    control_names: tuple[str, ...] = ()


def write_trajectory(path: str | Path, xs: Array, us: Array, *,
                     layout: BagLayout | None = None, steps: Sequence[int] | None = None,
                     storage: str | None = None, progress: bool | None = None,
                     stream: TextIO | None = None) -> Path:
    """Write pairs ``(x_k, u_k)`` as a rosbag2 the estimator node (and ``ros2 bag``) reads.

    Parameters
    ----------
    path : str or Path
        ``run.mcap`` / ``run.db3`` (one file) or a directory name; must not exist.
    xs : ndarray (K, n)
    us : ndarray (K, m)
    layout : BagLayout, optional
        Topics, stamps, message types and names (default: :class:`BagLayout`).
    steps : sequence of int, optional
        Step labels (default ``0..K-1``); a jump leaves a hole in the stamps, which the
        estimator sees as a missing step, as with a CSV.
    storage : {'mcap', 'sqlite3'}, optional
        For a directory bag (default mcap).
    progress : bool, optional
        Progress on ``stream`` (default stderr); ``None``: on a terminal, or in a log for
        at least :data:`PROGRESS_MIN_MESSAGES` messages.

    Returns
    -------
    Path
        The bag written. Each message's receive time (the bag timestamp) is its stamp.
    """
    lay = layout if layout is not None else BagLayout()
    period, mode = lay.period, lay.mode
    state_topic, control_topic = lay.state_topic, lay.control_topic
    xa = np.asarray(xs, dtype=np.float64)
    ua = np.asarray(us, dtype=np.float64)
    if xa.ndim != 2 or ua.ndim != 2 or xa.shape[0] != ua.shape[0]:
        msg = f'xs and us must be 2-D with the same number of rows; got {xa.shape}, {ua.shape}'
        raise BagError(msg)
    if not period > 0.0:
        msg = f'period must be positive, got {period}'
        raise BagError(msg)
    if mode not in ('stamped', 'array'):
        msg = f"unknown mode {mode!r}; expected 'stamped' or 'array'"
        raise BagError(msg)
    labels = list(range(xa.shape[0])) if steps is None else [int(k) for k in steps]
    if len(labels) != xa.shape[0]:
        msg = f'{len(labels)} step labels for {xa.shape[0]} pairs'
        raise BagError(msg)
    x_names = list(lay.state_names) or [f'x{i + 1}' for i in range(xa.shape[1])]
    u_names = list(lay.control_names) or [f'u{i + 1}' for i in range(ua.shape[1])]
    period_ns = round(period * 1e9)
    msgtype = MODE_TYPES[mode]
    bar = make_progress(2 * len(labels), sys.stderr if stream is None else stream,
                        'writing', progress)
    with BagWriter(path, storage) as bag:
        bag.add_topic(state_topic, msgtype)
        bag.add_topic(control_topic, msgtype)
        for i, (k, x, u) in enumerate(zip(labels, xa, ua, strict=True)):
            stamp = int(lay.start_ns) + (k - labels[0]) * period_ns
            if mode == 'stamped':
                bag.write(state_topic, stamp, joint_state_cdr(stamp, x_names, position=x))
                bag.write(control_topic, stamp, joint_state_cdr(stamp, u_names, effort=u))
            else:
                bag.write(state_topic, stamp, multiarray_cdr(x))
                bag.write(control_topic, stamp, multiarray_cdr(u))
            if bar is not None:
                bar.update(2 * (i + 1), final=i + 1 == len(labels))
    return Path(path)
