"""``sioc bag play``'s player services and ``sioc bag record``'s topic selection.

Player (node ``sioc_bag_player``), as ``ros2 bag play``'s player services but typed
``std_srvs/srv/Trigger`` (rosbag2_interfaces is not installable from pip):

- ``~/pause``, ``~/resume``: stop and continue playing; while paused, ``/clock`` stands
  still (published at its rate) and the timing of the rest is shifted by the pause;
- ``~/toggle_paused``;
- ``~/play_next``: while paused, publish the next message at once (``success`` false
  when not paused or at the end).

``--start-paused`` starts paused. Recorder: ``--all`` takes every topic that has a
publisher (hidden topics, a name part starting with ``_``, left out), ``--regex`` the
names that match (``re.search``), ``--exclude-regex`` drops names from either.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from collections.abc import Callable

    from rclpy.node import Node
    from std_srvs.srv import Trigger

__all__ = ['PlayStart', 'PlayerControl', 'topic_selector']


@dataclass(frozen=True)
class PlayStart:
    """How ``sioc bag play`` starts: paused (``--start-paused``), ``offset`` s into the bag."""

    paused: bool = False
    offset: float = 0.0


class PlayerControl:
    """Pause / resume / play-next state of the player, served over ``std_srvs/Trigger``.

    Parameters
    ----------
    node : Node
        The player's node; its services are spun by :meth:`sleep`.
    start : PlayStart
        Start paused (``--start-paused``); ``offset`` (``--start-offset``) becomes
        :attr:`offset_ns`, what each pass skips.
    """

    def __init__(self, node: Node, start: PlayStart | None = None) -> None:
        from std_srvs.srv import Trigger  # noqa: PLC0415

        start = start or PlayStart()
        paused = start.paused
        self.offset_ns = round(start.offset * 1e9)
        self.node = node
        self.paused = paused
        self.next_requested = False
        self.paused_at = time.monotonic() if paused else None
        self.services = [node.create_service(Trigger, f'~/{name}', callback)
                         for name, callback in (('pause', self._pause),
                                                ('resume', self._resume),
                                                ('toggle_paused', self._toggle),
                                                ('play_next', self._play_next))]

    def sleep(self, seconds: float) -> None:
        """Wait up to ``seconds``, serving the services meanwhile."""
        import rclpy  # noqa: PLC0415

        rclpy.spin_once(self.node, timeout_sec=max(0.0, seconds))

    def take_paused_time(self) -> float:
        """Seconds paused since the last call (the player shifts its timing by them)."""
        if self.paused_at is None:
            return 0.0
        now = time.monotonic()
        spent, self.paused_at = now - self.paused_at, now if self.paused else None
        return spent

    def _pause(self, request: Trigger.Request,
               response: Trigger.Response) -> Trigger.Response:
        del request
        if not self.paused:
            self.paused, self.paused_at = True, time.monotonic()
        response.success, response.message = True, 'paused'
        return response

    def _resume(self, request: Trigger.Request,
                response: Trigger.Response) -> Trigger.Response:
        del request
        if self.paused:
            self.paused = False  # paused_at stays until the player took the pause time
        response.success, response.message = True, 'playing'
        return response

    def _toggle(self, request: Trigger.Request,
                response: Trigger.Response) -> Trigger.Response:
        return (self._resume if self.paused else self._pause)(request, response)

    def _play_next(self, request: Trigger.Request,
                   response: Trigger.Response) -> Trigger.Response:
        del request
        if not self.paused:
            response.success, response.message = False, 'not paused'
        else:
            self.next_requested = True
            response.success, response.message = True, 'next message published'
        return response


def topic_selector(all_topics: bool, regex: str | None,
                   exclude: str | None) -> Callable[[str], bool] | None:
    """Whether a discovered topic is recorded (``None``: only the named topics are).

    Raises
    ------
    re.error
        A bad regular expression.
    """
    if not all_topics and regex is None:
        return None
    wanted = re.compile(regex) if regex is not None else None
    dropped = re.compile(exclude) if exclude is not None else None

    def select(topic: str) -> bool:
        if any(part.startswith('_') for part in topic.split('/')):
            return False  # hidden
        if dropped is not None and dropped.search(topic):
            return False
        return all_topics or (wanted is not None and wanted.search(topic) is not None)

    return select
