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
- ``true_weights`` once, transient-local, laid out as the estimator's ``~/weights``.

Optional Gaussian measurement noise (``demo.noise_std``) is added to the published x and
u only. It re-excites from a new random ``x0`` (norm ``‖demo.x0‖``, seed ``demo.seed``)
when ``‖x‖ < demo.min_norm`` or every ``demo.episode_steps`` steps. The jump is not a
step of the dynamics, so the publisher leaves a hole of ``max(2, ⌈gap_factor⌉)``
silent sample times before it: the estimator sees a missing step and starts a new
cycle instead of intersecting across the jump. With ``demo.max_steps`` it exits (0)
after that many pairs, once its reliable messages are acknowledged.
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
from sioc_core.simulate import dlqr_gain, lqr_step
from sioc_ros.nodes.common import (
    LATCHED_QOS,
    data_qos,
    node_problem,
    run,
    weights_message,
)
from sioc_ros.pipeline.live import InputSettings

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import NDArray

    Array = NDArray[np.float64]

__all__ = ['LINGER', 'NODE_NAME', 'DemoLqrNode', 'hole_ticks', 'main']

NODE_NAME = 'demo_lqr'

#: Seconds the publisher stays up after its last pair (``demo.max_steps``).
LINGER = 0.5


def hole_ticks(gap_factor: float) -> int:
    """Silent sample times before a re-excitation: the stamp gap exceeds ``gap_factor``."""
    return max(2, math.ceil(gap_factor))


class DemoLqrNode(Node):
    """Closed-loop LQR publisher (see the module docstring).

    Attributes
    ----------
    K : ndarray (m, n)
        LQR gain, ``u = clip(−K x)``.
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
        problem = node_problem(self)
        model = problem.linear
        if model is None:
            raise ConfigError('system.model', 'the demo publisher needs a linear system '
                                              '(system.n, m, A, B), not a user model')
        demo = problem.demo()
        p = problem.params
        InputSettings.from_params(p)  # the input.* rules the estimator applies (joint lists)
        self.model, self.box = model, problem.box
        self.K = dlqr_gain(model, demo.q_true)
        self.q_true = demo.q_true
        self.mode = str(p['input.mode'])
        self.velocity = bool(p['input.velocity'])
        if self.velocity and model.n % 2:
            raise ConfigError('input.velocity',
                              f'needs an even state dimension n, got n={model.n}')
        self.noise_std = float(demo.noise_std)
        self.rate = float(p['demo.rate'])
        self.period_ns = round(1e9 / self.rate)
        self.episode_steps = int(p['demo.episode_steps'])
        self.min_norm = float(p['demo.min_norm'])
        self.max_steps = int(p['demo.max_steps'])
        self.wait_for = int(p['demo.wait_for_subscribers'])
        self.hole = hole_ticks(float(p['input.gap_factor']))
        self.x0_norm = float(np.linalg.norm(demo.x0)) or 1.0
        self.rng = np.random.default_rng(int(demo.seed))
        self.noise_rng = np.random.default_rng([int(demo.seed), 1])
        self.x: Array = np.array(demo.x0, dtype=float)
        self.published = 0
        self.episodes = 1
        self.finished = False
        self.exit_code = 0
        self._in_episode = 0
        self._silent = 0
        self._tick = 0
        self._t0: int | None = None
        self._done_at: float | None = None

        self._data_pubs = self._create_publishers(p, model.n, model.m)
        self.truth_pub = self.create_publisher(Float64MultiArray, 'true_weights', LATCHED_QOS)
        self.truth_pub.publish(weights_message(self.q_true, model.labels))
        self.timer = self.create_timer(1.0 / self.rate, self.timer_callback)
        topics = ', '.join(pub.topic_name for pub in self._data_pubs)
        self.get_logger().info(
            f'LQR demo: {self.mode} pairs at {self.rate:g} Hz on {topics}; '
            f'q_true = {self.q_true.tolist()}'
            + (f'; {self.max_steps} steps' if self.max_steps else ''))

    def _create_publishers(self, p: dict[str, Any], n: int, m: int) -> list[Any]:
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
        if self._silent:
            self._silent -= 1
            return
        x = self.x
        u, self.x = lqr_step(self.model, self.K, x, self.box)  # u = clip(−K x), x⁺ = Ax + Bu
        x_obs, u_obs = x, u
        if self.noise_std > 0.0:
            x_obs = x + self.noise_rng.normal(0.0, self.noise_std, x.shape)
            u_obs = u + self.noise_rng.normal(0.0, self.noise_std, u.shape)
        self._publish(stamp, x_obs, u_obs)
        self.published += 1
        self._in_episode += 1
        if self.max_steps and self.published >= self.max_steps:
            self._done_at = time.monotonic()
            self._finish()
            return
        if ((self.episode_steps and self._in_episode >= self.episode_steps)
                or float(np.linalg.norm(self.x)) < self.min_norm):
            self._reexcite()

    def _reexcite(self) -> None:
        direction = self.rng.normal(size=self.model.n)
        self.x = direction * (self.x0_norm / float(np.linalg.norm(direction)))
        self._in_episode = 0
        self._silent = self.hole  # a stamp hole: the estimator starts a new cycle
        self.episodes += 1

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
            self.get_logger().info(f'published {self.published} pairs '
                                   f'({self.episodes} episodes); done')


def main(args: Sequence[str] | None = None) -> int:
    """Console script ``demo_lqr`` (``ros2 run sioc_ros demo_lqr --ros-args ...``)."""
    return run(DemoLqrNode, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
