"""How far the live estimator is behind its input: the lag of each pair it processed.

A pair's lag is ``now − stamp`` when its estimate was made, on the clock of the stamps
(the node's ROS clock). Its smallest value is the stamps' offset from that clock plus
the transport; what the lag has above it is the delay the estimator adds.
"""

from __future__ import annotations

__all__ = ['LagTracker']


class LagTracker:
    """The newest lag, its maximum since the previous report and its minimum.

    Attributes
    ----------
    lag : float or None
        Lag (s) of the newest pair processed.
    lag_min : float or None
        The smallest lag since the start or the last :meth:`reset`.
    """

    def __init__(self) -> None:
        self.lag: float | None = None
        self.lag_min: float | None = None
        self._lag_max: float | None = None  # since the previous report

    def note(self, lag: float) -> None:
        """A processed pair's lag (s)."""
        self.lag = lag
        self._lag_max = lag if self._lag_max is None else max(self._lag_max, lag)
        self.lag_min = lag if self.lag_min is None else min(self.lag_min, lag)

    def reset(self) -> None:
        """Forget the newest lag and the minimum (a new stream may have another offset)."""
        self.lag = self.lag_min = None

    def report(self, period: float | None) -> tuple[float | None, float | None, float | None]:
        """``(lag, lag_max, backlog)``; ``lag_max`` restarts after it.

        ``backlog = (lag − lag_min) / period``: the pairs an input at its ``period`` (s)
        had stamped after the newest processed one by the time that was estimated,
        queued or dropped (``None`` without a lag or a period).
        """
        lag_max, self._lag_max = self._lag_max, None
        backlog = (None if self.lag is None or self.lag_min is None or not period
                   else (self.lag - self.lag_min) / period)
        return self.lag, lag_max, backlog
