"""The live estimator's two diagnostic statuses, ROS-free: ``input`` and ``estimate``.

:class:`Diagnostics` renders a :class:`~sioc_ros.pipeline.live.LiveEstimator`'s counters
as two :class:`Status` values (the node turns them into ``diagnostic_msgs``). Each report
judges what changed since the previous one (:class:`Totals`), and the ``estimate`` status
times how long nothing was identified.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, NamedTuple

from sioc_core.checks import mismatch

if TYPE_CHECKING:
    from collections import Counter

    import numpy as np
    from numpy.typing import NDArray

    from sioc_core.base import OnlineEstimator
    from sioc_core.records import Estimate
    from sioc_ros.pipeline.live import LiveEstimator

    Array = NDArray[np.float64]
    Lag = tuple[float | None, float | None, float | None]

__all__ = ['BEHIND_PERIODS', 'ERROR', 'OK', 'WARN', 'Diagnostics', 'Status', 'Totals',
           'published_dim']

#: Diagnostic levels (the byte values of ``diagnostic_msgs/DiagnosticStatus``).
OK, WARN, ERROR = 0, 1, 2
#: The input status WARNs when the newest pair processed was this many periods late or more
#: (its lag above the smallest lag of the stream: the clocks' offset and transport).
BEHIND_PERIODS = 3.0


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


@dataclass(frozen=True)
class Totals:
    """Counter values at a status report; subtracted, what changed between two reports.

    ``messages`` offered, ``pairs`` paired (processed or held by the step clock),
    samples ``rejected``, estimator ``errors``, pairs ``lost`` in stamp gaps.
    """

    messages: int = 0
    pairs: int = 0
    rejected: int = 0
    errors: int = 0
    lost: int = 0

    def __sub__(self, other: Totals) -> Totals:
        return Totals(*(getattr(self, f.name) - getattr(other, f.name) for f in fields(self)))


class Diagnostics:
    """The ``input`` and ``estimate`` statuses of a live estimator, report after report.

    Parameters
    ----------
    warn_after : float
        Seconds without an identification after which ``estimate`` WARNs
        (``diagnostics.warn_after``).
    """

    def __init__(self, warn_after: float) -> None:
        self.warn_after = warn_after
        self._window = Totals()
        self._since = 0.0
        self._identified_at: float | None = None

    def start(self, now: float) -> None:
        """Start the no-identification timer at ``now`` (steady seconds)."""
        self._since = now
        self._identified_at = None

    def mark_identified(self, now: float) -> None:
        """Note the time (steady seconds) of an identification, for the WARN rule."""
        self._identified_at = now

    def statuses(self, live: LiveEstimator, now: float, prefix: str) -> list[Status]:
        """``'<prefix>: input'`` and ``'<prefix>: estimate'`` of ``live`` at ``now``.

        The levels are those of :meth:`sioc_ros.pipeline.live.LiveEstimator.statuses`.
        """
        c, rejected = live.counts, live.rejected
        totals = Totals(c['state_messages'] + c['control_messages']
                        + c['joint_states_messages'],
                        c['pairs'] + live.clock.held,  # held pairs wait for a confirmed period
                        sum(rejected.values()), rejected['estimator_error'], c['pairs_lost'])
        delta, self._window = totals - self._window, totals
        lag = live.behind()
        identified = self._identified_at
        since = now - (self._since if identified is None else identified)
        return [Status(f'{prefix}: input', *_input_level(live, delta, lag),
                       _input_values(live, rejected, totals.rejected, lag)),
                Status(f'{prefix}: estimate',
                       *self._estimate_level(live, delta.errors, since),
                       _estimate_values(live, rejected, None if identified is None
                                        else since))]

    def _estimate_level(self, live: LiveEstimator, errors: int,
                        since: float) -> tuple[int, str]:
        """ERROR on refused pairs or a model mismatch, WARN on no identification for long."""
        dyn = getattr(live.estimator, 'dynamics', None)
        off = (0, 0) if dyn is None else (dyn.off, dyn.pairs)
        if errors:
            return ERROR, f'estimator refused {errors} pairs since last report'
        if dyn is not None and mismatch(*off):
            return ERROR, (f'{off[0]} of {off[1]} pairs off the dynamics: the model does '
                           'not match the data (dt, URDF, integrator)')
        if since > self.warn_after:
            return WARN, f'no identification for {since:.1f} s'
        return OK, ('identified' if self._identified_at is not None
                    else 'waiting for the first identification')


def _input_level(live: LiveEstimator, d: Totals, lag: Lag) -> tuple[int, str]:
    """ERROR on incompatible publishers or nothing paired, WARN on drops, silence, lag."""
    if live.qos_incompatible or live.type_incompatible:
        return ERROR, '; '.join(
            [f'a publisher on {topic} offers an incompatible {policy} QoS'
             for topic, policy in sorted(live.qos_incompatible.items())]
            + [f'wrong message type on {topic}: {who}'
               for topic, who in sorted(live.type_incompatible.items())])
    if d.messages and not d.pairs:
        return ERROR, f'{d.messages} samples since last report, none paired'
    if d.rejected or d.lost:
        return WARN, '; '.join(part for part in (
            f'{d.lost} pairs lost (stamp gaps)' if d.lost else '',
            f'{d.rejected} samples dropped' if d.rejected else '') if part) + ' since last report'
    if not d.messages:
        return WARN, 'no input since last report'
    newest, _, backlog = lag
    if d.pairs and backlog is not None and backlog >= BEHIND_PERIODS:
        return WARN, (f'falling behind the input: the newest pair was '
                      f'{newest:.3f} s old when estimated, ~{backlog:.0f} pairs')
    return OK, f'{d.pairs} pairs since last report'


def _input_values(live: LiveEstimator, rejected: Counter[str], total_rejected: int,
                  lag: Lag) -> list[tuple[str, str]]:
    """The ``input`` status's key/values: messages, drops by reason, waiting, lag."""
    c = live.counts
    inputs = [('mode', live.settings.mode), ('state_messages', str(c['state_messages'])),
              ('control_messages', str(c['control_messages'])),
              ('joint_states_messages', str(c['joint_states_messages'])),
              ('pairs_processed', str(c['pairs'])),
              ('rejected_total', str(total_rejected))]
    inputs += [(f'rejected.{r}', str(v)) for r, v in sorted(rejected.items())]
    inputs += [('waiting', str(live.pairer.waiting)),
               ('held_pairs', str(live.clock.held)),
               ('missing_steps', str(live.missing_steps)),
               ('pairs_lost', str(c['pairs_lost'])),
               ('period', _fmt(live.clock.period)),
               ('last_stamp_gap', _fmt(live.last_stamp_gap))]
    inputs += [(f'incompatible_qos.{topic}', policy)
               for topic, policy in sorted(live.qos_incompatible.items())]
    inputs += [(f'incompatible_type.{topic}', who)
               for topic, who in sorted(live.type_incompatible.items())]
    newest, lag_max, backlog = lag
    inputs += [('lag', _fmt(newest)), ('lag_max', _fmt(lag_max)),
               ('backlog_pairs', '' if backlog is None else f'{backlog:.1f}')]
    return inputs


def _estimate_values(live: LiveEstimator, rejected: Counter[str],
                     since: float | None) -> list[tuple[str, str]]:
    """The ``estimate`` status's key/values; ``since``: seconds since the identification."""
    c, last = live.counts, live.last
    dyn = getattr(live.estimator, 'dynamics', None)
    off = (0, 0) if dyn is None else (dyn.off, dyn.pairs)
    return [('pairs_processed', str(c['pairs'])),
            ('pairs_since_reset', str(c['pairs'] - c['pairs_at_reset'])),
            ('identifications', str(c['identifications'])),
            ('certified', str(c['certified'])),
            ('intersect', str(c['intersect'])), ('reinit', str(c['reinit'])),
            ('skip', str(c['skip'])), ('resets', str(c['resets'])),
            ('clock_jumps', str(c['clock_jumps'])),
            ('estimator_errors', str(rejected['estimator_error'])),
            ('off_dynamics', str(off[0])), ('dynamics_checked', str(off[1])),
            ('dim', '' if last is None else str(published_dim(last, live.N))),
            ('steps_in_cycle', '' if last is None else str(last.steps_in_cycle)),
            *_stats('stats.', last, live.estimator),
            *_certificate(live.last_identified, live.estimator),
            ('seconds_since_identification', '' if since is None else f'{since:.3f}'),
            *_weights(last), ('labels', ' '.join(live.labels)),
            *_change(c['changes'], live.last_change),
            ('reason', '' if last is None else last.reason)]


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
