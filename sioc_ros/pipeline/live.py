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
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from sioc_core.checks import mismatch
from sioc_core.errors import ConfigError
from sioc_core.pairing import Pair, StampPairer, StepClock
from sioc_core.robots import URDFModel
from sioc_core.schema import validate
from sioc_ros.pipeline.convert import REASONS, JointStateReader
from sioc_ros.pipeline.params import NODE_KEYS

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping

    from numpy.typing import NDArray

    from sioc_core.base import OnlineEstimator
    from sioc_core.models import Model
    from sioc_core.problem import Problem
    from sioc_core.records import Estimate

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

#: Reasons a sample is dropped after conversion (pairing, estimator), in addition to
#: :data:`sioc_ros.pipeline.convert.REASONS`.
DROP_REASONS = ('unpaired_state', 'unpaired_control', 'duplicate_stamp', 'stamp_backwards',
                'estimator_error', 'before_clock_jump')

#: Seconds (steady) after a clock jump during which samples stamped from before it are
#: dropped (:meth:`LiveEstimator.clock_jumped`): those still queued when it came.
JUMP_WINDOW = 1.0

#: Diagnostic levels (the byte values of ``diagnostic_msgs/DiagnosticStatus``).
OK, WARN, ERROR = 0, 1, 2
#: The input status WARNs when the newest pair processed was this many periods late or more
#: (its lag above the smallest lag of the stream: the clocks' offset and transport).
BEHIND_PERIODS = 3.0


@dataclass(frozen=True)
class InputSettings:
    """The ``input.*`` and ``diagnostics.*`` keys of a problem file (:data:`NODE_KEYS`)."""

    mode: str = 'stamped'
    state_joints: tuple[str, ...] | None = None
    control_joints: tuple[str, ...] | None = None
    velocity: bool = False
    slop: float = 0.0
    buffer: int = 10
    max_age: float = 1.0
    period: float | None = None
    gap_factor: float = 1.5
    reliability: str = 'best_effort'
    qos_depth: int = 100
    diagnostics_period: float = 1.0
    warn_after: float = 10.0

    @classmethod
    def from_params(cls, params: Mapping[str, Any],
                    model: Model | None = None) -> InputSettings:
        """From a parameter mapping; the node keys it lacks get their defaults.

        In ``joint_states`` mode with a URDF ``model`` (:class:`~sioc_core.robots.URDFModel`),
        unset joint lists are its joints in the model's order (``model.joints``): the
        state is their position and velocity, the control their effort, as the URDF
        defines x and u.

        Raises
        ------
        ConfigError
            A joint list missing in ``joint_states`` mode (and no URDF to take it from),
            given in ``array`` mode, or naming a joint twice.
        """
        p = validate({k: v for k, v in params.items() if k in NODE_KEYS}, NODE_KEYS)
        period = p['input.period']
        mode = str(p['input.mode'])
        urdf_joints = (list(model.joints)
                       if isinstance(model, URDFModel) and mode == 'joint_states' else None)
        joints: dict[str, tuple[str, ...] | None] = {}
        for key in ('input.state_joints', 'input.control_joints'):
            names = p[key] if p[key] is not None else urdf_joints
            if names is None and mode == 'joint_states':
                raise ConfigError(key, 'missing (required by input.mode joint_states unless '
                                       'system.urdf names the joints)')
            if names is not None and mode == 'array':
                raise ConfigError(key, 'joints are named only in input.mode joint_states '
                                       'or stamped, not array')
            if names is not None and len(set(names)) != len(names):
                twice = sorted({j for j in names if list(names).count(j) > 1})
                raise ConfigError(key, f"names a joint twice: {', '.join(twice)}")
            joints[key] = None if names is None else tuple(names)
        return cls(mode=mode, state_joints=joints['input.state_joints'],
                   control_joints=joints['input.control_joints'],
                   velocity=bool(p['input.velocity']),
                   slop=float(p['input.slop']), buffer=int(p['input.buffer']),
                   max_age=float(p['input.max_age']),
                   period=None if period is None else float(period),
                   gap_factor=float(p['input.gap_factor']),
                   reliability=str(p['input.reliability']),
                   qos_depth=int(p['input.qos_depth']),
                   diagnostics_period=float(p['diagnostics.period']),
                   warn_after=float(p['diagnostics.warn_after']))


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


class Processed(NamedTuple):
    """One pair that reached the estimator, and what the estimator made of it.

    ``follows`` is False when the pair started a new sequence (first pair, or a
    missing step before it).
    """

    pair: Pair
    estimate: Estimate
    follows: bool


class Status(NamedTuple):
    """One diagnostic status, ROS-free: level (:data:`OK` …), summary, key/values."""

    name: str
    level: int
    message: str
    values: list[tuple[str, str]]


def published_dim(estimate: Estimate, size: int) -> int:
    """The ``~/intersection_dim`` value: ``dim``, or ``N = n + n_f`` when it is ``None``.

    ``None`` means the current cycle holds no constraint (first pair of a sequence,
    reinitialisation, skipped step, eq. 18): the possible-solution space of
    ``s = [λ; q]`` is then the whole ``R^N``.
    """
    return size if estimate.dim is None else int(estimate.dim)


@dataclass
class _Window:
    """Counter values at the previous status report (to report what changed since)."""

    messages: int = 0
    pairs: int = 0
    rejected: int = 0
    errors: int = 0
    lost: int = 0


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
    last_change : Estimate or None
        The record of the latest detected change of the weights (kept across resets,
        as the ``changes`` counter).
    last_stamp_gap : float or None
        Stamp difference (s) between the last two pairs.
    now_ns : callable or None
        The clock of the stamps (ns; the node's ROS clock). Given, each processed pair's
        lag ``now − stamp`` is kept (:attr:`lag`) and reported; ``None`` (bags): no lag.
    lag : float or None
        Lag (s) of the newest pair processed, taken when its estimate was made.
    lag_min : float or None
        The smallest lag since the start or the last reset: the stamps' offset from
        :attr:`now_ns` plus the transport; ``lag − lag_min`` is the delay the estimator adds.
    pairer : StampPairer or ArrivalPairer
    clock : StepClock
    """

    def __init__(self, problem: Problem, settings: InputSettings | None = None,
                 estimator: OnlineEstimator | None = None) -> None:
        model = problem.model
        s = (settings if settings is not None
             else InputSettings.from_params(problem.params, model))
        per_joint = 2 if s.velocity else 1
        if isinstance(model, URDFModel) and not s.velocity and s.mode == 'joint_states':
            raise ConfigError('input.velocity', 'must be true for a URDF model: its state '
                                                'is x = [q; v] (position, then velocity)')
        if s.velocity and model.n % 2:
            raise ConfigError('input.velocity',
                              f'needs an even state dimension n, got n={model.n}')
        if s.state_joints is not None and per_joint * len(s.state_joints) != model.n:
            what = 'position and velocity' if s.velocity else 'position'
            raise ConfigError('input.state_joints', (
                f'{len(s.state_joints)} joints give {per_joint * len(s.state_joints)} '
                f'values ({what}), but the state dimension is n={model.n}'))
        if s.control_joints is not None and len(s.control_joints) != model.m:
            raise ConfigError('input.control_joints', (
                f'{len(s.control_joints)} joints, but the control dimension is '
                f'm={model.m}'))
        self.reader = JointStateReader(model.n, model.m, s.state_joints, s.control_joints,
                                       s.velocity)
        self.qos_incompatible: dict[str, str] = {}
        self.type_incompatible: dict[str, str] = {}
        self.problem = problem
        self.settings = s
        self.estimator = estimator if estimator is not None else problem.estimator()
        self.n, self.m, self.N = model.n, model.m, model.n + model.n_f
        self.labels = list(model.labels)
        self.pairer: StampPairer | ArrivalPairer = (
            StampPairer(s.slop, s.buffer, s.max_age) if s.mode == 'stamped'
            else ArrivalPairer(s.buffer, s.max_age))
        self.clock = StepClock(s.period, s.gap_factor)
        self.counts: Counter[str] = Counter()
        self.last: Estimate | None = None
        self.last_identified: Estimate | None = None  # its certificate is in diagnostics
        self.last_change: Estimate | None = None
        self.last_stamp_gap: float | None = None
        self.now_ns: Callable[[], int] | None = None
        self.lag: float | None = None
        self._lag_max: float | None = None  # since the last status report
        self.lag_min: float | None = None
        self._rejected: Counter[str] = Counter()
        self._stale: tuple[int, float] | None = None  # (stamp above, until): clock_jumped
        self._prev_stamp: int | None = None
        self._window = _Window()
        self._since = 0.0
        self._last_identified_at: float | None = None

    # ------------------------------------------------------------------ input
    @property
    def rejected(self) -> Counter[str]:
        """Dropped samples by reason (conversion, pairing, estimator); every reason present."""
        out: Counter[str] = Counter(dict.fromkeys((*REASONS, *DROP_REASONS), 0))
        out.update(self._rejected)
        out.update(self.pairer.dropped)
        return out

    @property
    def missing_steps(self) -> int:
        """Stamp gaps above ``gap_factor`` periods so far (each started a new cycle)."""
        return self.clock.gaps

    def reject(self, reason: str, kind: str) -> None:
        """Count a sample of ``kind`` (``state`` / ``control``) refused for ``reason``."""
        self.counts[f'{kind}_messages'] += 1
        self._rejected[reason] += 1

    def _before_jump(self, stamp: int) -> bool:
        """A sample stamped from before the latest clock jump (dropped, counted)."""
        if self._stale is None:
            return False
        above, until = self._stale
        if time.monotonic() > until:
            self._stale = None
            return False
        if stamp > above:
            self._rejected['before_clock_jump'] += 1
            return True
        return False

    def state(self, stamp: int, x: Array) -> list[Processed]:
        """Offer a converted state with its stamp (ns); returns the pairs processed."""
        self.counts['state_messages'] += 1
        if self._stale is not None and self._before_jump(stamp):
            return []
        return self._process(self.pairer.add_state(stamp, x))

    def joint_state(self, stamp: int, x: Array, u: Array) -> list[Processed]:
        """Offer the state and control of one ``joint_states`` message: a pair by itself.

        A stamp not after the previous pair's is dropped (``duplicate_stamp`` /
        ``stamp_backwards``), as the stamp pairer does.
        """
        self.counts['joint_states_messages'] += 1
        if self._stale is not None and self._before_jump(stamp):
            return []
        last = self.clock.last  # (held pairs included)
        if last is not None and stamp <= last:
            self._rejected['duplicate_stamp' if stamp == last else 'stamp_backwards'] += 1
            return []
        return self._process([Pair(stamp, x, u)])

    def control(self, stamp: int, u: Array) -> list[Processed]:
        """Offer a converted control with its stamp (ns); returns the pairs processed."""
        self.counts['control_messages'] += 1
        if self._stale is not None and self._before_jump(stamp):
            return []
        return self._process(self.pairer.add_control(stamp, u))

    def flush(self) -> list[Processed]:
        """End of the input (a bag's end): process the pairs the step clock still holds."""
        return self._estimate(self.clock.flush())

    def _process(self, pairs: list[Pair]) -> list[Processed]:
        # the step clock holds pairs until a learned period is confirmed
        return self._estimate([d for pair in pairs for d in self.clock.push(pair)])

    def _estimate(self, decided: list[tuple[Pair, bool]]) -> list[Processed]:
        out = []
        for pair, follows in decided:
            if self._prev_stamp is not None:
                self.last_stamp_gap = (pair.stamp - self._prev_stamp) * 1e-9
                if not follows:
                    self._count_lost(pair.stamp - self._prev_stamp)
            self._prev_stamp = pair.stamp
            if not follows:
                self.estimator.break_sequence()  # never intersect across a hole
            try:
                est = self.estimator.update(pair.x, pair.u, step=self.counts['pairs'])
            except ValueError:
                self._rejected['estimator_error'] += 1
                self.estimator.break_sequence()  # the pair is lost: as a missing step
                continue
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
            self._note_lag(pair.stamp)
            out.append(Processed(pair, est, follows))
        return out

    def _count_lost(self, diff_ns: int) -> None:
        """Pairs lost in a stamp gap of ``diff_ns``: ``round(gap / period) - 1``.

        The sampling grid says how many steps a hole spans, whatever was lost where
        (in the network, in a full queue, one message of a pair): loss is counted in
        pairs, not in the samples that happened to reach the node.
        """
        period = self.clock.period
        if period and diff_ns > 0:
            self.counts['pairs_lost'] += max(0, round(diff_ns * 1e-9 / period) - 1)

    def reset(self, now: float | None = None) -> None:
        """Clear the estimator, the waiting samples and the step clock (counters stay)."""
        self.estimator.reset()
        self.pairer.reset()
        self.clock.reset()
        self._prev_stamp = None
        self.last = None
        self.last_identified = None
        self.lag = self.lag_min = None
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
        if to is not None and back > 0:
            self._stale = (to + back // 2, time.monotonic() + JUMP_WINDOW)

    # ------------------------------------------------------------------ status
    def start(self, now: float) -> None:
        """Start the no-identification timer at ``now`` (steady seconds)."""
        self._since = now
        self._last_identified_at = None

    def mark_identified(self, now: float) -> None:
        """Note the time (steady seconds) of an identification, for the WARN rule."""
        self._last_identified_at = now

    def _note_lag(self, stamp: int) -> None:
        """Lag of a processed pair: ``now − stamp`` on :attr:`now_ns`, and its maximum."""
        if self.now_ns is None:
            return
        lag = self.lag = (self.now_ns() - stamp) * 1e-9
        self._lag_max = lag if self._lag_max is None else max(self._lag_max, lag)
        self.lag_min = lag if self.lag_min is None else min(self.lag_min, lag)

    def behind(self) -> tuple[float | None, float | None, float | None]:
        """``(lag, lag_max, backlog)`` for the report; ``lag_max`` restarts after it.

        ``backlog = (lag − lag_min) / period``: the pairs an input at its period had
        stamped after the newest processed one by the time that was estimated, queued or
        dropped (``None`` without a lag or a period).
        """
        lag_max, self._lag_max = self._lag_max, None
        period = self.clock.period
        backlog = (None if self.lag is None or self.lag_min is None or not period
                   else (self.lag - self.lag_min) / period)
        return self.lag, lag_max, backlog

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
        s, c = self.settings, self.counts
        rejected = self.rejected
        messages = (c['state_messages'] + c['control_messages']
                    + c['joint_states_messages'])
        total_rejected = sum(rejected.values())
        win = self._window
        paired = c['pairs'] + self.clock.held  # held pairs wait for a confirmed period
        d_msg, d_pairs = messages - win.messages, paired - win.pairs
        d_rej, d_err = total_rejected - win.rejected, rejected['estimator_error'] - win.errors
        d_lost = c['pairs_lost'] - win.lost
        self._window = _Window(messages, paired, total_rejected,
                               rejected['estimator_error'], c['pairs_lost'])
        if self.qos_incompatible or self.type_incompatible:
            level, summary = ERROR, '; '.join(
                [f'a publisher on {topic} offers an incompatible {policy} QoS'
                 for topic, policy in sorted(self.qos_incompatible.items())]
                + [f'wrong message type on {topic}: {who}'
                   for topic, who in sorted(self.type_incompatible.items())])
        elif d_msg and not d_pairs:
            level, summary = ERROR, f'{d_msg} samples since last report, none paired'
        elif d_rej or d_lost:
            level, summary = WARN, '; '.join(part for part in (
                f'{d_lost} pairs lost (stamp gaps)' if d_lost else '',
                f'{d_rej} samples dropped' if d_rej else '') if part) + ' since last report'
        elif not d_msg:
            level, summary = WARN, 'no input since last report'
        else:
            level, summary = OK, f'{d_pairs} pairs since last report'
        lag, lag_max, backlog = self.behind()
        if level == OK and d_pairs and backlog is not None and backlog >= BEHIND_PERIODS:
            level, summary = WARN, (f'falling behind the input: the newest pair was '
                                    f'{lag:.3f} s old when estimated, ~{backlog:.0f} pairs')
        inputs = [('mode', s.mode), ('state_messages', str(c['state_messages'])),
                  ('control_messages', str(c['control_messages'])),
                  ('joint_states_messages', str(c['joint_states_messages'])),
                  ('pairs_processed', str(c['pairs'])),
                  ('rejected_total', str(total_rejected))]
        inputs += [(f'rejected.{r}', str(v)) for r, v in sorted(rejected.items())]
        inputs += [('waiting', str(self.pairer.waiting)),
                   ('held_pairs', str(self.clock.held)),
                   ('missing_steps', str(self.missing_steps)),
                   ('pairs_lost', str(c['pairs_lost'])),
                   ('period', _fmt(self.clock.period)),
                   ('last_stamp_gap', _fmt(self.last_stamp_gap))]
        inputs += [(f'incompatible_qos.{topic}', policy)
                   for topic, policy in sorted(self.qos_incompatible.items())]
        inputs += [(f'incompatible_type.{topic}', who)
                   for topic, who in sorted(self.type_incompatible.items())]
        inputs += [('lag', _fmt(lag)), ('lag_max', _fmt(lag_max)),
                   ('backlog_pairs', '' if backlog is None else f'{backlog:.1f}')]
        identified = self._last_identified_at
        since = now - (self._since if identified is None else identified)
        dyn = getattr(self.estimator, 'dynamics', None)
        off = (0, 0) if dyn is None else (dyn.off, dyn.pairs)
        if d_err:
            e_level, e_summary = ERROR, f'estimator refused {d_err} pairs since last report'
        elif dyn is not None and mismatch(*off):
            e_level, e_summary = ERROR, (f'{off[0]} of {off[1]} pairs off the dynamics: the '
                                         'model does not match the data (dt, URDF, '
                                         'integrator)')
        elif since > s.warn_after:
            e_level, e_summary = WARN, f'no identification for {since:.1f} s'
        else:
            e_level = OK
            e_summary = ('identified' if identified is not None
                         else 'waiting for the first identification')
        last = self.last
        est = [('pairs_processed', str(c['pairs'])),
               ('pairs_since_reset', str(c['pairs'] - c['pairs_at_reset'])),
               ('identifications', str(c['identifications'])),
               ('certified', str(c['certified'])),
               ('intersect', str(c['intersect'])), ('reinit', str(c['reinit'])),
               ('skip', str(c['skip'])), ('resets', str(c['resets'])),
               ('clock_jumps', str(c['clock_jumps'])),
               ('estimator_errors', str(rejected['estimator_error'])),
               ('off_dynamics', str(off[0])), ('dynamics_checked', str(off[1])),
               ('dim', '' if last is None else str(published_dim(last, self.N))),
               ('steps_in_cycle', '' if last is None else str(last.steps_in_cycle)),
               *_stats('stats.', last, self.estimator),
               *_certificate(self.last_identified, self.estimator),
               ('seconds_since_identification',
                '' if identified is None else f'{since:.3f}'),
               *_weights(last), ('labels', ' '.join(self.labels)),
               *_change(c['changes'], self.last_change),
               ('reason', '' if last is None else last.reason)]
        return [Status(f'{prefix}: input', level, summary, inputs),
                Status(f'{prefix}: estimate', e_level, e_summary, est)]


def _fmt(value: float | None) -> str:
    return '' if value is None else f'{value:.6g}'


def _numbers(values: Array | None) -> str:
    return '' if values is None else ' '.join(f'{v:.12g}' for v in values)


def _weights(last: Estimate | None) -> list[tuple[str, str]]:
    """``weights`` (the latest estimate, empty when withdrawn) and its ``std``."""
    if last is None:
        return [('weights', ''), ('std', '')]
    return [('weights', _numbers(last.weights)), ('std', _numbers(last.std))]


def _change(count: int, est: Estimate | None) -> list[tuple[str, str]]:
    """Change detection: how many, and the latest one.

    ``last_change``: the step the estimate restarted from (``Estimate.change``);
    ``last_change_at``: the step whose record detected it; ``last_change_reason``.
    """
    if est is None:
        return [('changes', str(count)), ('last_change', ''), ('last_change_at', ''),
                ('last_change_reason', '')]
    return [('changes', str(count)), ('last_change', str(est.change)),
            ('last_change_at', str(est.step)), ('last_change_reason', est.reason)]


def _certificate(est: Estimate | None, estimator: OnlineEstimator) -> list[tuple[str, str]]:
    """Diagnostics of the latest identification's certificate.

    ``certified`` (true/false) by the method's certificate, with the numbers it judged:
    ``error_bound`` (first-order relative error bound) and the method's statistics
    (``last_identified_stats.<name>``, docs/comparison.md), and the verdict's reason.
    """
    stats = _stats('last_identified_stats.', est, estimator)
    if est is None:
        return [('last_certified', ''), *stats, ('last_error_bound', ''),
                ('last_certificate', '')]
    reason = estimator.certificate.reason
    return [('last_certified', 'true' if est.certified else 'false'), *stats,
            ('last_error_bound', _fmt(est.error_bound)), ('last_certificate', str(reason))]


def _stats(prefix: str, est: Estimate | None,
           estimator: OnlineEstimator) -> list[tuple[str, str]]:
    """``<prefix><name>`` per statistic the method has (empty when the step had none)."""
    stats = {} if est is None or est.stats is None else est.stats
    return [(f'{prefix}{name}', _fmt(stats.get(name))) for name in estimator.stats_keys]
