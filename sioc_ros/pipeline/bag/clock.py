"""The player's clock: bag time against the steady clock, and the ``/clock`` values."""

from __future__ import annotations

__all__ = ['PlayClock']


class PlayClock:
    """The bag time of ``sioc bag play``: when each message is due, and what ``/clock`` says.

    As rosbag2's player (``TimeControllerClock``), bag time advances with the steady
    clock from a reference: ``t = start + rate · (steady − steady₀)``, and a message of
    bag time ``t`` is due at ``steady₀ + (t − start) / rate``. The value published on
    ``/clock`` is, in addition, held:

    - never past the next message's time: a player running late (CPU load) holds the
      clock at that message until the message is out, so no subscriber sees the clock
      run ahead of data it has not received yet;
    - never backwards (each value is at least the previous one);
    - within ``[start, end]``, the times of the pass's first and last messages.

    Parameters
    ----------
    start, end : int
        Bag times (ns) of the first and last messages of a pass.
    rate : float
        Playback speed factor.
    steady : float
        Steady time (s) at which bag time ``start`` plays.
    """

    def __init__(self, start: int, end: int, rate: float, steady: float) -> None:
        self.start, self.end = int(start), max(int(end), int(start))
        self.rate = float(rate)
        self.steady0 = float(steady)
        self.last = self.start

    def due(self, stamp: int) -> float:
        """Steady time (s) at which the message of bag time ``stamp`` is due."""
        return self.steady0 + (stamp - self.start) / 1e9 / self.rate

    def tick(self, steady: float, next_stamp: int) -> int:
        """The ``/clock`` value at ``steady`` while the message ``next_stamp`` waits."""
        projected = self.start + round((steady - self.steady0) * self.rate * 1e9)
        return self._hold(min(projected, next_stamp))

    def reached(self, stamp: int) -> int:
        """The ``/clock`` value right before the message of bag time ``stamp`` goes out."""
        return self._hold(stamp)

    def _hold(self, value: int) -> int:
        self.last = max(self.last, min(max(value, self.start), self.end))
        return self.last
