"""Stamp pairing and missing-step detection (shared by the node and bag estimation)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from sioc_core.pairing import Pair, StampPairer, StepClock

MS = 1_000_000


def test_exact_pairing_in_any_order() -> None:
    pairer = StampPairer()
    assert pairer.add_state(10 * MS, np.array([1.0])) == []
    (pair,) = pairer.add_control(10 * MS, np.array([2.0]))
    assert pair.stamp == 10 * MS and pair.x[0] == 1.0 and pair.u[0] == 2.0
    assert pairer.add_control(20 * MS, np.array([3.0])) == []
    (pair,) = pairer.add_state(20 * MS, np.array([4.0]))
    assert (pair.x[0], pair.u[0]) == (4.0, 3.0)
    assert not pairer.dropped and pairer.waiting == 0


def test_slop_and_unpaired_drop() -> None:
    pairer = StampPairer(slop=0.002)
    pairer.add_state(10 * MS, np.array([1.0]))
    pairer.add_state(20 * MS, np.array([2.0]))  # its control never comes
    (pair,) = pairer.add_control(31 * MS, np.array([9.0])) or [None]
    assert pair is None
    (pair,) = pairer.add_state(30 * MS, np.array([3.0]))
    assert pair.u[0] == 9.0
    assert pairer.dropped['unpaired_state'] == 2  # 10 ms and 20 ms can never pair now


def test_buffer_and_age_bounds() -> None:
    pairer = StampPairer(buffer=3, max_age=0.05)
    for k in range(5):
        pairer.add_state(k * MS, np.array([k]))
    assert pairer.waiting == 3 and pairer.dropped['unpaired_state'] == 2
    pairer.add_control(200 * MS, np.array([0.0]))  # everything older than 50 ms ages out
    assert pairer.dropped['unpaired_state'] == 5
    assert pairer.waiting == 1


def test_duplicates_and_backwards() -> None:
    pairer = StampPairer()
    pairer.add_state(10 * MS, np.array([1.0]))
    pairer.add_state(10 * MS, np.array([1.5]))
    assert pairer.dropped['duplicate_stamp'] == 1
    pairer.add_control(10 * MS, np.array([2.0]))
    assert pairer.add_state(10 * MS, np.array([1.0])) == []
    assert pairer.add_control(5 * MS, np.array([1.0])) == []
    assert pairer.dropped['duplicate_stamp'] == 2 and pairer.dropped['stamp_backwards'] == 1


def push_all(clock: StepClock, steps, period=10 * MS) -> list[tuple[int, bool]]:
    """Push pairs at ``steps * period`` (then flush); ``(step, follows)`` as decided."""
    out = []
    for k in steps:
        out += clock.push(Pair(int(k) * period, np.zeros(1), np.zeros(1)))
    out += clock.flush()
    return [(p.stamp // period, f) for p, f in out]


def truth(steps) -> list[bool]:
    return [False] + [bool(b - a == 1) for a, b in itertools.pairwise(steps)]


def test_given_period() -> None:
    fixed = StepClock(period=0.01)
    assert [fixed.follows(s * MS) for s in (0, 10, 26, 36)] == [False, True, False, True]
    assert fixed.gaps == 1 and fixed.period == pytest.approx(0.01)
    with pytest.raises(ValueError, match='period'):
        StepClock(period=0.0)
    with pytest.raises(ValueError, match='confirm'):
        StepClock(confirm=5, window=4)


def test_learned_period_is_trusted_only_once_confirmed() -> None:
    """follows(): no decision is True before ``confirm`` differences agree."""
    clock = StepClock(confirm=3)
    stamps = [0, 10, 20, 30, 40, 60, 70]
    assert clock.period is None
    assert [clock.follows(s * MS) for s in stamps] == [False, False, False, True, True,
                                                       False, True]
    assert clock.gaps == 1 and clock.period == pytest.approx(0.01)


def test_push_holds_until_confirmed_then_decides_as_with_the_period_given() -> None:
    steps = [0, 1, 2, 3, 4, 5, 7, 8, 9, 12, 13]
    learned = StepClock(confirm=4)
    given = StepClock(period=0.01)
    out = []
    for k in steps[:4]:  # three differences: not yet confirmed, every pair held
        out += learned.push(Pair(k * 10 * MS, np.zeros(1), np.zeros(1)))
    assert out == [] and learned.held == 4 and learned.period is None
    assert push_all(learned, steps[4:]) == [(k, f) for k, f in zip(steps, truth(steps),
                                                                   strict=True)]
    assert push_all(given, steps) == list(zip(steps, truth(steps), strict=True))
    assert learned.gaps == given.gaps == 2


def test_a_hole_among_the_first_pairs_is_never_taken_for_a_step() -> None:
    """The report's failure: the first difference spans a hole (2 periods)."""
    for first in ([0, 2, 3, 4, 5, 6, 7, 8, 9], [0, 2, 4, 5, 6, 7, 8, 9, 10, 11],
                  [0, 3, 6, 7, 8, 9, 10, 11, 12]):
        assert push_all(StepClock(), first) == list(zip(first, truth(first), strict=True))


def test_hole_multiples_confirmed_at_first_are_revised_with_breaks() -> None:
    """Only 2-period differences at first (confirm=2 to make it happen): every shorter
    difference breaks the sequence, and ``confirm`` of them make the true period."""
    steps = [0, 2, 4, 6, 7, 9, 10, 11, 12, 14]
    decided = push_all(StepClock(confirm=2), steps)
    # 2, 4, 6 followed (period 20 ms trusted); 7 is shorter: a break; 9 still follows
    # (the period is 20 ms until a second short difference), 10 breaks and makes 10 ms
    # the period; from there on every decision is right
    assert [f for _, f in decided] == [False, True, True, True, False, True, False, True,
                                       True, False]


def test_learned_period_survives_heavy_loss_and_jitter() -> None:
    rng = np.random.default_rng(3)
    steps = np.cumsum(np.r_[0, rng.choice([1, 1, 1, 2, 3], size=300)])
    clock = StepClock()
    assert push_all(clock, steps) == list(zip(steps, truth(steps), strict=True))
    assert clock.period == pytest.approx(0.01)
    jittery = StepClock()
    stamps = np.cumsum(10 * MS + rng.integers(-2 * MS, 2 * MS, size=200))
    decided = [f for _, f in push_all(jittery, stamps, period=1)]
    assert decided == [False] + [True] * 199
    assert jittery.period == pytest.approx(0.01, rel=0.05)


def test_slower_and_faster_streams_are_learned_anew() -> None:
    clock = StepClock(window=10, confirm=3)
    fast = list(range(20))  # 10 ms
    push_all(clock, fast)
    assert clock.period == pytest.approx(0.01)
    # the publisher slows to 30 ms: ten gaps in a row, then the new period
    slow = [fast[-1] + 3 * k for k in range(1, 15)]
    decided = [f for _, f in push_all(clock, slow)]
    assert decided[:10] == [False] * 10 and all(decided[11:])
    assert clock.period == pytest.approx(0.03)
    # and speeds up to 10 ms again: shorter differences break, three make the period
    again = [slow[-1] + k for k in range(1, 8)]
    decided = [f for _, f in push_all(clock, again)]
    assert decided == [False, False, False, True, True, True, True]
    assert clock.period == pytest.approx(0.01)


def test_reset_and_flush() -> None:
    clock = StepClock()
    for k in range(3):
        assert clock.push(Pair(k * 10 * MS, np.zeros(1), np.zeros(1))) == []
    clock.reset()  # the held pairs are dropped, the next pair starts a sequence
    assert clock.held == 0
    assert push_all(clock, [10, 11]) == [(10, False), (11, False)]  # flushed: undecided
    assert clock.unconfirmed == 2
