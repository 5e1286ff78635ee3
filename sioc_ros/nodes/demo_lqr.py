"""Demo LQR publisher ``demo_lqr`` (console script ``demo_lqr``): optimal pairs to estimate.

Reads the same problem file as the estimator. Simulates ``x⁺ = A x + B u`` with
``u = clip(−K x)``, ``K`` from ``control.dlqr`` on ``demo.q_true`` (the data of the
paper's eqs. 19-20), and publishes each pair at ``demo.rate``:

- ``state`` and ``control``, in the estimator's ``input.mode``: ``JointState``
  (``position`` [+ ``velocity``], ``effort``; both stamped with the step's sample time
  ``t0 + k / rate``; joints named ``input.state_joints`` / ``input.control_joints``
  when given, else ``x1 …``, ``u1 …``) or ``Float64MultiArray``;
- in ``joint_states`` mode one ``joint_states`` topic instead, as a robot driver
  publishes it: one JointState per step naming every joint of both lists once
  (``position`` [+ ``velocity``] of the state joints, ``effort`` of the control joints,
  NaN where a joint has no such value);
- ``true_weights``, transient-local, laid out as the estimator's ``~/weights``: at
  the start, and again when the weights switch (``demo.switch_step``).

The pairs are :class:`sioc_ros.pipeline.demo_data.LqrStream`'s (ROS-free, so tests take
the same stream offline). Optional Gaussian measurement noise is added to the published x
and u only: the ``noise`` section's stds (``noise.state_std``, ``noise.control_std``:
the noise the noisy-data estimator is then told), else ``demo.noise_std``. From pair
``demo.switch_step`` on, the gain is that of ``demo.q_switch`` (from the state reached)
and ``true_weights`` is published again with them. It re-excites from a new random
``x0`` (norm ``‖demo.x0‖``, seed ``demo.seed``) when ``‖x‖ < demo.min_norm`` or every
``demo.episode_steps`` steps. The jump is not a step of the dynamics, so the publisher
leaves a hole of ``max(2, ⌈gap_factor⌉)`` silent sample times before it: the estimator
sees a missing step and starts a new cycle instead of intersecting across the jump. With
``demo.max_steps`` it exits (0) after that many pairs, once its reliable messages are
acknowledged.
"""

from __future__ import annotations

import math
import sys
import time
from typing import TYPE_CHECKING, Any

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from sioc_core.errors import ConfigError
from sioc_ros.nodes.common import (
    LATCHED_QOS,
    data_qos,
    node_problem,
    run,
    weights_message,
)
from sioc_ros.pipeline.demo_data import LqrStream, hole_ticks
from sioc_ros.pipeline.live import InputSettings

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import NDArray
    from rclpy.impl.rcutils_logger import RcutilsLogger
    from rclpy.publisher import Publisher

    Array = NDArray[np.float64]

__all__ = ['LINGER', 'NODE_NAME', 'DemoLqrNode', 'hole_ticks', 'main']

NODE_NAME = 'demo_lqr'

#: Seconds the publisher stays up after its last pair (``demo.max_steps``).
LINGER = 0.5


class DemoLqrNode(Node):
    """Closed-loop LQR publisher (see the module docstring).

    Attributes
    ----------
    stream : LqrStream
        The pairs (gain, true state, noise, re-excitation, weight switch).
    K : ndarray (m, n)
        LQR gain of the current weights, ``u = clip(−K x)``.
    x : ndarray (n,)
        True (noise-free) state of the next step.
    published : int
        Pairs published so far.
    episodes : int
        Initial states used so far (1 + re-excitations).
    finished : bool
        True once ``demo.max_steps`` pairs were published and acknowledged.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, automatically_declare_parameters_from_overrides=True,
                         **kwargs)
        #: The node's logger (``get_logger()``, typed: rclpy leaves it unannotated).
        self.log: RcutilsLogger = self.get_logger()  # type: ignore[no-untyped-call]
        problem = node_problem(self)
        model = problem.linear
        if model is None:
            raise ConfigError('system.model', 'the demo publisher needs a linear system '
                                              '(system.n, m, A, B), not a user model')
        p = problem.params
        InputSettings.from_params(p)  # the input.* rules the estimator applies (joint lists)
        self.model = model
        self.stream = LqrStream(problem, hole_ticks(float(p['input.gap_factor'])))
        self.labels = list(model.labels)
        self.mode = str(p['input.mode'])
        self.velocity = bool(p['input.velocity'])
        if self.velocity and model.n % 2:
            raise ConfigError('input.velocity',
                              f'needs an even state dimension n, got n={model.n}')
        self.rate = float(p['demo.rate'])
        self.period_ns = round(1e9 / self.rate)
        self.max_steps = int(p['demo.max_steps'])
        self.wait_for = int(p['demo.wait_for_subscribers'])
        self.finished = False
        self.exit_code = 0
        self._tick = 0
        self._t0: int | None = None
        self._done_at: float | None = None

        self._data_pubs = self._create_publishers(p, model.n, model.m)
        self.truth_pub = self.create_publisher(Float64MultiArray, 'true_weights', LATCHED_QOS)
        self._truth = self.stream.q
        self.truth_pub.publish(weights_message(self._truth, self.labels))
        self.timer = self.create_timer(1.0 / self.rate, self.timer_callback)
        topics = ', '.join(pub.topic_name for pub in self._data_pubs)
        demo, stream = self.stream.demo, self.stream
        noise = (f'; noise std x {stream.x_std.tolist()}, u {stream.u_std.tolist()}'
                 if stream.x_std.any() or stream.u_std.any() else '')
        switch = (f'; q = {demo.q_switch.tolist()} from pair {demo.switch_step}'
                  if demo.q_switch is not None else '')
        self.log.info(
            f'LQR demo: {self.mode} pairs at {self.rate:g} Hz on {topics}; '
            f'q_true = {demo.q_true.tolist()}{switch}{noise}'
            + (f'; {self.max_steps} steps' if self.max_steps else ''))

    @property
    def K(self) -> Array:
        """The gain of the current weights."""
        return self.stream.K

    @property
    def x(self) -> Array:
        """The true state of the next pair."""
        return self.stream.x

    @property
    def published(self) -> int:
        """Pairs published so far."""
        return self.stream.published

    @property
    def episodes(self) -> int:
        """Initial states used so far."""
        return self.stream.episodes

    def _create_publishers(self, p: dict[str, Any], n: int, m: int) -> list[Publisher]:
        """The data publishers of ``input.mode``, joints named as the estimator reads them."""
        depth = int(p['input.qos_depth'])
        half = n // 2 if self.velocity else n
        self._x_names = list(p['input.state_joints'] or [f'x{i + 1}' for i in range(half)])
        self._u_names = list(p['input.control_joints'] or [f'u{i + 1}'
                                                          for i in range(m)])
        if len(self._x_names) != half:
            raise ConfigError('input.state_joints', f'{len(self._x_names)} joints, but the '
                                                    f'state has {half} positions')
        if len(self._u_names) != m:
            raise ConfigError('input.control_joints', f'{len(self._u_names)} joints, but '
                                                      f'm={m}')
        self.state_pub: Any = None
        self.control_pub: Any = None
        self.joint_pub: Any = None
        if self.mode == 'joint_states':
            self._all_names = list(dict.fromkeys(self._x_names + self._u_names))
            self._x_at = [self._all_names.index(j) for j in self._x_names]
            self._u_at = [self._all_names.index(j) for j in self._u_names]
            self.joint_pub = self.create_publisher(JointState, 'joint_states',
                                                   data_qos(depth))
        else:
            msg_type = JointState if self.mode == 'stamped' else Float64MultiArray
            self.state_pub = self.create_publisher(msg_type, 'state', data_qos(depth))
            self.control_pub = self.create_publisher(msg_type, 'control', data_qos(depth))
        return [pub for pub in (self.state_pub, self.control_pub, self.joint_pub)
                if pub is not None]

    def _subscribers_ready(self) -> bool:
        return all(pub.get_subscription_count() >= self.wait_for for pub in self._data_pubs)

    def timer_callback(self) -> None:
        """One sample time: publish the pair (or stay silent in a hole), step the system."""
        if self._done_at is not None:
            self._finish()
            return
        if self._t0 is None:
            if not self._subscribers_ready():
                return
            self._t0 = self.get_clock().now().nanoseconds
        stamp = self._t0 + self._tick * self.period_ns
        self._tick += 1
        q = self.stream.q
        if q is not self._truth:  # the weights switch with this pair: say so first
            self._truth = q
            self.truth_pub.publish(weights_message(q, self.labels))
            self.log.info(f'pair {self.published}: the weights switch to {q.tolist()}')
        pair = self.stream.tick()
        if pair is None:  # a hole before a re-excitation
            return
        self._publish(stamp, *pair)
        if self.max_steps and self.published >= self.max_steps:
            self._done_at = time.monotonic()
            self._finish()

    def _publish(self, stamp: int, x: Array, u: Array) -> None:
        if self.mode == 'joint_states':
            msg = JointState()
            msg.header.stamp = Time(sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000)
            msg.name = self._all_names
            size = len(self._all_names)
            position, velocity, effort = [math.nan] * size, [math.nan] * size, [math.nan] * size
            half = len(self._x_names)
            for k, at in enumerate(self._x_at):
                position[at] = float(x[k])
                if self.velocity:
                    velocity[at] = float(x[half + k])
            for k, at in enumerate(self._u_at):
                effort[at] = float(u[k])
            msg.position, msg.effort = position, effort
            if self.velocity:
                msg.velocity = velocity
            self.joint_pub.publish(msg)
            return
        if self.mode == 'stamped':
            t = Time(sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000)
            state = JointState()
            state.header.stamp = t
            state.name = self._x_names
            if self.velocity:
                half = self.model.n // 2
                state.position, state.velocity = x[:half].tolist(), x[half:].tolist()
            else:
                state.position = x.tolist()
            control = JointState()
            control.header.stamp = t
            control.name = self._u_names
            control.effort = u.tolist()
        else:
            state, control = Float64MultiArray(), Float64MultiArray()
            state.data, control.data = x.tolist(), u.tolist()
        self.state_pub.publish(state)
        self.control_pub.publish(control)

    def _finish(self) -> None:
        """After the last pair: linger until acknowledged (at most ``LINGER`` s), then end.

        Fast DDS acknowledges on its heartbeat (seconds), so the wait is bounded; on a
        healthy link the last messages were delivered long before.
        """
        acked = all(pub.wait_for_all_acked(Duration(seconds=0)) for pub in self._data_pubs)
        if acked or time.monotonic() - float(self._done_at or 0.0) >= LINGER:
            self.timer.cancel()
            self.finished = True
            self.log.info(f'published {self.published} pairs ({self.episodes} episodes); done')


def main(args: Sequence[str] | None = None) -> int:
    """Console script ``demo_lqr`` (``ros2 run sioc_ros demo_lqr --ros-args ...``)."""
    return run(DemoLqrNode, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
