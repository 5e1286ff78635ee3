"""The main job: the live demo, demo LQR publisher → estimator over real DDS.

``python -m sioc_ros.cli.demo`` (what ``bash scripts/demo.sh`` runs) starts the
``demo_lqr`` publisher (with ``--robot NAME``: the ``robot_planner`` node on
``config/NAME.yaml``, a URDF arm on ``joint_states``) and the ``sioc_estimator`` node
as two separate processes in
the namespace ``/sioc_demo`` with the network rule (loopback-only discovery, a
private ``ROS_DOMAIN_ID``, logs in a temporary ``ROS_LOG_DIR``), listens to the
estimator from this process, prints each step's intersection dimension and the
converging weights against the truth, saves a plot, stops the estimator with SIGINT
and exits 0 when the weights were recovered and both nodes ended cleanly.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sioc_core.errors import SiocError
from sioc_core.paper import config_path
from sioc_ros.cli.plots import plot_live
from sioc_ros.cli.rosenv import ros_env
from sioc_ros.pipeline.params import load_problem

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import NDArray

    from sioc_core.problem import Problem
    from sioc_ros.nodes.monitor import DemoMonitor

    Array = NDArray[np.float64]


__all__ = ['main', 'run_demo']

NAMESPACE = '/sioc_demo'


def _child(module: str, config: Path, extra: list[str]) -> list[str]:
    return [sys.executable, '-m', module, '--ros-args', '--params-file', str(config),
            '-r', f'__ns:={NAMESPACE}', *extra]


def _stop(proc: subprocess.Popen[bytes], timeout: float = 10.0) -> int:
    """SIGINT, then SIGKILL if it does not end; returns its exit code."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            return proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            return proc.wait()
    return int(proc.returncode)


def _fmt(values: Sequence[float]) -> str:
    return '[' + ' '.join(f'{v:8.5f}' for v in values) + ']'


#: The topics each input mode publishes (recorded with ``--record``).
INPUT_TOPICS = {'stamped': ('state', 'control'), 'array': ('state', 'control'),
                'joint_states': ('joint_states',)}


def _rate(problem: Problem, publisher: str, rate: float | None) -> float:
    """Pairs per second: ``rate``, else the robot's ``1/dt`` or ``demo.rate``."""
    if rate is not None:
        return rate
    dt = problem.params.get('system.dt')
    if publisher == 'robot_planner' and dt:
        return 1.0 / float(dt)
    return float(problem.params['demo.rate'])


def _report_weights(monitor: DemoMonitor, truth: Array, tolerance: float) -> bool:
    """Print the final q̂ against the truth; ``True`` when within ``tolerance``."""
    if not monitor.identified:
        print('no identification')
        return False
    q = monitor.identified[-1][1]
    errors = [float(np.linalg.norm(w - truth) / np.linalg.norm(truth))
              for _, w in monitor.identified]
    print(f'final q̂ = {_fmt(q)}\ntrue  q = {_fmt(truth)}\n'
          f'relative error: final {errors[-1]:.2e}, max {max(errors):.2e} '
          f'(tolerance {tolerance:g})')
    return errors[-1] <= tolerance


def _print_logs(log_dir: str, names: Sequence[str]) -> None:
    print(f'demo FAILED; node logs in {log_dir}', file=sys.stderr)
    for name in names:
        text = Path(log_dir, f'{name}.log').read_text(errors='replace')
        print(f'--- {name} (last lines)\n' + '\n'.join(text.splitlines()[-15:]),
              file=sys.stderr)


class _Run:
    """The processes of one demo run: estimator, publisher, optional recorder."""

    def __init__(self, config: Path, env: dict[str, str], log_dir: str, publisher: str,
                 record: Path | None) -> None:
        self.config, self.env, self.publisher, self.record = config, env, publisher, record
        names = ('estimator', publisher, *(('record',) if record is not None else ()))
        self.logs = {name: open(os.path.join(log_dir, f'{name}.log'), 'wb')
                     for name in names}
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.codes: dict[str, int] = {}

    def start(self, name: str, cmd: list[str]) -> subprocess.Popen[bytes]:
        proc = subprocess.Popen(cmd, env=self.env, stdout=self.logs[name],
                                stderr=subprocess.STDOUT)
        self.procs[name] = proc
        return proc

    def start_estimator_and_recorder(self, mode_arg: list[str], mode: str) -> None:
        self.start('estimator', _child('sioc_ros.nodes.estimator', self.config, mode_arg))
        if self.record is not None:  # bag recorder: inputs and estimator outputs
            topics = [f'{NAMESPACE}/{t}' for t in (
                *INPUT_TOPICS[mode], 'true_weights', 'sioc_estimator/intersection_dim',
                'sioc_estimator/weights')]
            self.start('record', [sys.executable, '-m', 'sioc_ros.cli', 'bag', 'record',
                                  str(self.record), '--topics', *topics])

    def stop_all(self) -> None:
        for name in (self.publisher, 'estimator', 'record'):
            if name in self.procs:
                self.codes.setdefault(name, _stop(self.procs[name],
                                                  30.0 if name == 'record' else 10.0))
        for handle in self.logs.values():
            handle.close()

    def clean(self) -> bool:
        return bool(self.codes) and all(code == 0 for code in self.codes.values())


def _drive(run: _Run, monitor: DemoMonitor, mode_arg: list[str], steps: int, rate: float,
           timeout: float) -> bool:
    """Start the publisher once the estimator (and recorder) listen; wait for the end."""
    # this monitor must hear the estimator before any pair flows (volatile topics lose
    # what is published before a subscription is matched)
    if not monitor.spin_until(monitor.estimator_matched, min(timeout, 30.0)):
        print('the estimator did not come up', file=sys.stderr)
        return False
    monitor.spin_until(lambda: False, 0.3)  # let the estimator's side match us too
    # no pair is published before the estimator, this monitor (and the recorder) listen
    listeners = 2 if run.record is None else 3
    pub = run.start(run.publisher, _child(
        f'sioc_ros.nodes.{run.publisher}', run.config,
        [*mode_arg, '-p', f'demo.max_steps:={steps}', '-p', f'demo.rate:={rate}',
         '-p', f'demo.wait_for_subscribers:={listeners}']))
    est = run.procs['estimator']
    finished = monitor.spin_until(lambda: pub.poll() is not None or est.poll() is not None,
                                  timeout)
    # the tail: every published pair's dim (bounded wait)
    monitor.spin_until(lambda: len(monitor.dims) >= steps, 3.0)
    monitor.spin_until(lambda: False, 0.2)
    return finished


def run_demo(config: Path, steps: int, rate: float | None, mode: str, figures: Path,
             domain_id: int | None, timeout: float, tolerance: float,
             record: Path | None = None, publisher: str = 'demo_lqr') -> int:
    """Run the live demo; returns the exit code (0: recovered, both nodes clean).

    ``record``: also record the run (inputs and the estimator's outputs) into this bag
    with ``sioc bag record``; the publisher then waits for the recorder too.
    ``publisher``: ``demo_lqr`` or ``robot_planner`` (a URDF problem, ``joint_states``
    input); ``rate`` ``None`` keeps the file's (the robot planner's: ``1/dt``).
    """
    problem = load_problem(config)  # refuse a bad file before starting anything
    truth_file = problem.demo().q_true
    labels = problem.model.labels
    joints = getattr(problem.model, 'joints', None) if mode == 'joint_states' else None
    rate = _rate(problem, publisher, rate)
    log_dir = tempfile.mkdtemp(prefix='sioc-demo-')
    env = ros_env(domain_id, os.path.join(log_dir, 'ros'))
    os.environ.update({k: v for k, v in env.items() if k.startswith('ROS_')})
    print(f'sioc live demo: {config.name}, {steps} pairs at {rate:g} Hz, {mode} input, '
          f'namespace {NAMESPACE}, ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]}, '
          f'discovery {env["ROS_AUTOMATIC_DISCOVERY_RANGE"]}')
    print(f'true q = {_fmt(truth_file)}  ({" ".join(labels)})', flush=True)

    from sioc_ros.nodes.monitor import INTERRUPTS, DemoMonitor  # noqa: PLC0415

    monitor = DemoMonitor(problem.model.n_f, mode, NAMESPACE, joints=joints)
    mode_arg = ['-p', f'input.mode:={mode}']
    run = _Run(config, env, log_dir, publisher, record)
    finished = False
    try:
        run.start_estimator_and_recorder(mode_arg, mode)
        finished = _drive(run, monitor, mode_arg, steps, rate, timeout)
    except INTERRUPTS:
        print('interrupted', file=sys.stderr)
    finally:
        run.stop_all()
        monitor.close()

    truth = monitor.truth if monitor.truth is not None else truth_file
    robot = publisher == 'robot_planner'
    figure = plot_live(figures / (f'demo_{config.stem}.png' if robot else 'demo_live.png'),
                       monitor, labels, f'sioc live demo: {publisher} → sioc_estimator over DDS')
    print('processes ended: ' + ', '.join(f'{name} pid {proc.pid}'
                                         for name, proc in run.procs.items()))
    print(f'pairs processed: {len(monitor.dims)} of {steps}; identifications: '
          f'{len(monitor.identified)}; exit codes: {publisher} {run.codes.get(publisher)}, '
          f'estimator {run.codes.get("estimator")}')
    ok = finished and run.clean() and len(monitor.dims) == steps
    ok = _report_weights(monitor, truth, tolerance) and ok
    print(f'plot: {figure}')
    if record is not None:
        ok = ok and run.codes.get('record') == 0 and record.exists()
        topics = (f'--state-topic {NAMESPACE}/joint_states' if mode == 'joint_states' else
                  f'--state-topic {NAMESPACE}/state --control-topic {NAMESPACE}/control')
        print(f'recorded: {record} (estimate it offline: sioc estimate {config} --data '
              f'{record} {topics})')
    if not ok:
        _print_logs(log_dir, list(run.logs))
        return 1
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m sioc_ros.cli.demo``: the live demo (README's first command runs it)."""
    parser = argparse.ArgumentParser(prog='python -m sioc_ros.cli.demo',
                                     description=__doc__.splitlines()[0])
    parser.add_argument('--config', type=Path, help='problem file (default config/demo.yaml)')
    parser.add_argument('--robot', metavar='NAME',
                        help='the robot demo: robot_planner on config/NAME.yaml (a URDF '
                             'problem, e.g. ur5), the estimator on joint_states')
    parser.add_argument('--steps', type=int,
                        help='pairs to publish (default 120; with --robot 300)')
    parser.add_argument('--rate', type=float,
                        help="pairs per second (default 50; with --robot the file's 1/dt)")
    parser.add_argument('--mode', choices=('stamped', 'array'), default='stamped',
                        help='input of the LQR demo (the robot demo uses joint_states)')
    parser.add_argument('--figures', type=Path, default=Path('figures'))
    parser.add_argument('--domain-id', type=int, help='ROS_DOMAIN_ID (default: inherited)')
    parser.add_argument('--timeout', type=float, default=60.0, help='seconds')
    parser.add_argument('--tolerance', type=float, default=1e-6,
                        help='largest accepted relative error of the final estimate')
    parser.add_argument('--record', type=Path, metavar='BAG',
                        help='also record the run into BAG (.mcap/.db3 file or directory)')
    args = parser.parse_args(argv)
    if args.record is not None and args.record.exists():
        parser.error(f'--record: {args.record} exists already; bags are never overwritten')
    robot = args.robot is not None
    steps = args.steps if args.steps is not None else (300 if robot else 120)
    rate = args.rate if args.rate is not None or robot else 50.0
    if steps < 1 or (rate is not None and rate <= 0.0):
        parser.error('--steps and --rate must be positive')
    try:
        config = args.config or config_path(args.robot if robot else 'demo')
        return run_demo(config, steps, rate, 'joint_states' if robot else args.mode,
                        args.figures, args.domain_id, args.timeout, args.tolerance,
                        args.record, 'robot_planner' if robot else 'demo_lqr')
    except (SiocError, FileNotFoundError) as exc:
        print(f'sioc demo: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
