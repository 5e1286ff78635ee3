"""Offline estimation: a bag fed to the live node's message logic."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING, TextIO

from sioc_ros.pipeline.bag.errors import BagError
from sioc_ros.pipeline.bag.samples import read_samples
from sioc_ros.pipeline.live import LiveEstimator, Processed

if TYPE_CHECKING:
    from pathlib import Path

    from sioc_core.base import OnlineEstimator
    from sioc_core.problem import Problem
    from sioc_core.records import Estimate

__all__ = ['estimate_bag', 'run_bag']


def run_bag(problem: Problem, estimator: OnlineEstimator, path: str | Path,
            state_topic: str | None = None, control_topic: str | None = None,
            progress: bool | None = None, stream: TextIO | None = None,
            strict: bool = False) -> tuple[list[Estimate], LiveEstimator]:
    """Feed a bag to :class:`sioc_ros.pipeline.live.LiveEstimator`, the live node's message logic.

    Same settings (the problem's ``input.*`` keys), same pairing
    (:class:`~sioc_core.pairing.StampPairer` or arrival order), same missing-step
    decisions (:class:`~sioc_core.pairing.StepClock`: ``estimator.break_sequence()``
    before a pair after a hole), same rejection counters as the node.

    Returns
    -------
    records : list of Estimate
        One per pair. ``step`` counts time steps: +1 for a consecutive pair, +the
        number of periods across a missing step, so a bag made from a CSV (holes
        included) gives the CSV's step labels.
    live : LiveEstimator
        Its ``counts``, ``rejected`` and ``missing_steps`` say what was dropped and why.

    Raises
    ------
    BagError
        With ``strict``, at the first message the node would reject (naming it).
    """
    try:
        live = LiveEstimator(problem, estimator=estimator)
    except ValueError as exc:
        raise BagError(str(exc)) from None
    s = live.settings
    records: list[Estimate] = []
    step, last = -1, None

    def add(processed: list[Processed]) -> None:
        nonlocal step, last
        for item in processed:
            stamp = item.pair.stamp
            period = live.clock.period
            if last is None:
                step = 0
            elif item.follows or not period:
                step += 1
            else:
                step += max(2, round((stamp - last) / (period * 1e9)))
            last = stamp
            records.append(item.estimate._replace(step=step))

    for sample in read_samples(path, problem.model.n, problem.model.m,
                               state_topic=state_topic, control_topic=control_topic,
                               mode=s.mode, velocity=s.velocity, progress=progress,
                               stream=stream, reader=live.reader):
        if sample.error is not None:
            if strict:
                msg = (f'{path}: {sample.kind} message received at t={sample.stamp} ns: '
                       f'{sample.error}')
                raise BagError(msg)
            live.reject(sample.error.reason, sample.kind)
            continue
        value = sample.value
        assert value is not None  # noqa: S101 - a Sample without an error has a value
        if sample.kind == 'joint_states':  # one message: x then u
            n = problem.model.n
            add(live.joint_state(sample.stamp, value[:n], value[n:]))
        elif sample.kind == 'state':
            add(live.state(sample.stamp, value))
        else:
            add(live.control(sample.stamp, value))
    add(live.flush())  # pairs still held by the step clock at the end
    return records, live


def _drop_summary(live: LiveEstimator) -> str:
    parts = [f'{k} {v}' for k, v in sorted(live.rejected.items()) if v]
    if live.missing_steps:
        parts.append(f'missing steps {live.missing_steps}')
    return ', '.join(parts)


def estimate_bag(problem: Problem, estimator: OnlineEstimator, path: str | Path,
                 state_topic: str | None = None, control_topic: str | None = None,
                 progress: bool | None = None, stream: TextIO | None = None,
                 strict: bool = False, counts: dict[str, int] | None = None,
                 ) -> list[Estimate]:
    """Run ``estimator`` over the pairs of a bag, as the live node would (see :func:`run_bag`).

    What was dropped (by reason) and the missing steps are counted in one
    ``sioc: warning:`` line on ``stream`` (stderr); ``counts``, when given, receives
    ``bad_input`` (messages dropped, pairs refused) and ``missing_steps``.

    Raises
    ------
    BagError
        Bad bag, topic or type (see :func:`read_samples`), a bag whose messages gave no
        pair at all (the reasons are named), or with ``strict`` a message the node would
        reject or a pair the estimator refuses.
    """
    stream = sys.stderr if stream is None else stream
    records, live = run_bag(problem, estimator, path, state_topic, control_topic, progress,
                            stream, strict)
    if strict and live.rejected['estimator_error']:
        msg = f'{path}: the estimator refused a pair (estimator_error)'
        raise BagError(msg)
    dropped = _drop_summary(live)
    c = live.counts
    if counts is not None:
        counts['bad_input'] = sum(live.rejected.values())
        counts['missing_steps'] = live.missing_steps
    if not records:
        got = f"{c['state_messages']} state and {c['control_messages']} control messages"
        msg = f'{path}: no (state, control) pair in the bag ({got}'
        msg += f'; dropped: {dropped})' if dropped else ')'
        raise BagError(msg)
    if dropped:
        stream.write(f"sioc: warning: {path}: {c['pairs']} pairs; dropped: {dropped}\n")
    return records
