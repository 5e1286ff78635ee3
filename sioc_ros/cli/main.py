"""The ``sioc`` command line: a thin argparse layer over typed command functions.

Exit codes (stderr carries one line, never a traceback):

- 0: success, also with skipped bad rows/messages (counted in a ``sioc: warning:``
  line), and ``sioc bag record`` / ``sioc bag play`` ended by SIGINT or SIGTERM (their
  normal end; the bag written is closed and readable);
- 2: bad input (problem file, data, arguments): ``sioc: error: ...``;
- 130 / 143 (128 + the signal number): ``simulate``, ``estimate``, ``paper`` or
  ``bag info`` interrupted by SIGINT / SIGTERM before it finished: ``sioc: interrupted``.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sioc_core.errors import SiocError
from sioc_core.limits import MAX_STEPS
from sioc_ros.cli.args import add_allow_code, floats
from sioc_ros.nodes.signals import Stop
from sioc_ros.pipeline.params import load_problem

if TYPE_CHECKING:
    from collections.abc import Sequence

    from sioc_core.base import OnlineEstimator
    from sioc_core.problem import Problem
    from sioc_core.records import Estimate

__all__ = ['console', 'main']

BAG_SUFFIXES = ('.mcap', '.db3')


def _error(msg: str) -> int:
    print(f'sioc: error: {msg}', file=sys.stderr)
    return 2


def is_bag(path: str | Path) -> bool:
    """A rosbag2 (directory with metadata.yaml, or an .mcap/.db3 file) rather than CSV."""
    p = Path(path)
    return p.suffix in BAG_SUFFIXES or (p.is_dir() and (p / 'metadata.yaml').exists())


# ------------------------------------------------------------------------ commands
def simulate(config: str, out: str, steps: int | None = None,
             x0: np.ndarray | None = None, *, allow_code: bool = False) -> int:
    """Optimal data on ``demo.q_true`` to a CSV (or a bag when ``out`` says so).

    A linear system runs the closed loop ``u = clip(-K x)``, ``K`` from ``control.dlqr``;
    a URDF model one Crocoddyl FDDP episode (``sioc_core.robots.plan_episode``); another
    user model the finite-horizon optimum (``sioc_core.simulate.optimal_trajectory``).
    With ``demo.q_switch`` the weights change at pair ``demo.switch_step``, from the
    state reached (:func:`sioc_ros.pipeline.demo_data.clean_run`). The observed pairs
    carry Gaussian noise of the ``noise`` section's stds (else ``demo.noise_std``), the
    states' drawn first, seed ``demo.seed``.
    """
    from sioc_core.data import write_csv  # noqa: PLC0415
    from sioc_ros.pipeline.demo_data import clean_run, measurement_stds  # noqa: PLC0415

    problem = load_problem(config, allow_code=allow_code)
    demo = problem.demo()
    model = problem.model
    if x0 is not None and x0.shape[0] != model.n:
        return _error(f'--x0 has {x0.shape[0]} values, the state has n={model.n}')
    if steps is not None and not 1 <= steps <= MAX_STEPS:
        return _error(f'--steps must be in [1, {MAX_STEPS}], got {steps}')
    start = demo.x0 if x0 is None else x0
    count = demo.steps if steps is None else steps
    try:
        xs, us, _end = clean_run(problem, start, count)
    except ValueError as exc:
        return _error(str(exc))
    sx, su = measurement_stds(problem)
    if np.any(sx > 0.0) or np.any(su > 0.0):
        rng = np.random.default_rng(demo.seed)
        xs = xs + rng.normal(0.0, sx, xs.shape)
        us = us + rng.normal(0.0, su, us.shape)
    if is_bag(out):
        from sioc_ros.pipeline import bag  # noqa: PLC0415 - needs rosbags only when asked

        bag.write_trajectory(out, xs, us)
    else:
        write_csv(out, xs, us)
    print(f'wrote {xs.shape[0]} steps to {out}', file=sys.stderr)
    return 0


def _print_records(records: Sequence[Estimate], fmt: str, labels: Sequence[str]) -> None:
    out = sys.stdout
    # the table's statistic: the method's decision statistic, stats' first key
    key = next((next(iter(r.stats)) for r in records if r.stats), 'stats')
    if fmt == 'table':
        out.write(f"{'step':>6} {'action':>9} {'dim':>4} {'id':>3} {key:>11}  weights\n")
    for rec in records:
        if fmt == 'jsonl':
            out.write(json.dumps(rec.to_dict()) + '\n')
            continue
        dim = '-' if rec.dim is None else str(rec.dim)
        value = None if rec.stats is None else rec.stats.get(key)
        stat = '-' if value is None else f'{value:11.2e}'
        w = '-' if rec.weights is None else ' '.join(f'{v:.6g}' for v in rec.weights)
        out.write(f'{rec.step:>6} {rec.action:>9} {dim:>4} {"*" if rec.identified else "":>3} '
                  f'{stat:>11}  {w}\n')
    if fmt == 'table':
        out.write(f"labels: {' '.join(labels)}\n")


def estimate_rows(estimator: OnlineEstimator, steps: Sequence[int], xs: np.ndarray,
                  us: np.ndarray) -> tuple[list[Estimate], list[int]]:
    """:func:`sioc_core.base.batch`, but a pair the estimator refuses is dropped as the node does.

    A refused pair (``ValueError``, e.g. values whose squares overflow) is left out and
    the sequence broken after it; returns the records and the refused steps.
    """
    records: list[Estimate] = []
    refused: list[int] = []
    last: int | None = None
    for k, x, u in zip(steps, xs, us, strict=True):
        if last is not None and int(k) != last + 1:
            estimator.break_sequence()
        last = int(k)
        try:
            records.append(estimator.update(x, u, step=int(k)))
        except ValueError:
            refused.append(int(k))
            estimator.break_sequence()
    return records, refused


def _lines(items: Sequence[int], word: str) -> str:
    shown = ', '.join(str(i) for i in items[:5]) + (', ...' if len(items) > 5 else '')
    return f"{word}{'s' if len(items) > 1 else ''} {shown}"


def estimate_csv(problem: Problem, estimator: OnlineEstimator, path: str,
                 strict: bool = False, counts: dict[str, int] | None = None,
                 ) -> list[Estimate]:
    """The records of a trajectory CSV; bad rows are skipped and counted on stderr.

    A row with NaN/Inf or a magnitude above ``MAX_MAGNITUDE`` is skipped (its step is
    then missing: the sequence breaks there), as is a pair the estimator refuses; one
    ``sioc: warning:`` line counts them by reason with their line numbers (or step).
    With ``strict`` the first such row is a :class:`~sioc_core.data.DataError`.
    ``counts``, when given, receives ``bad_input``: the rows skipped and pairs refused.
    """
    from sioc_core.data import DataError, SkippedRow, read_csv  # noqa: PLC0415

    skipped: list[SkippedRow] | None = None if strict else []
    steps, xs, us = read_csv(path, problem.model.n, problem.model.m, skipped)
    records, refused = estimate_rows(estimator, [int(k) for k in steps], xs, us)
    if refused and strict:
        msg = f'{path}: the estimator refused the pair of step {refused[0]} (estimator_error)'
        raise DataError(msg)
    parts = []
    for reason in ('non_finite', 'absurd_magnitude', 'duplicate_step', 'step_backwards'):
        lines = [row.line for row in skipped or [] if row.reason == reason]
        if lines:
            parts.append(f'{reason} {len(lines)} ({_lines(lines, "line")})')
    if refused:
        parts.append(f'estimator_error {len(refused)} ({_lines(refused, "step")})')
    if counts is not None:
        counts['bad_input'] = len(skipped or []) + len(refused)
    if not records:
        msg = f'{path}: no usable row' + (f" (dropped: {', '.join(parts)})" if parts else '')
        raise DataError(msg)
    if parts:
        print(f"sioc: warning: {path}: {len(records)} pairs; dropped: {', '.join(parts)}; "
              'the sequence breaks at each', file=sys.stderr)
    return records


def estimate_records(config: str, data: str, method: str | None = None,
                     bag_options: dict[str, Any] | None = None, strict: bool = False,
                     counts: dict[str, int] | None = None,
                     notes: list[str] | None = None, *,
                     allow_code: bool = False) -> tuple[Problem, list[Estimate]]:
    """The problem of ``config`` and the records of ``data`` (a CSV or a bag), one per pair.

    What ``sioc estimate`` prints and ``sioc fleet`` tabulates. ``counts``, when given,
    receives ``bad_input`` (rows or messages dropped) and, for a bag, ``missing_steps``;
    ``notes``, when given, receives the estimator's word on pairs off the model's
    dynamics, if it has one (docs/numerics.md). ``allow_code``: ``--allow-code``, a
    ``system.model`` factory may run (docs/problem-file.md).
    """
    problem = load_problem(config, allow_code=allow_code)
    estimator = problem.estimator(method)
    if is_bag(data):
        from sioc_ros.pipeline import bag  # noqa: PLC0415

        records = bag.estimate_bag(problem, estimator, data, strict=strict, counts=counts,
                                   **(bag_options or {}))
    else:
        records = estimate_csv(problem, estimator, data, strict, counts)
    dynamics = getattr(estimator, 'dynamics', None)
    note = dynamics.summary() if dynamics is not None else ''
    if note and notes is not None:
        notes.append(note)
    return problem, records


def estimate(config: str, data: str, fmt: str = 'jsonl', method: str | None = None,
             bag_options: dict[str, Any] | None = None, strict: bool = False, *,
             allow_code: bool = False) -> int:
    """Run the estimator over a CSV (or bag) and print one record per pair.

    Bad samples (NaN, Inf, absurd magnitudes; in a bag also every message the node
    would reject) are skipped and counted in one ``sioc: warning:`` line on stderr and
    the exit code stays 0, as the live node drops, counts and goes on. ``strict``
    refuses them instead (exit 2, naming the file and line or message). Pairs off the
    model's dynamics are counted in one more warning line, which says when there are so
    many that the model does not match the data.
    """
    notes: list[str] = []
    problem, records = estimate_records(config, data, method, bag_options, strict,
                                        notes=notes, allow_code=allow_code)
    _print_records(records, fmt, problem.model.labels)
    for note in notes:  # pairs off x_(k+1) = f(x_k, u_k): said plainly (docs/numerics.md)
        print(f'sioc: warning: {data}: {note}', file=sys.stderr)
    return 0


def paper(name: str, plot: str | None = None, method: str | None = None) -> int:
    """Reproduce sim1/sim2, print a summary, optionally write the figures."""
    from sioc_core.paper import run_simulation  # noqa: PLC0415

    run = run_simulation(name, method)
    problem: Problem = run.problem
    print(f'{name}: {run.xs.shape[0]} steps, method {method or problem.method}, '
          f'true q = {run.q_true.tolist()}')
    print(f"{'step':>5} {'action':>9} {'dim':>4} {'cycle':>5}  rel.error")
    errors = dict(run.errors())
    for rec in run.records:
        dim = '-' if rec.dim is None else rec.dim
        err = f'{errors[rec.step]:.2e}' if rec.step in errors else ''
        print(f'{rec.step:>5} {rec.action:>9} {dim!s:>4} {rec.steps_in_cycle:>5}  {err}')
    cycles = [r.steps_in_cycle for r in run.records if r.identified]
    print(f'identifications: {len(errors)}, steps per cycle: max {max(cycles, default=0)}, '
          f'max relative error {max(errors.values(), default=float("nan")):.2e}')
    if plot is not None:
        from sioc_ros.cli.plots import plot_run  # noqa: PLC0415

        active = ([not problem.box.interior(u) for u in run.us] if problem.box is not None
                  else None)
        paths = plot_run(plot, name, run.xs, run.us, run.records, run.q_true,
                         problem.model.labels, active)
        print('figures: ' + ' '.join(str(p) for p in paths))
    return 0


# ------------------------------------------------------------------------ parser
def _subparser(parser: argparse.ArgumentParser,
               args: argparse.Namespace) -> argparse.ArgumentParser:
    """The deepest sub-command parser ``args`` went through (``sioc bag play``'s ...)."""
    for dest in ('command', 'bag_command'):
        actions = [a for a in parser._actions
                   if isinstance(a, argparse._SubParsersAction)]
        name = getattr(args, dest, None)
        if not actions or name not in actions[0].choices:
            break
        parser = actions[0].choices[name]
    return parser


def build_parser() -> argparse.ArgumentParser:
    """The ``sioc`` argument parser (sub-commands simulate, estimate, paper, crb, fleet, bag)."""
    parser = argparse.ArgumentParser(prog='sioc', description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest='command', required=True)

    p = sub.add_parser('simulate', help='optimal data from a problem file (LQR; FDDP for a URDF)')
    p.add_argument('config')
    p.add_argument('--out', required=True, help='trajectory .csv (or .mcap/.db3 bag)')
    p.add_argument('--steps', type=int)
    p.add_argument('--x0', type=floats, help='initial state a,b,c (default demo.x0)')
    add_allow_code(p)

    p = sub.add_parser('estimate', help='estimate q from a trajectory CSV or a bag')
    p.add_argument('config')
    p.add_argument('--data', required=True)
    p.add_argument('--format', choices=('jsonl', 'table'), default='jsonl')
    p.add_argument('--method', help='override estimator.method')
    p.add_argument('--state-topic', help='bag: topic of the states')
    p.add_argument('--control-topic', help='bag: topic of the controls')
    p.add_argument('--strict', action='store_true',
                   help='refuse bad rows/messages (exit 2) instead of skipping and counting '
                        'them')
    add_allow_code(p)

    p = sub.add_parser('paper', help="reproduce the paper's simulations")
    p.add_argument('name', choices=('sim1', 'sim2'))
    p.add_argument('--plot', nargs='?', const='figures', metavar='DIR',
                   help='write PNG figures to DIR (default ./figures)')
    p.add_argument('--method', help='override estimator.method')

    from sioc_ros.cli.crb_command import add_crb_parser  # noqa: PLC0415
    from sioc_ros.cli.fleet_command import add_fleet_parser  # noqa: PLC0415

    add_crb_parser(sub)
    add_fleet_parser(sub)

    try:
        from sioc_ros.cli.bag_commands import add_bag_parser  # noqa: PLC0415
    except ImportError:
        pass
    else:
        add_bag_parser(sub)
    return parser


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived during a command (``signum`` says which)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _interrupt(signum: int, frame: Any) -> None:
    del frame
    raise Interrupted(signum)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``sioc`` console script (exit codes: the module docstring)."""
    previous = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):  # SIGTERM as SIGINT: no traceback
            previous[sig] = signal.signal(sig, _interrupt)
    except ValueError:  # not the main thread: leave the handlers alone
        pass
    try:
        return _run(argv)
    except KeyboardInterrupt as exc:
        signum = exc.signum if isinstance(exc, Interrupted) else int(signal.SIGINT)
        print(f'sioc: interrupted ({signal.Signals(signum).name})', file=sys.stderr)
        return 128 + signum
    finally:
        for sig, handler in previous.items():  # ending (console): a late signal is ignored
            signal.signal(sig, signal.SIG_IGN if Stop.process_exits_after else handler)


def console(argv: Sequence[str] | None = None) -> int:
    """The ``sioc`` console script: :func:`main` in a process that ends when it returns.

    A second Ctrl-C after the command has cleaned up (a bag closed, ROS shut down) is
    then ignored instead of raising ``KeyboardInterrupt`` on the way out
    (:attr:`sioc_ros.nodes.signals.Stop.process_exits_after`).
    """
    Stop.process_exits_after = True
    return main(argv)


def _run(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args, unknown = parser.parse_known_args(argv)
    if unknown:  # the sub-command's usage, not the top-level one
        _subparser(parser, args).error(f"unrecognized arguments: {' '.join(unknown)}")
    try:
        if args.command == 'simulate':
            return simulate(args.config, args.out, args.steps, args.x0,
                            allow_code=args.allow_code)
        if args.command == 'estimate':
            bag_options = {k: v for k, v in (('state_topic', args.state_topic),
                                             ('control_topic', args.control_topic)) if v}
            return estimate(args.config, args.data, args.format, args.method, bag_options,
                            args.strict, allow_code=args.allow_code)
        if args.command == 'paper':
            return paper(args.name, args.plot, args.method)
        return int(args.run(args))
    except SiocError as exc:
        return _error(str(exc))
    except BrokenPipeError:
        return 0


if __name__ == '__main__':
    sys.exit(main())
