"""The live estimator's intake: samples paired, pairs put in sequence, drops counted.

:class:`Intake` turns converted state/control samples into decided pairs
``(pair, follows)`` for the estimator:

- ``stamped`` mode pairs by stamp (:class:`sioc_core.pairing.StampPairer`), ``array``
  mode in arrival order (:class:`ArrivalPairer`); a ``joint_states`` message is a pair
  by itself (:meth:`Intake.joint_state`);
- the step clock (:class:`sioc_core.pairing.StepClock`) decides whether a pair follows
  the previous one (``follows`` False after a stamp gap above ``gap_factor`` periods),
  holding the pairs until a learned period is confirmed;
- after a clock jump, samples stamped from before it are dropped for
  :data:`JUMP_WINDOW` s (:meth:`Intake.jumped`);
- every sample dropped on the way is counted by reason (:attr:`Intake.rejected`).
"""

from __future__ import annotations

import time
from collections import Counter
from typing import TYPE_CHECKING

from sioc_core.pairing import Pair, StampPairer, StepClock
from sioc_ros.pipeline.convert import REASONS

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from sioc_ros.pipeline.input_settings import InputSettings

    Array = NDArray[np.float64]

__all__ = ['DROP_REASONS', 'JUMP_WINDOW', 'ArrivalPairer', 'Decided', 'Intake']

#: Reasons a sample is dropped after conversion (pairing, estimator), in addition to
#: :data:`sioc_ros.pipeline.convert.REASONS`.
DROP_REASONS = ('unpaired_state', 'unpaired_control', 'duplicate_stamp', 'stamp_backwards',
                'estimator_error', 'before_clock_jump')

#: Seconds (steady) after a clock jump during which samples stamped from before it are
#: dropped (:meth:`Intake.jumped`): those still queued when it came.
JUMP_WINDOW = 1.0

#: A pair and whether it follows the previous one (False: it starts a new sequence).
Decided = tuple[Pair, bool]


class ArrivalPairer(StampPairer):
    """Pair states and controls in arrival order (``array`` mode: no stamps to match).

    The k-th waiting state pairs with the k-th waiting control; the pair carries the
    state's stamp (in the node: its publish time), used only to detect missing steps.
    Waiting is bounded as in :class:`sioc_core.pairing.StampPairer` (whose buffers,
    expiry and counters this reuses): beyond ``buffer`` samples, or ``max_age`` older
    than the newest sample, the oldest is dropped and counted (``unpaired_state`` /
    ``unpaired_control``).

    Arrival order assumes both streams are lossless and in step (one control per
    state); a lost sample shifts the pairing until its partner ages out. Use
    ``stamped`` mode when that cannot be trusted.
    """

    def __init__(self, buffer: int = 10, max_age: float = 1.0) -> None:
        super().__init__(0.0, buffer, max_age)

    def _add(self, kind: str, other: str, stamp: int, value: Array) -> list[Pair]:
        self._newest = max(self._newest, stamp)
        self._expire()
        theirs = self._waiting[other]
        if not theirs:
            mine = self._waiting[kind]
            mine.append((stamp, value))
            if len(mine) > self.buffer:
                mine.popleft()
                self.dropped[f'unpaired_{kind}'] += 1
            return []
        s, v = theirs.popleft()
        if kind == 'state':
            return [Pair(stamp, value, v)]
        return [Pair(s, v, value)]


class Intake:
    """Pairing, sequencing and the drop counters of one input stream.

    Parameters
    ----------
    settings : InputSettings
        ``mode`` picks the pairer; ``slop``, ``buffer``, ``max_age`` bound it;
        ``period`` and ``gap_factor`` set the step clock.

    Attributes
    ----------
    pairer : StampPairer or ArrivalPairer
    clock : StepClock
    last_stamp_gap : float or None
        Stamp difference (s) between the last two pairs sequenced (:meth:`sequence`).
    """

    def __init__(self, settings: InputSettings) -> None:
        s = settings
        self.pairer: StampPairer | ArrivalPairer = (
            StampPairer(s.slop, s.buffer, s.max_age) if s.mode == 'stamped'
            else ArrivalPairer(s.buffer, s.max_age))
        self.clock = StepClock(s.period, s.gap_factor)
        self.last_stamp_gap: float | None = None
        self._dropped: Counter[str] = Counter()  # conversion, joint_states, jump, estimator
        self._stale: tuple[int, float] | None = None  # (stamp above, until): jumped
        self._prev_stamp: int | None = None

    @property
    def rejected(self) -> Counter[str]:
        """Dropped samples by reason (conversion, pairing, estimator); every reason present."""
        out: Counter[str] = Counter(dict.fromkeys((*REASONS, *DROP_REASONS), 0))
        out.update(self._dropped)
        out.update(self.pairer.dropped)
        return out

    def drop(self, reason: str) -> None:
        """Count a sample (or a pair) dropped for ``reason``."""
        self._dropped[reason] += 1

    def state(self, stamp: int, x: Array) -> list[Decided]:
        """A converted state with its stamp (ns): the pairs it decides."""
        if self._stale is not None and self._before_jump(stamp):
            return []
        return self._push(self.pairer.add_state(stamp, x))

    def control(self, stamp: int, u: Array) -> list[Decided]:
        """A converted control with its stamp (ns): the pairs it decides."""
        if self._stale is not None and self._before_jump(stamp):
            return []
        return self._push(self.pairer.add_control(stamp, u))

    def joint_state(self, stamp: int, x: Array, u: Array) -> list[Decided]:
        """The state and control of one ``joint_states`` message: a pair by itself.

        A stamp not after the previous pair's is dropped (``duplicate_stamp`` /
        ``stamp_backwards``), as the stamp pairer does.
        """
        if self._stale is not None and self._before_jump(stamp):
            return []
        last = self.clock.last  # (held pairs included)
        if last is not None and stamp <= last:
            self.drop('duplicate_stamp' if stamp == last else 'stamp_backwards')
            return []
        return self._push([Pair(stamp, x, u)])

    def flush(self) -> list[Decided]:
        """End of the input (a bag's end): the pairs the step clock still holds."""
        return self.clock.flush()

    def _push(self, pairs: list[Pair]) -> list[Decided]:
        # the step clock holds pairs until a learned period is confirmed
        return [d for pair in pairs for d in self.clock.push(pair)]

    def sequence(self, stamp: int, follows: bool) -> int:
        """Note the stamp of the pair now estimated: the pairs lost just before it.

        Loss is ``round(gap / period) - 1`` for a pair that does not follow: the
        sampling grid says how many steps a hole spans, whatever was lost where (in the
        network, in a full queue, one message of a pair), so loss is counted in pairs,
        not in the samples that happened to reach the node.
        """
        lost = 0
        if self._prev_stamp is not None:
            diff_ns = stamp - self._prev_stamp
            self.last_stamp_gap = diff_ns * 1e-9
            if not follows:  # (reading the period refines a learned one: only when needed)
                period = self.clock.period
                if period and diff_ns > 0:
                    lost = max(0, round(diff_ns * 1e-9 / period) - 1)
        self._prev_stamp = stamp
        return lost

    def reset(self) -> None:
        """Clear the waiting samples and the step clock (counters stay)."""
        self.pairer.reset()
        self.clock.reset()
        self._prev_stamp = None

    def jumped(self, to: int | None, back: int) -> None:
        """Time went back to ``to`` (ns) by ``back`` (ns): drop what was sent before.

        For :data:`JUMP_WINDOW` s, a sample stamped more than ``back / 2`` after ``to``
        was sent before the jump (still queued when the clock message came) and is
        dropped (``before_clock_jump``), or it would pair and make every later stamp
        look backwards.
        """
        if to is not None and back > 0:
            self._stale = (to + back // 2, time.monotonic() + JUMP_WINDOW)

    def _before_jump(self, stamp: int) -> bool:
        """A sample stamped from before the latest clock jump (dropped, counted)."""
        if self._stale is None:
            return False
        above, until = self._stale
        if time.monotonic() > until:
            self._stale = None
            return False
        if stamp > above:
            self.drop('before_clock_jump')
            return True
        return False
