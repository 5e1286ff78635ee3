"""The live estimator's message handling, without rclpy: pairing, steps, counters, status.

:class:`LiveEstimator` is what the ``sioc_estimator`` node runs per message; the node
only converts ROS messages and publishes. Keeping it ROS-free lets the same logic run
over a bag (same pairs, same missing-step decisions, same counters) and be unit tested.

Per state/control sample:

1. conversion errors (:class:`sioc_ros.pipeline.convert.MessageError`) are counted by reason
   (:meth:`LiveEstimator.reject`) and the sample is dropped;
2. samples are paired: ``stamped`` mode by stamp (:class:`sioc_core.pairing.StampPairer`),
   ``array`` mode in arrival order (:class:`ArrivalPairer`); a ``joint_states`` message
   is a pair by itself (:meth:`LiveEstimator.joint_state`);
3. a pair that does not follow the previous one (a stamp gap above ``gap_factor``
   periods, :class:`sioc_core.pairing.StepClock`) calls ``estimator.break_sequence()``:
   the estimator never intersects across a hole. A learned period is trusted only once
   confirmed; until then the clock holds the pairs (``held_pairs``) and then releases
   them, decided, so that a loss-free stream gets the decisions of a given period;
4. one ``estimator.update`` per pair (the eq. (18) intersect / reinit / skip included).

The parts live in small modules: the settings (:mod:`~sioc_ros.pipeline.input_settings`),
steps 1-3 (:mod:`~sioc_ros.pipeline.intake`), the lag (:mod:`~sioc_ros.pipeline.lag`) and
the diagnostic statuses (:mod:`~sioc_ros.pipeline.status`); this module drives the
estimator and keeps the counters. Their public names are importable from here too.
"""

from __future__ import annotations

from collections import Counter
from typing import TYPE_CHECKING, NamedTuple

from sioc_ros.pipeline.convert import JointStateReader
from sioc_ros.pipeline.input_settings import InputSettings, check_fits
from sioc_ros.pipeline.intake import DROP_REASONS, JUMP_WINDOW, ArrivalPairer, Intake
from sioc_ros.pipeline.lag import LagTracker
from sioc_ros.pipeline.status import ERROR, OK, WARN, Diagnostics, Status, published_dim

if TYPE_CHECKING:
    from collections.abc import Callable

    import numpy as np
    from numpy.typing import NDArray

    from sioc_core.base import OnlineEstimator
    from sioc_core.pairing import Pair, StampPairer, StepClock
    from sioc_core.problem import Problem
    from sioc_core.records import Estimate
    from sioc_ros.pipeline.intake import Decided

    Array = NDArray[np.float64]

__all__ = [
    'DROP_REASONS',
    'ERROR',
    'JUMP_WINDOW',
    'OK',
    'WARN',
    'ArrivalPairer',
    'InputSettings',
    'LiveEstimator',
    'Processed',
    'Status',
    'published_dim',
]


class Processed(NamedTuple):
    """One pair that reached the estimator, and what the estimator made of it.

    ``follows`` is False when the pair started a new sequence (first pair, or a
    missing step before it).
    """

    pair: Pair
    estimate: Estimate
    follows: bool


class LiveEstimator:
    """Pairing, missing-step detection and the estimator, with every counter.

    Parameters
    ----------
    problem : Problem
        Validated problem; its ``input.*`` keys give the settings unless ``settings``.
    settings : InputSettings, optional
    estimator : OnlineEstimator, optional
        Default ``problem.estimator()``.

    Raises
    ------
    ConfigError
        Settings that do not fit the model (``input.velocity`` with an odd ``n``, joint
        lists of the wrong length), naming the key.

    Attributes
    ----------
    counts : collections.Counter
        ``state_messages``, ``control_messages``, ``joint_states_messages`` (every
        message offered, also rejected ones), ``pairs`` (reached the estimator),
        ``identifications``, ``certified``, ``intersect``, ``reinit``, ``skip``,
        ``resets``, ``clock_jumps`` (resets because time went back:
        :meth:`clock_jumped`), ``changes`` (records on which the estimator detected that
        the weights changed: ``Estimate.change`` set).
    reader : JointStateReader
        Reads ``x`` and ``u`` from JointState messages as the settings say (joint
        names, velocity); the node and bag estimation both use it.
    qos_incompatible : dict
        Input topic → the QoS policy a publisher on it offers incompatibly (kept up to
        date by the node); reported as ERROR in the ``input`` status.
    type_incompatible : dict
        Input topic → the publishers of another message type on it (``node (type)``,
        kept up to date by the node); reported as ERROR in the ``input`` status.
    last : Estimate or None
        The latest estimator record (``None`` before the first pair, after a reset).
    last_identified : Estimate or None
        The latest record that identified (its certificate is in the diagnostics).
    last_change : Estimate or None
        The record of the latest detected change of the weights (kept across resets,
        as the ``changes`` counter).
    now_ns : callable or None
        The clock of the stamps (ns; the node's ROS clock). Given, each processed pair's
        lag ``now − stamp`` is kept (:attr:`lag`) and reported; ``None`` (bags): no lag.
    intake : Intake
        Pairing, sequencing and drop counters (:mod:`sioc_ros.pipeline.intake`).
    lags : LagTracker
    diagnostics : Diagnostics
        Builds :meth:`statuses` (:mod:`sioc_ros.pipeline.status`).
    """

    def __init__(self, problem: Problem, settings: InputSettings | None = None,
                 estimator: OnlineEstimator | None = None) -> None:
        model = problem.model
        s = (settings if settings is not None
             else InputSettings.from_params(problem.params, model))
        check_fits(s, model)
        self.reader = JointStateReader(model.n, model.m, s.state_joints, s.control_joints,
                                       s.velocity)
        self.qos_incompatible: dict[str, str] = {}
        self.type_incompatible: dict[str, str] = {}
        self.problem = problem
        self.settings = s
        self.estimator = estimator if estimator is not None else problem.estimator()
        self.n, self.m, self.N = model.n, model.m, model.n + model.n_f
        self.labels = list(model.labels)
        self.intake = Intake(s)
        self.counts: Counter[str] = Counter()
        self.last: Estimate | None = None
        self.last_identified: Estimate | None = None
        self.last_change: Estimate | None = None
        self.now_ns: Callable[[], int] | None = None
        self.lags = LagTracker()
        self.diagnostics = Diagnostics(s.warn_after)

    # ------------------------------------------------------------------ input
    @property
    def pairer(self) -> StampPairer | ArrivalPairer:
        """The pairer of the samples (:attr:`Intake.pairer`)."""
        return self.intake.pairer

    @property
    def clock(self) -> StepClock:
        """The step clock of the pairs (:attr:`Intake.clock`; settable: another rule)."""
        return self.intake.clock

    @clock.setter
    def clock(self, clock: StepClock) -> None:
        self.intake.clock = clock

    @property
    def rejected(self) -> Counter[str]:
        """Dropped samples by reason (conversion, pairing, estimator); every reason present."""
        return self.intake.rejected

    @property
    def missing_steps(self) -> int:
        """Stamp gaps above ``gap_factor`` periods so far (each started a new cycle)."""
        return self.clock.gaps

    @property
    def last_stamp_gap(self) -> float | None:
        """Stamp difference (s) between the last two pairs."""
        return self.intake.last_stamp_gap

    def reject(self, reason: str, kind: str) -> None:
        """Count a sample of ``kind`` (``state`` / ``control``) refused for ``reason``."""
        self.counts[f'{kind}_messages'] += 1
        self.intake.drop(reason)

    def state(self, stamp: int, x: Array) -> list[Processed]:
        """Offer a converted state with its stamp (ns); returns the pairs processed."""
        self.counts['state_messages'] += 1
        return self._estimate(self.intake.state(stamp, x))

    def joint_state(self, stamp: int, x: Array, u: Array) -> list[Processed]:
        """Offer the state and control of one ``joint_states`` message: a pair by itself.

        A stamp not after the previous pair's is dropped (``duplicate_stamp`` /
        ``stamp_backwards``), as the stamp pairer does.
        """
        self.counts['joint_states_messages'] += 1
        return self._estimate(self.intake.joint_state(stamp, x, u))

    def control(self, stamp: int, u: Array) -> list[Processed]:
        """Offer a converted control with its stamp (ns); returns the pairs processed."""
        self.counts['control_messages'] += 1
        return self._estimate(self.intake.control(stamp, u))

    def flush(self) -> list[Processed]:
        """End of the input (a bag's end): process the pairs the step clock still holds."""
        return self._estimate(self.intake.flush())

    def _estimate(self, decided: list[Decided]) -> list[Processed]:
        out = []
        for pair, follows in decided:
            # loss is counted in pairs, from the sampling grid (Intake.sequence)
            self.counts['pairs_lost'] += self.intake.sequence(pair.stamp, follows)
            if not follows:
                self.estimator.break_sequence()  # never intersect across a hole
            try:
                est = self.estimator.update(pair.x, pair.u, step=self.counts['pairs'])
            except ValueError:
                self.intake.drop('estimator_error')
                self.estimator.break_sequence()  # the pair is lost: as a missing step
                continue
            self._count(est)
            if self.now_ns is not None:  # lag of the pair: now − stamp on the stamps' clock
                self.lags.note((self.now_ns() - pair.stamp) * 1e-9)
            out.append(Processed(pair, est, follows))
        return out

    def _count(self, est: Estimate) -> None:
        """Count a record the estimator made (its action, change, identification)."""
        self.counts['pairs'] += 1
        self.counts[est.action] += 1
        if est.change is not None:
            self.counts['changes'] += 1
            self.last_change = est
        if est.identified:
            self.counts['identifications'] += 1
            self.counts['certified'] += int(bool(est.certified))
            self.last_identified = est
        self.last = est

    def reset(self, now: float | None = None) -> None:
        """Clear the estimator, the waiting samples and the step clock (counters stay)."""
        self.estimator.reset()
        self.intake.reset()
        self.last = None
        self.last_identified = None
        self.lags.reset()
        self.counts['resets'] += 1
        self.counts['pairs_at_reset'] = self.counts['pairs']
        if now is not None:
            self.start(now)

    def clock_jumped(self, now: float | None = None, to: int | None = None,
                     back: int = 0) -> None:
        """Time went back (a replayed bag's ``/clock`` looped): :meth:`reset`, counted.

        The stamps that follow are before the ones seen so far; without the reset every
        one would be dropped as ``stamp_backwards``. ``to`` (ns) is the time jumped to and
        ``back`` (ns) how far: for :data:`JUMP_WINDOW` s, a sample stamped more than
        ``back / 2`` after ``to`` was sent before the jump (still queued when the clock
        message came) and is dropped (``before_clock_jump``), or it would pair and make
        every later stamp look backwards.
        """
        self.counts['clock_jumps'] += 1
        self.reset(now)
        self.intake.jumped(to, back)

    # ------------------------------------------------------------------ status
    @property
    def lag(self) -> float | None:
        """Lag (s) of the newest pair processed, taken when its estimate was made."""
        return self.lags.lag

    @property
    def lag_min(self) -> float | None:
        """The smallest lag since the start or the last reset.

        It is the stamps' offset from :attr:`now_ns` plus the transport;
        ``lag − lag_min`` is the delay the estimator adds.
        """
        return self.lags.lag_min

    def start(self, now: float) -> None:
        """Start the no-identification timer at ``now`` (steady seconds)."""
        self.diagnostics.start(now)

    def mark_identified(self, now: float) -> None:
        """Note the time (steady seconds) of an identification, for the WARN rule."""
        self.diagnostics.mark_identified(now)

    def behind(self) -> tuple[float | None, float | None, float | None]:
        """``(lag, lag_max, backlog)`` for the report; ``lag_max`` restarts after it.

        ``backlog = (lag − lag_min) / period``: the pairs an input at its period had
        stamped after the newest processed one by the time that was estimated, queued or
        dropped (``None`` without a lag or a period).
        """
        return self.lags.report(self.clock.period)

    def statuses(self, now: float, prefix: str = '/sioc_estimator') -> list[Status]:
        """The ``input`` and ``estimate`` statuses at ``now`` (steady seconds).

        Status names are ``'<prefix>: input'`` and ``'<prefix>: estimate'``; the node
        passes its fully qualified name (as diagnostic_updater's ``use_fqn``), so two
        estimators in different namespaces never share a status name.

        Levels: ``input`` is ERROR when a publisher on an input topic offers an
        incompatible QoS (:attr:`qos_incompatible`) or when samples arrived since the
        previous report but none became a pair, WARN when samples were dropped or none
        arrived, else OK.
        ``estimate`` is ERROR when the estimator refused pairs since the previous
        report or when so many pairs are off the model's dynamics that the model does
        not match the data (:func:`sioc_core.checks.mismatch`; counts ``off_dynamics``
        of ``dynamics_checked``), WARN when nothing was identified for
        ``diagnostics.warn_after`` s, else OK.
        """
        return self.diagnostics.statuses(self, now, prefix)
