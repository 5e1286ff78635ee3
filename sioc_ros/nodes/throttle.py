"""A log throttle cheap enough for the estimator's hot path (:class:`LogThrottle`)."""

from __future__ import annotations

import time

__all__ = ['LOG_EVERY', 'LogThrottle']

#: Seconds between two log lines of the same kind (identifications, dropped messages).
LOG_EVERY = 5.0


class LogThrottle:
    """True at most once per ``every`` seconds for each kind of log line.

    rclpy's ``throttle_duration_sec`` inspects the caller's frame on every call (about
    a millisecond), even when it then prints nothing: the hot path throttles first.
    """

    def __init__(self, every: float = LOG_EVERY) -> None:
        self.every = float(every)
        self._logged: dict[str, float] = {}  # kind → monotonic time of the last log line

    def __call__(self, kind: str) -> bool:
        """Whether a line of ``kind`` may be logged now (then the next one waits)."""
        now = time.monotonic()
        if now - self._logged.get(kind, -self.every) < self.every:
            return False
        self._logged[kind] = now
        return True
