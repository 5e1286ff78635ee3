"""The estimator's outputs: one dimension per pair, the latched estimate and its uncertainty."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float64MultiArray, UInt32

from sioc_ros.nodes.common import LATCHED_QOS, covariance_message, data_qos, weights_message
from sioc_ros.nodes.outputs import estimate_message

if TYPE_CHECKING:
    from collections.abc import Sequence

    from rclpy.node import Node
    from rclpy.publisher import Publisher

    from sioc_core.records import Estimate
    from sioc_ros.nodes.throttle import LogThrottle
    from sioc_ros.pipeline.live import LiveEstimator, Processed

__all__ = ['EstimatePublishers']


class EstimatePublishers:
    """The estimator node's publishers (:mod:`sioc_ros.nodes.estimator`) and what they send.

    ``~/intersection_dim`` per pair; ``~/estimate``, ``~/weights_std``,
    ``~/weights_covariance`` and ``~/weights`` per identification.

    Parameters
    ----------
    node : Node
        Where the publishers are created and the identifications logged.
    live : LiveEstimator
        The node's estimator (told of each identification).
    labels : sequence of str
        The weights' labels (every message's layout, in this order).
    depth : int
        Depth of ``~/intersection_dim`` (reliable, volatile: bursts of pairs).
    throttle : LogThrottle
        Limits the ``identified`` log lines.
    """

    def __init__(self, node: Node, live: LiveEstimator, labels: Sequence[str], depth: int,
                 throttle: LogThrottle) -> None:
        self.node, self.live, self.labels = node, live, list(labels)
        self._throttle = throttle
        self._size = live.N  # N = n + n_f: the dim of a cycle without constraints
        self._fqn = node.get_fully_qualified_name()
        # one UInt32 per pair: reliable (serves any subscriber), deep enough for bursts
        self.dim_pub = node.create_publisher(UInt32, '~/intersection_dim', data_qos(depth))
        # the latest estimate, latched for late subscribers
        self.weights_pub = node.create_publisher(Float64MultiArray, '~/weights', LATCHED_QOS)
        # its uncertainty (estimators that give one), latched the same way
        self.std_pub = node.create_publisher(Float64MultiArray, '~/weights_std', LATCHED_QOS)
        self.covariance_pub = node.create_publisher(Float64MultiArray, '~/weights_covariance',
                                                    LATCHED_QOS)
        # the latest estimate with its stamp, labels, std, covariance, dim, certificate
        self.estimate_pub = node.create_publisher(DiagnosticArray, '~/estimate', LATCHED_QOS)
        size = len(self.labels)
        self._dim = UInt32()  # the messages are reused
        self._weights = weights_message([0.0] * size, self.labels)
        self._std = weights_message([0.0] * size, self.labels)
        self._covariance = covariance_message(np.zeros((size, size)), self.labels)

    @property
    def entities(self) -> list[Publisher]:
        """The publishers (what a lifecycle node's deactivate destroys)."""
        return [self.dim_pub, self.weights_pub, self.std_pub, self.covariance_pub,
                self.estimate_pub]

    def publish(self, processed: list[Processed]) -> None:
        """One ``~/intersection_dim`` per pair; the estimate with each identification."""
        for item in processed:
            est = item.estimate
            dim = est.dim
            self._dim.data = self._size if dim is None else int(dim)  # as live.published_dim
            self.dim_pub.publish(self._dim)
            if est.change is not None:
                self.node.get_logger().warning(f'step {est.step}: {est.reason}; the weights '
                                               'are estimated afresh')
            if est.identified and est.weights is not None:
                self._publish_estimate(est, item.pair.stamp)

    def _publish_estimate(self, est: Estimate, stamp: int) -> None:
        """``~/weights``, and its std and covariance first when the estimate has them.

        ``~/estimate`` first: all of it in one stamped message (the pair's ``stamp``, ns).
        """
        self.estimate_pub.publish(estimate_message(est, stamp, self.labels, self._fqn,
                                                   self._size))
        if est.std is not None and est.covariance is not None:
            self._std.data = est.std.tolist()
            self._covariance.data = est.covariance.reshape(-1).tolist()
            self.std_pub.publish(self._std)
            self.covariance_pub.publish(self._covariance)
        self._weights.data = est.weights.tolist() if est.weights is not None else []
        self.weights_pub.publish(self._weights)
        self.live.mark_identified(time.monotonic())
        if self._throttle('identified'):
            q = ', '.join(f'{w:.6g}' for w in self._weights.data)
            std = ('' if est.std is None else
                   f' ± [{", ".join(f"{1.96 * s:.2g}" for s in est.std)}] (1.96 std)')
            stats = ''.join(f'{k} {v:.3g}, ' for k, v in (est.stats or {}).items())
            self.node.get_logger().info(f'identified q = [{q}]{std} ({stats}'
                                        f'{est.steps_in_cycle} steps in cycle)')
