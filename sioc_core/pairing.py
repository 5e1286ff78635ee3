"""Pairing of state and control samples into consecutive time steps.

Shared by the live node and offline bag estimation, so both see the same pairs:

- :class:`StampPairer` matches a state and a control with the same stamp (exactly, or
  within ``slop``); an unpaired sample waits in a small bounded buffer and is dropped,
  counted, when it ages out.
- :class:`StepClock` decides whether a pair follows the previous one: a stamp gap
  above ``gap_factor`` periods (``period`` given, or learned from the stream and
  trusted only once confirmed) is a missing step, and the estimator must start a new
  sequence.

Stamps are integer nanoseconds. Nothing here knows about ROS.
"""

from __future__ import annotations

import statistics
from collections import Counter, deque
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Iterable

    from numpy.typing import NDArray

    Array = NDArray[np.float64]

__all__ = ['Pair', 'StampPairer', 'StepClock']


class Pair(NamedTuple):
    """A matched ``(x_k, u_k)`` with its stamp (ns)."""

    stamp: int
    x: Array
    u: Array


class StampPairer:
    """Match states and controls by stamp.

    Parameters
    ----------
    slop : float
        Largest stamp difference (s) still taken as the same step; 0 means exact.
    buffer : int
        Unpaired samples kept per stream; the oldest is dropped (and counted) beyond.
    max_age : float
        An unpaired sample older than this (s) than the newest stamp seen is dropped.

    Attributes
    ----------
    dropped : collections.Counter
        Samples dropped, by reason (``unpaired_state``, ``unpaired_control``,
        ``duplicate_stamp``, ``stamp_backwards``).
    """

    def __init__(self, slop: float = 0.0, buffer: int = 10, max_age: float = 1.0) -> None:
        if slop < 0.0 or buffer < 1 or max_age <= 0.0:
            msg = f'bad pairer settings slop={slop}, buffer={buffer}, max_age={max_age}'
            raise ValueError(msg)
        self.slop_ns = round(slop * 1e9)
        self.buffer = int(buffer)
        self.max_age_ns = round(max_age * 1e9)
        self._waiting: dict[str, deque[tuple[int, Array]]] = {
            'state': deque(), 'control': deque()}
        self._last_paired: int | None = None
        self._newest = -(2**63)
        self.dropped: Counter[str] = Counter()

    def reset(self) -> None:
        """Drop everything waiting (not counted) and forget the last stamp."""
        for queue in self._waiting.values():
            queue.clear()
        self._last_paired = None
        self._newest = -(2**63)

    def add_state(self, stamp: int, x: Array) -> list[Pair]:
        """Offer a state; returns the pairs it completed (zero or one)."""
        return self._add('state', 'control', stamp, x)

    def add_control(self, stamp: int, u: Array) -> list[Pair]:
        """Offer a control; returns the pairs it completed (zero or one)."""
        return self._add('control', 'state', stamp, u)

    def _add(self, kind: str, other: str, stamp: int, value: Array) -> list[Pair]:
        if self._last_paired is not None and stamp <= self._last_paired:
            reason = 'duplicate_stamp' if stamp == self._last_paired else 'stamp_backwards'
            self.dropped[reason] += 1
            return []
        mine = self._waiting[kind]
        if any(s == stamp for s, _ in mine):
            self.dropped['duplicate_stamp'] += 1
            return []
        self._newest = max(self._newest, stamp)
        self._expire()
        theirs = self._waiting[other]
        match = None
        for i, (s, v) in enumerate(theirs):
            if abs(s - stamp) <= self.slop_ns and (match is None
                                                   or abs(s - stamp) < abs(match[1] - stamp)):
                match = (i, s, v)
        if match is None:
            mine.append((stamp, value))
            if len(mine) > self.buffer:
                mine.popleft()
                self.dropped[f'unpaired_{kind}'] += 1
            return []
        i, s, v = match
        # everything older than the match in the other stream can never pair now
        for _ in range(i):
            theirs.popleft()
            self.dropped[f'unpaired_{other}'] += 1
        theirs.popleft()
        stamp_pair = min(stamp, s)
        while mine and mine[0][0] < stamp_pair:
            mine.popleft()
            self.dropped[f'unpaired_{kind}'] += 1
        self._last_paired = max(stamp, s)
        x, u = (value, v) if kind == 'state' else (v, value)
        return [Pair(stamp_pair, x, u)]

    def _expire(self) -> None:
        for kind, queue in self._waiting.items():
            while queue and self._newest - queue[0][0] > self.max_age_ns:
                queue.popleft()
                self.dropped[f'unpaired_{kind}'] += 1

    @property
    def waiting(self) -> int:
        """Samples currently waiting for their partner."""
        return sum(len(q) for q in self._waiting.values())


class StepClock:
    """Decide whether consecutive pairs are consecutive time steps.

    Parameters
    ----------
    period : float, optional
        Sampling period (s). When not given it is learned from the stream (below).
    gap_factor : float
        A stamp difference above ``gap_factor * period`` is a missing step.
    window : int
        Number of recent stamp differences the learned period is made from.
    confirm : int
        Differences that must agree before a learned period is trusted.

    Notes
    -----
    A learned period is never trusted before it is confirmed. Stamp differences of a
    stream sampled every ``P`` are multiples ``k P`` (a hole only lengthens them), so
    the candidate is the median of the recent differences within ``gap_factor`` of the
    smallest one, and it is *confirmed* once ``confirm`` of them agree with it: a
    stream whose first differences all span holes would need that many of them in a
    row, with no single-step difference among them.

    :meth:`push` holds the pairs of a stream until its period is confirmed, then
    decides them all, so that without loss every pair gets the decision it would get
    with the period given (no pair is held longer than ``window`` pairs; one that has
    to go undecided starts a new sequence). :meth:`follows` decides at once (``False``
    while the period is unconfirmed).

    Once confirmed, a learned period is revised only on evidence: a difference below
    ``period / gap_factor`` breaks the sequence (shorter than one step: the period was
    a multiple of the true one, or the stream got faster) and ``confirm`` such
    differences make their cluster the period; ``window`` consecutive differences
    above ``gap_factor * period`` (the stream got slower) make the clock learn anew.

    Attributes
    ----------
    gaps : int
        Missing steps found (differences above ``gap_factor`` periods).
    irregular : int
        Differences below ``period / gap_factor`` (learned period only) or not positive.
    unconfirmed : int
        Pairs that started a new sequence because no period was confirmed in time.
    """

    def __init__(self, period: float | None = None, gap_factor: float = 1.5,
                 window: int = 30, confirm: int = 6) -> None:
        if period is not None and not period > 0.0:
            msg = f'period must be positive, got {period}'
            raise ValueError(msg)
        if not gap_factor > 1.0:
            msg = f'gap_factor must exceed 1, got {gap_factor}'
            raise ValueError(msg)
        if confirm < 1 or window < confirm:
            msg = f'need 1 <= confirm <= window, got confirm={confirm}, window={window}'
            raise ValueError(msg)
        self.period_ns = None if period is None else round(period * 1e9)
        self.gap_factor = float(gap_factor)
        self.window = int(window)
        self.confirm = int(confirm)
        self._diffs: deque[int] = deque(maxlen=self.window)
        self._learned: float | None = None  # the confirmed learned period (ns)
        self._over = 0  # consecutive differences above gap_factor learned periods
        self._stale = False  # one-step differences arrived since the period was computed
        self._held: deque[tuple[Pair, int | None]] = deque()
        self._last: int | None = None
        self.gaps = 0
        self.irregular = 0
        self.unconfirmed = 0

    def reset(self) -> None:
        """Forget the last stamp and the held pairs (the next pair starts a sequence).

        The period (given or confirmed) is kept.
        """
        self._last = None
        self._held.clear()

    @property
    def period(self) -> float | None:
        """The period in use (s): given, confirmed, or ``None`` while unconfirmed."""
        if self._stale and self._learned is not None:
            self._refine(self._learned)
        ns = self.period_ns if self.period_ns is not None else self._learned
        return None if ns is None else ns * 1e-9

    @property
    def last(self) -> int | None:
        """Stamp of the last pair offered (held ones included), ``None`` after a reset."""
        return self._last

    @property
    def held(self) -> int:
        """Pairs :meth:`push` holds until the period is confirmed."""
        return len(self._held)

    def _cluster(self, diffs: Iterable[int]) -> tuple[float, int] | None:
        """Median and size of the differences within ``gap_factor`` of the smallest."""
        values = list(diffs)
        if not values:
            return None
        limit = self.gap_factor * min(values)
        members = [d for d in values if d <= limit]
        return float(statistics.median(members)), len(members)

    def _diff(self, stamp: int) -> int | None:
        last, self._last = self._last, stamp
        if last is None:
            return None
        diff = stamp - last
        if self.period_ns is None and diff > 0:
            self._diffs.append(diff)
        return diff

    def _try_confirm(self) -> bool:
        found = self._cluster(self._diffs)
        if found is None or found[1] < self.confirm:
            return False
        self._learned = found[0]
        self._over = 0
        self._stale = False
        return True

    def _judge(self, diff: int | None) -> bool:
        """Decision for a difference once a period is known (counts what it finds)."""
        if diff is None:
            return False
        if diff <= 0:
            self.irregular += 1
            return False
        if self.period_ns is not None:
            if diff > self.gap_factor * self.period_ns:
                self.gaps += 1
                return False
            return True
        period = self._learned
        if period is None:  # (push and follows judge only with a confirmed period)
            return False
        g = self.gap_factor
        if self._stale and not period / g <= diff <= g * period:
            period = self._refine(period)  # only a decision against a step needs it exact
        if diff < period / self.gap_factor:
            # shorter than one step: the period was a multiple of the true one, or the
            # stream got faster; `confirm` such differences make their cluster the period
            self.irregular += 1
            self._over = 0
            found = self._cluster(d for d in self._diffs if d < period / self.gap_factor)
            if found is not None and found[1] >= self.confirm:
                self._learned = found[0]
            return False
        if diff > self.gap_factor * period:
            self.gaps += 1
            self._over += 1
            if self._over >= self.window:  # a window of holes only: the stream got slower
                self._learned = None
                self._try_confirm()
            return False
        self._over = 0
        self._stale = True
        return True

    def _refine(self, period: float) -> float:
        """The confirmed period follows the recent one-step differences (jitter, drift)."""
        g = self.gap_factor
        members = [d for d in self._diffs if period / g <= d <= g * period]
        if members:
            self._learned = period = float(statistics.median(members))
        self._stale = False
        return period

    def follows(self, stamp: int) -> bool:
        """Record ``stamp``; ``True`` if it is the step right after the previous one.

        Decides at once: ``False`` while a learned period is unconfirmed.
        """
        diff = self._diff(stamp)
        if self.period_ns is None and self._learned is None and not self._try_confirm():
            return False
        return self._judge(diff)

    def push(self, pair: Pair) -> list[tuple[Pair, bool]]:
        """Offer the next pair; returns the pairs now decided, in order, with ``follows``.

        While a learned period is unconfirmed the pair is held; the pair that confirms
        it releases every held pair, each decided with the confirmed period.
        """
        diff = self._diff(pair.stamp)
        if self.period_ns is not None or self._learned is not None:
            return [(pair, self._judge(diff))]
        self._held.append((pair, diff))
        if self._try_confirm():
            out = [(p, self._judge(d)) for p, d in self._held]
            self._held.clear()
            return out
        if len(self._held) > self.window:
            oldest, _ = self._held.popleft()
            self.unconfirmed += 1
            return [(oldest, False)]
        return []

    def flush(self) -> list[tuple[Pair, bool]]:
        """Release the held pairs at the end of a stream, as far as they can be decided.

        With no confirmed period each starts a new sequence (counted in
        ``unconfirmed``).
        """
        out = []
        while self._held:
            pair, _ = self._held.popleft()
            self.unconfirmed += 1
            out.append((pair, False))
        return out
