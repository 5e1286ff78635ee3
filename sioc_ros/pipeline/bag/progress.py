"""Progress of a bag operation, on stderr: a bar on a terminal, lines per 10 % in a log."""

from __future__ import annotations

import time
from typing import Any, TextIO

__all__ = ['PROGRESS_MIN_MESSAGES', 'Progress', 'make_progress']

#: Bags with at least this many messages show a progress bar by default.
PROGRESS_MIN_MESSAGES = 10_000


class Progress:
    """Progress of a bag operation on a stream (stderr), never on stdout.

    On a terminal a ``tqdm`` bar (count, rate, ETA; a plain counter with its rate when
    ``total`` is unknown); elsewhere (a log, a pipe) one line per 10 % with the rate
    and the time left, so that logs stay readable.
    """

    def __init__(self, total: int | None, stream: TextIO, label: str = 'bag',
                 unit: str = 'msgs') -> None:
        self.total = None if total is None else max(int(total), 1)
        self.stream = stream
        self.label = label
        self.unit = unit
        self.tty = bool(getattr(stream, 'isatty', lambda: False)())
        self._start = time.monotonic()
        self._decile = -1
        self._bar: Any = None
        if self.tty:
            from tqdm import tqdm  # noqa: PLC0415

            self._bar = tqdm(total=self.total, file=stream, desc=label, unit=f' {unit}',
                             mininterval=0.2, dynamic_ncols=True, leave=True)

    def update(self, done: int, final: bool = False) -> None:
        """Show ``done`` units so far (``final``: the last call)."""
        if self._bar is not None:
            self._bar.update(done - self._bar.n)
            if final:
                self._bar.close()
            return
        if self.total is None:
            return
        frac = min(done / self.total, 1.0)
        decile = int(10 * frac)
        if decile in (self._decile, 0) and not final:
            return
        self._decile = decile
        elapsed = time.monotonic() - self._start
        rate = done / elapsed if elapsed > 0 else 0.0
        left = (self.total - done) / rate if rate > 0 else 0.0
        self.stream.write(f'{self.label}: {100 * frac:5.1f}% {done}/{self.total} {self.unit}, '
                          f'{rate:.0f} {self.unit}/s, ETA {_clock_text(left)}\n')
        self.stream.flush()

    def note(self, text: str) -> None:
        """A short text after a terminal bar (e.g. the messages recorded so far)."""
        if self._bar is not None:
            self._bar.set_postfix_str(text, refresh=False)

    def close(self) -> None:
        """End a terminal bar (done, or an interrupted operation)."""
        if self._bar is not None:
            self._bar.close()


def make_progress(total: int | None, stream: TextIO, label: str = 'bag',
             show: bool | None = None) -> Progress | None:
    """A :class:`Progress` if wanted, else ``None``.

    Wanted: ``show``; by default on a terminal, or in a log for at least
    :data:`PROGRESS_MIN_MESSAGES` messages.
    """
    tty = bool(getattr(stream, 'isatty', lambda: False)())
    if show is None:
        show = tty or (total is not None and total >= PROGRESS_MIN_MESSAGES)
    return Progress(total, stream, label) if show else None


def _clock_text(seconds: float) -> str:
    minutes, secs = divmod(round(seconds), 60)
    return f'{minutes // 60}:{minutes % 60:02d}:{secs:02d}'
