"""The player's ``/clock``: held at the start while it waits, ticking while a message waits.

The bag time itself (when a message is due, what ``/clock`` may say) is
:class:`sioc_ros.pipeline.bag.PlayClock`; these publish it.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rclpy.publisher import Publisher

    from sioc_ros.nodes.bag_control import PlayerControl
    from sioc_ros.nodes.signals import Stop
    from sioc_ros.pipeline.bag import PlayClock

__all__ = ['HeldClock', 'Ticker', 'publish_clock']


class HeldClock:
    """``/clock`` held at the bag's start while the player waits (subscribers, ``--delay``).

    A ``use_sim_time`` subscriber (a recorder with sim time waits for ``/clock`` before it
    subscribes, as rosbag2's) sees the clock start before any message.
    """

    def __init__(self, pub: Publisher | None, start: int, hz: float | None) -> None:
        self.pub, self.start = pub, int(start)
        self.period = 1.0 / hz if hz else 0.0
        self.next = 0.0

    def __call__(self) -> None:
        """Publish the held clock if a period has passed since the last time."""
        now = time.monotonic()
        if self.pub is not None and now >= self.next:
            publish_clock(self.pub, self.start)
            self.next = now + self.period

    def wait(self, seconds: float, stop: Stop) -> bool:
        """Sleep ``seconds`` holding the clock; ``False`` if a signal came."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self()
            if not stop.sleep(min(0.02, max(0.0, end - time.monotonic()))):
                return False
        return not stop


def publish_clock(pub: Publisher, ns: int) -> None:
    """Publish bag time ``ns`` on ``/clock`` (``rosgraph_msgs/msg/Clock``)."""
    from rosgraph_msgs.msg import Clock  # noqa: PLC0415

    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = int(ns // 1_000_000_000), int(ns % 1_000_000_000)
    pub.publish(msg)


class Ticker:
    """``/clock`` ticks at ``hz`` while the player waits for a message to be due."""

    def __init__(self, pub: Publisher | None, hz: float | None) -> None:
        self.pub = pub
        self.period = 1.0 / hz if (hz and pub is not None) else None
        self.next = time.monotonic()

    def wait(self, bag_clock: PlayClock, stamp: int, stop: Stop,
             control: PlayerControl | None = None) -> None:
        """Until the message of bag time ``stamp`` is due (or a signal), ticking.

        While ``control`` is paused the clock stands still and the due times move on
        with the pause; ``play_next`` makes the message due at once.
        """
        while not stop:
            now = time.monotonic()
            if control is not None:
                bag_clock.steady0 += control.take_paused_time()
                if control.paused and control.next_requested:
                    control.next_requested = False
                    bag_clock.steady0 = now - (stamp - bag_clock.start) / 1e9 / bag_clock.rate
                    return
            paused = control is not None and control.paused
            if self.period is not None and self.pub is not None and now >= self.next:
                value = bag_clock.last if paused else bag_clock.tick(now, stamp)
                publish_clock(self.pub, value)
                self.next = max(self.next + self.period, now)  # no burst after a stall
            target = float('inf') if paused else bag_clock.due(stamp)
            if now >= target:
                return
            wake = target if self.period is None else min(target, self.next)
            pause = min(0.02, max(0.0, wake - now))
            if control is None:
                time.sleep(pause)
            else:
                control.sleep(pause)  # serves the player's services

