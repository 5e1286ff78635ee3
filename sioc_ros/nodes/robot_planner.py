"""Robot planner ``robot_planner`` (console script ``robot_planner``): an arm on joint_states.

Reads the same problem file as the estimator; needs a URDF model (``system.urdf``).
Plans episodes of ``demo.episode_steps`` optimal pairs (``demo.steps`` when 0) with
Crocoddyl's FDDP on ``demo.q_true`` — the first from ``demo.x0``, then from random
starts of the same norm (seed ``demo.seed``) — in a worker process, ahead of time
(:class:`sioc_ros.pipeline.episodes.EpisodeSource`), and publishes them:

- ``joint_states`` (``sensor_msgs/JointState``): one message per pair with the
  ``position``, ``velocity`` and ``effort`` (``x = [q; v]``, ``u = τ``) of every joint
  of the URDF, in a random name order drawn anew for every message, plus the joints of
  ``demo.extra_joints`` (unrelated, random values) when given. Stamped with the pair's
  sample time ``t0 + k·dt`` (``system.dt``), published at ``demo.rate`` when given,
  else at ``1/dt``.
- ``true_weights`` once, transient-local, laid out as the estimator's ``~/weights``.

Between episodes the stamps leave a hole of ``max(2, ⌈input.gap_factor⌉)`` silent
sample times (longer if the next episode is not planned yet), so the estimator starts a
new cycle instead of intersecting across the jump to the next start. Optional Gaussian
measurement noise on the published values: ``noise.state_std`` / ``noise.control_std``
when the file has a noise section, else ``demo.noise_std``. With ``demo.max_steps`` it
exits (0) after that many pairs, once its reliable messages are acknowledged; with
``demo.wait_for_subscribers`` it starts once ``joint_states`` has that many subscribers.
"""

from __future__ import annotations

import math
import statistics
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
from sioc_core.robots import URDFModel
from sioc_ros.nodes.common import (
    LATCHED_QOS,
    collect_params,
    data_qos,
    node_problem,
    run,
    weights_message,
)
from sioc_ros.nodes.demo_lqr import LINGER
from sioc_ros.pipeline.demo_data import hole_ticks, measurement_stds
from sioc_ros.pipeline.episodes import EpisodeSource, Planned

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import NDArray
    from rclpy.impl.rcutils_logger import RcutilsLogger

    Array = NDArray[np.float64]

__all__ = ['NODE_NAME', 'RobotPlannerNode', 'main']

NODE_NAME = 'robot_planner'

#: Most samples one timer callback publishes to catch up after a late start.
MAX_BURST = 20


class RobotPlannerNode(Node):
    """Publishes Crocoddyl-optimal episodes of a URDF arm (see the module docstring).

    Attributes
    ----------
    model : URDFModel
    q_true : ndarray (n_f,)
    rate : float
        Sample times per second (``demo.rate``, default ``1/dt``).
    tick_ns : int
        Their spacing on the steady clock, ``1/rate`` in ns.
    period_ns : int
        Stamp step, ``dt`` in ns.
    published : int
        Pairs published so far.
    episodes : int
        Episodes started so far.
    skipped : int
        Episodes FDDP did not converge on (not published).
    max_burst : int
        Most sample times one timer callback found due (1: never late).
    finished : bool
        True once ``demo.max_steps`` pairs were published and acknowledged.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, automatically_declare_parameters_from_overrides=True,
                         **kwargs)
        #: The node's logger (``get_logger()``, typed: rclpy leaves it unannotated).
        self.log: RcutilsLogger = self.get_logger()  # type: ignore[no-untyped-call]
        given = collect_params(self)  # what the file or -p set (before any declaration)
        problem = node_problem(self)
        model = problem.model
        if not isinstance(model, URDFModel):
            raise ConfigError('system.urdf', 'the robot planner needs a URDF model '
                                             '(system.urdf), not a linear or user model')
        demo = problem.demo()
        if demo.q_switch is not None:
            raise ConfigError('demo.q_switch', 'not supported by the robot planner (demo_lqr '
                                               'and sioc simulate switch the weights)')
        p = problem.params
        self.model, self.q_true = model, demo.q_true
        self.dt = model.dt
        self.period_ns = round(model.dt * 1e9)
        self.rate = float(p['demo.rate']) if 'demo.rate' in given else 1.0 / model.dt
        self.tick_ns = round(1e9 / self.rate)
        self.steps = int(p['demo.episode_steps']) or demo.steps
        self.max_steps = int(p['demo.max_steps'])
        self.wait_for = int(p['demo.wait_for_subscribers'])
        self.hole = hole_ticks(float(p['input.gap_factor']))
        self.extra: list[str] = list(p.get('demo.extra_joints') or [])
        clash = sorted(set(self.extra) & set(model.joints))
        if clash:
            raise ConfigError('demo.extra_joints', f'{clash[0]!r} is a joint of the URDF')
        self.x_std, self.u_std = measurement_stds(problem)
        self.names_rng = np.random.default_rng([int(demo.seed), 2])
        self.noise_rng = np.random.default_rng([int(demo.seed), 1])
        self.published = 0
        self.episodes = 0
        self.skipped = 0
        self.max_burst = 0
        self.finished = False
        self.exit_code = 0
        self._current: Planned | None = None
        self._k = 0
        self._silent = 0
        self._tick = 0
        self._t0: int | None = None
        self._started_ns = self._last_ns = 0
        self._done_at: float | None = None

        self.pub = self.create_publisher(JointState, 'joint_states',
                                         data_qos(int(p['input.qos_depth'])))
        self.truth_pub = self.create_publisher(Float64MultiArray, 'true_weights', LATCHED_QOS)
        self.truth_pub.publish(weights_message(self.q_true, model.labels))
        self.source = EpisodeSource(model, self.q_true, demo.x0, self.steps, int(demo.seed))
        self._names = np.array(model.joints + self.extra)
        self.timer = self.create_timer(1.0 / self.rate, self.timer_callback)
        noise = (f'; noise std x {self.x_std.max():g}, u {self.u_std.max():g}'
                 if self.x_std.any() or self.u_std.any() else '')
        self.log.info(
            f'robot planner: {model.urdf.name} ({model.nv} joints), episodes of '
            f'{self.steps} FDDP pairs, dt {model.dt:g} s, at {self.rate:g} Hz on '
            f'{self.pub.topic_name}{noise}'
            + (f'; {self.max_steps} steps' if self.max_steps else ''))

    # ------------------------------------------------------------------ timer
    def timer_callback(self) -> None:
        """Every sample time now due on the steady clock: publish its pair or stay silent.

        A late timer (a loaded machine) catches up with a burst of at most
        :data:`MAX_BURST` samples, so the rate stays ``demo.rate`` on average and the
        stamps stay ``dt`` apart: no sample time is lost.
        """
        if self._done_at is not None:
            self._finish()
            return
        if self._t0 is None:
            if self.pub.get_subscription_count() < self.wait_for:
                return
            self._current = self._take()
            if self._current is None:
                return
            self._t0 = self.get_clock().now().nanoseconds
            self._started_ns = time.monotonic_ns()
        due = (time.monotonic_ns() - self._started_ns) // self.tick_ns + 1
        self.max_burst = max(self.max_burst, due - self._tick)
        for _ in range(min(due - self._tick, MAX_BURST)):
            self._sample()
            if self._done_at is not None or self.finished:
                return

    def _sample(self) -> None:
        """One sample time: the next pair of the episode, or a silent tick of a hole."""
        stamp = int(self._t0 or 0) + self._tick * self.period_ns
        self._tick += 1
        self._last_ns = time.monotonic_ns()
        if self._silent:
            self._silent -= 1
            return
        if self._current is None:
            self._current = self._take()
            if self._current is None:
                return  # the next episode is still being planned: the hole grows
        ep = self._current.episode
        self._publish(stamp, ep.xs[self._k], ep.us[self._k])
        self._k += 1
        self.published += 1
        if self.max_steps and self.published >= self.max_steps:
            self._done_at = time.monotonic()
            self._finish()
            return
        if self._k >= ep.xs.shape[0]:
            self._current = None
            self._silent = self.hole  # a stamp hole: the estimator starts a new cycle

    def _take(self) -> Planned | None:
        """The next converged planned episode (from its first pair); ``None`` if none is ready."""
        while True:
            try:
                planned = self.source.poll()
            except RuntimeError as exc:
                self.log.fatal(f'planning failed: {exc}')
                self.exit_code, self.finished = 1, True
                self.timer.cancel()
                return None
            if planned is None:
                return None
            if planned.episode.converged:
                self._k = 0
                self.episodes += 1
                return planned
            self.skipped += 1
            self.log.warning(
                f'episode {planned.index}: FDDP did not converge ({planned.episode.iterations}'
                f' iterations, stop {planned.episode.stop:.1e}); skipped')

    def _publish(self, stamp: int, x: Array, u: Array) -> None:
        nv = self.model.nv
        q, v = x[:nv], x[nv:]
        if self.x_std.any():
            q = q + self.noise_rng.normal(0.0, self.x_std[:nv])
            v = v + self.noise_rng.normal(0.0, self.x_std[nv:])
        if self.u_std.any():
            u = u + self.noise_rng.normal(0.0, self.u_std)
        extra = self.names_rng.normal(size=(3, len(self.extra)))
        position = np.concatenate((q, extra[0]))
        velocity = np.concatenate((v, extra[1]))
        effort = np.concatenate((u, extra[2]))
        order = self.names_rng.permutation(self._names.shape[0])
        msg = JointState()
        msg.header.stamp = Time(sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000)
        msg.name = self._names[order].tolist()
        msg.position = position[order].tolist()
        msg.velocity = velocity[order].tolist()
        msg.effort = effort[order].tolist()
        self.pub.publish(msg)

    def _finish(self) -> None:
        """After the last pair: linger until acknowledged (at most ``LINGER`` s), then end."""
        acked = self.pub.wait_for_all_acked(Duration(seconds=0))
        if acked or time.monotonic() - float(self._done_at or 0.0) >= LINGER:
            self.timer.cancel()
            self.finished = True
            self.log.info(self.summary())

    def summary(self) -> str:
        """Pairs, episodes, achieved rate and FDDP planning times so far (one line)."""
        span = (self._last_ns - self._started_ns) * 1e-9  # first to last sample time
        plans = self.source.plan_seconds
        plan = (f'FDDP per episode median {1e3 * statistics.median(plans):.0f} ms, max '
                f'{1e3 * max(plans):.0f} ms' if plans else 'no episode planned')
        rate = (self._tick - 1) / span if span > 0.0 else math.nan
        return (f'published {self.published} pairs ({self.episodes} episodes, '
                f'{self.skipped} skipped) in {span:.2f} s: {rate:.1f} sample times/s '
                f'(target {self.rate:g}, largest catch-up {self.max_burst}); {plan}; done')

    def destroy_node(self) -> None:
        """Stop the planning process, then destroy the node."""
        self.source.close()
        super().destroy_node()  # type: ignore[no-untyped-call]  # (unannotated in rclpy)


def main(args: Sequence[str] | None = None) -> int:
    """Console script ``robot_planner`` (``ros2 run sioc_ros robot_planner --ros-args ...``)."""
    return run(RobotPlannerNode, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
