"""The signal flag of sioc's nodes and bag commands (:class:`Stop`)."""

from __future__ import annotations

import signal
import time
from typing import Any, ClassVar

__all__ = ['Stop']


class Stop:
    """SIGINT / SIGTERM as a flag the loops poll (rclpy's handlers off); truthy once set.

    rclpy's own handlers shut the context down from the signal, and the next rcl call
    of a loop that does not spin (publishing, matching counts) then raises
    ``RCLError: ... context is invalid``. Here the signal only sets :attr:`signal`;
    the loop ends, closes what it wrote and shuts ROS down itself. A second signal a few
    ms later (``ros2 launch`` forwards the terminal's Ctrl-C: two SIGINTs) only sets it
    again. Used by the nodes' :func:`~sioc_ros.nodes.common.run` and by the bag commands.
    """

    #: Set by a process that ends when its command returns (the ``sioc`` CLI): then
    #: :meth:`release` ignores further signals instead of handing them back to Python's
    #: handlers, where a late second Ctrl-C would raise ``KeyboardInterrupt`` at exit.
    process_exits_after: ClassVar[bool] = False

    def __init__(self) -> None:
        self.signal: int | None = None
        self._previous: dict[int, Any] = {}

    def __bool__(self) -> bool:
        return self.signal is not None

    def install(self) -> Stop:
        """Catch SIGINT and SIGTERM from now on (clears an earlier signal); returns ``self``."""
        self.signal = None
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handler)
        return self

    def restore(self) -> None:
        """Put the previous handlers back."""
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()

    def release(self) -> None:
        """At the end of a command: put the handlers back, or ignore further signals.

        :meth:`ignore_further` when the process ends right after
        (:attr:`process_exits_after`), else :meth:`restore`.
        """
        if Stop.process_exits_after:
            self._previous.clear()
            self.ignore_further()
        else:
            self.restore()

    def ignore_further(self) -> None:
        """Ignore SIGINT and SIGTERM from now on (a process that has cleaned up, ending).

        A Python handler does not survive the interpreter's exit, which puts the default
        back: a second signal landing then (launch's forwarded Ctrl-C, 3 ms after the
        terminal's) would kill the process with exit -2.
        """
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)

    def _handler(self, signum: int, frame: Any) -> None:
        del frame
        self.signal = signum

    def sleep(self, seconds: float) -> bool:
        """Sleep up to ``seconds`` in short steps; ``False`` as soon as a signal came."""
        end = time.monotonic() + seconds
        while not self:
            left = end - time.monotonic()
            if left <= 0.0:
                return True
            time.sleep(min(0.02, left))
        return False
