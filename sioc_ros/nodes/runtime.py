"""The estimator's parameters that ``ros2 param set`` may change while it runs.

Every other problem-file key is read-only (the model, the features, the input wiring are
read at start). The keys of :data:`RUNTIME_KEYS`, when declared (a key with a value:
given or defaulted), are validated as at start (:func:`sioc_core.schema.validate`: type,
range) and, for the estimator's thresholds, by building the estimator they describe;
a refused value leaves the node unchanged and the ``SetParametersResult`` says why,
naming the key. Applied:

- ``diagnostics.period``: the diagnostics timer's period, at once;
- ``diagnostics.warn_after``: the WARN rule, from the next report;
- ``estimator.*`` thresholds: a new estimator with the new value replaces the running
  one, which starts afresh (the estimate so far is withdrawn, the reset counted and
  logged as from ``~/reset``): a threshold judges whole cycles.
"""

from __future__ import annotations

import dataclasses
import time
from typing import TYPE_CHECKING, Any

from rcl_interfaces.msg import SetParametersResult

from sioc_core.errors import ConfigError
from sioc_core.schema import validate
from sioc_ros.pipeline.params import KEYS

if TYPE_CHECKING:
    from collections.abc import Callable

    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.timer import Timer

    from sioc_ros.pipeline.live import LiveEstimator

__all__ = ['ESTIMATOR_KEYS', 'RUNTIME_KEYS', 'RuntimeParameters']

#: The estimator node's own keys: every problem-file key but the demo publisher's.
ESTIMATOR_KEYS = {name: key for name, key in KEYS.items() if not name.startswith('demo.')}

#: Keys settable while the estimator runs: the diagnostics and the estimators' thresholds.
RUNTIME_KEYS = ('diagnostics.period', 'diagnostics.warn_after', 'estimator.gap_min',
                'estimator.floor', 'estimator.max_error', 'estimator.robust_gap_min',
                'estimator.gamma', 'estimator.pd_tol', 'estimator.inv_tol',
                'estimator.data_precision')


class RuntimeParameters:
    """The ``add_on_set_parameters_callback`` of the estimator node (module docstring).

    Parameters
    ----------
    node : Node
        Where the callback is registered and the changes are logged.
    live : callable
        Returns the node's current :class:`~sioc_ros.pipeline.live.LiveEstimator`
        (``None`` while a lifecycle node is unconfigured: then nothing is applied).
    timer : callable
        Returns the node's current diagnostics timer (or ``None``).
    """

    def __init__(self, node: Node, live: Callable[[], LiveEstimator | None],
                 timer: Callable[[], Timer | None]) -> None:
        self.node = node
        self._live = live
        self._timer = timer
        node.add_on_set_parameters_callback(self.on_set)

    def on_set(self, params: list[Parameter]) -> SetParametersResult:
        """Validate every runtime key of the request, then apply them all (or none)."""
        live = self._live()
        changes = {p.name: p.value for p in params if p.name in RUNTIME_KEYS}
        if live is None or not changes:
            return SetParametersResult(successful=True)
        try:
            values = validate(changes, {name: KEYS[name] for name in changes})
            problem = dataclasses.replace(live.problem, params={**live.problem.params,
                                                               **values})
            thresholds = [n for n in values if n.startswith('estimator.')]
            estimator = problem.estimator() if thresholds else None
        except (ConfigError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=f'refused: {exc}')
        live.problem = problem
        settings = live.settings
        if 'diagnostics.warn_after' in values:
            settings = dataclasses.replace(settings,
                                           warn_after=float(values['diagnostics.warn_after']))
        if 'diagnostics.period' in values:
            period = float(values['diagnostics.period'])
            settings = dataclasses.replace(settings, diagnostics_period=period)
            timer = self._timer()
            if timer is not None:
                timer.timer_period_ns = round(period * 1e9)
        live.settings = settings
        said = ', '.join(f'{n}={_text(v)}' for n, v in values.items())
        if estimator is not None:
            live.estimator = estimator
            live.reset(time.monotonic())
            self.node.get_logger().info(f'{said}: the estimator starts afresh')
        else:
            self.node.get_logger().info(f'{said}: applied')
        return SetParametersResult(successful=True)


def _text(value: Any) -> str:
    return f'{value:g}' if isinstance(value, float) else str(value)
