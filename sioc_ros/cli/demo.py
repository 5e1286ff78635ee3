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

``--noise S`` runs the noisy case: the relative level S becomes absolute stds, S × the
per-coordinate std of a clean demo episode (:func:`sioc_ros.pipeline.demo_data.relative_stds`),
given to both nodes as ``noise.state_std`` / ``noise.control_std``: the publisher adds
that noise and the estimator, told the noise, runs the noisy-data estimator (the default
with a ``noise`` section). The demo then prints ``q̂ ± 1.96·std`` against the truth and
exits 0 when the final estimate is consistent with its covariance (a χ² test of the
Mahalanobis distance at the level :data:`~sioc_ros.pipeline.demo_data.CONSISTENCY_LEVEL`).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sioc_core.errors import SiocError
from sioc_core.paper import config_path
from sioc_ros.cli.plots import plot_live
from sioc_ros.cli.rosenv import ros_env
from sioc_ros.pipeline.demo_data import CONSISTENCY_LEVEL, consistency, relative_stds
from sioc_ros.pipeline.params import load_problem, problem_from_params

if TYPE_CHECKING:
    from collections.abc import Iterable, Sequence

    from numpy.typing import NDArray

    from sioc_core.problem import Problem
    from sioc_ros.nodes.monitor import DemoMonitor

    Array = NDArray[np.float64]


__all__ = ['DemoSpec', 'main', 'noise_args', 'noise_params', 'run_demo']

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


def _fmt(values: Iterable[float]) -> str:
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


def _report_uncertainty(monitor: DemoMonitor, truth: Array, labels: Sequence[str]) -> bool:
    """Print ``q̂ ± 1.96·std`` against the truth per weight; ``True`` when consistent.

    The test: the final error's Mahalanobis distance under the final covariance is below
    the ``1 − CONSISTENCY_LEVEL`` quantile of its χ² (:func:`consistency`).
    """
    if not monitor.identified:
        print('no identification')
        return False
    last = len(monitor.identified) - 1
    q = monitor.identified[-1][1]
    std, C = monitor.std_of(last), monitor.covariance_of(last)
    if std is None or C is None:
        print(f'the final estimate carries no std ({len(monitor.stds)} std messages for '
              f'{len(monitor.identified)} estimates)')
        return False
    print('final q̂ ± 1.96·std against the truth:')
    width = max(len(label) for label in labels)
    for label, v, s, t in zip(labels, q, std, truth, strict=True):
        z = 'known' if s == 0.0 else f'{(v - t) / s:+.2f}'
        print(f'  {label:>{width}} {v:11.5f} ± {1.96 * s:9.5f}   true {t:9.5f}   '
              f'(q̂ − q)/std {z}')
    ok, d2, dof, limit = consistency(q, truth, C)
    err = float(np.linalg.norm(q - truth) / np.linalg.norm(truth))
    rms = float(np.sqrt(max(float(np.trace(C)), 0.0)) / np.linalg.norm(q))
    inside = sum(abs(v - t) <= 1.96 * s for v, s, t in zip(q, std, truth, strict=True)
                 if s > 0.0)
    print(f'relative error: final {err:.2e}, relative rms std {rms:.2e}; {inside} of '
          f'{int(np.count_nonzero(std))} free weights within 1.96 std')
    print(f'consistency: Mahalanobis d² = (q̂ − q)ᵀ C⁺ (q̂ − q) = {d2:.2f} on {dof} free '
          f'weights; χ²_{dof} {1.0 - CONSISTENCY_LEVEL:g}-quantile {limit:.2f}: '
          + ('consistent' if ok else 'INCONSISTENT'))
    return ok


def noise_args(problem: Problem, sigma: float) -> list[str]:
    """``-p noise.state_std:=[…] -p noise.control_std:=[…]`` for a relative level ``sigma``."""
    sx, su = relative_stds(problem, sigma)
    return [arg for key, values in (('noise.state_std', sx), ('noise.control_std', su))
            for arg in ('-p', f"{key}:=[{', '.join(f'{v:.9e}' for v in values)}]")]


def _print_logs(log_dir: str, names: Sequence[str]) -> None:
    print(f'demo FAILED; node logs in {log_dir}', file=sys.stderr)
    for name in names:
        text = Path(log_dir, f'{name}.log').read_text(errors='replace')
        print(f'--- {name} (last lines)\n' + '\n'.join(text.splitlines()[-15:]),
              file=sys.stderr)


class _Run:
    """The processes of one demo run: estimator, publisher, optional recorder."""

    def __init__(self, config: Path, env: dict[str, str], log_dir: str, publisher: str,
                 record: Path | None, extra: Sequence[str] = ()) -> None:
        self.config, self.env, self.publisher, self.record = config, env, publisher, record
        self.extra = list(extra)  # parameters both nodes get (the noise section)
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
        self.start('estimator', _child('sioc_ros.nodes.estimator', self.config,
                                       [*mode_arg, *self.extra]))
        if self.record is not None:  # bag recorder: inputs and estimator outputs
            topics = [f'{NAMESPACE}/{t}' for t in (
                *INPUT_TOPICS[mode], 'true_weights', 'sioc_estimator/intersection_dim',
                'sioc_estimator/weights', 'sioc_estimator/weights_std',
                'sioc_estimator/weights_covariance')]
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
        [*mode_arg, *run.extra, '-p', f'demo.max_steps:={steps}', '-p', f'demo.rate:={rate}',
         '-p', f'demo.wait_for_subscribers:={listeners}']))
    est = run.procs['estimator']
    finished = monitor.spin_until(lambda: pub.poll() is not None or est.poll() is not None,
                                  timeout)
    # the tail: every published pair's dim (bounded wait)
    monitor.spin_until(lambda: len(monitor.dims) >= steps, 3.0)
    monitor.spin_until(lambda: False, 0.2)
    return finished


@dataclass(frozen=True)
class DemoSpec:
    """What one demo run does (the options of ``python -m sioc_ros.cli.demo``).

    ``publisher``: ``demo_lqr`` or ``robot_planner`` (a URDF problem, ``joint_states``
    input); ``rate`` ``None`` keeps the file's (the robot planner's: ``1/dt``).
    ``record``: also record the run (inputs and the estimator's outputs) into this bag
    with ``sioc bag record``; the publisher then waits for the recorder too.
    ``noise``: a relative noise level (the module docstring): "recovered" then means
    consistent with the final covariance instead of within ``tolerance``.
    """

    config: Path
    steps: int
    rate: float | None
    mode: str
    figures: Path
    domain_id: int | None = None
    timeout: float = 60.0
    tolerance: float = 1e-6
    record: Path | None = None
    publisher: str = 'demo_lqr'
    noise: float | None = None


def _header(spec: DemoSpec, problem: Problem, rate: float, env: dict[str, str],
            extra: Sequence[str]) -> None:
    """The first lines: the run, the truth and the noise."""
    print(f'sioc live demo: {spec.config.name}, {spec.steps} pairs at {rate:g} Hz, '
          f'{spec.mode} input, namespace {NAMESPACE}, ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]}, '
          f'discovery {env["ROS_AUTOMATIC_DISCOVERY_RANGE"]}')
    demo = problem.demo()
    print(f'true q = {_fmt(demo.q_true)}  ({" ".join(problem.model.labels)})'
          + ('' if demo.q_switch is None else
             f'; from pair {demo.switch_step} on {_fmt(demo.q_switch)}'), flush=True)
    if spec.noise is not None:
        print(f'noise: σ = {spec.noise:g} × the per-coordinate std of a clean demo episode: '
              + ' '.join(extra[1::2]) + f'; estimator method {_method(problem, extra)}',
              flush=True)


def _method(problem: Problem, extra: Sequence[str]) -> str:
    """The estimator's method with the noise parameters ``extra`` given to the node."""
    if not extra:
        return problem.method
    return problem_from_params({**problem.params, **noise_params(extra)}).method


def run_demo(spec: DemoSpec) -> int:
    """Run the live demo; returns the exit code (0: recovered, both nodes clean)."""
    problem = load_problem(spec.config)  # refuse a bad file before starting anything
    joints = (getattr(problem.model, 'joints', None) if spec.mode == 'joint_states'
              else None)
    rate = _rate(problem, spec.publisher, spec.rate)
    extra = [] if spec.noise is None else noise_args(problem, spec.noise)
    log_dir = tempfile.mkdtemp(prefix='sioc-demo-')
    env = ros_env(spec.domain_id, os.path.join(log_dir, 'ros'))
    os.environ.update({k: v for k, v in env.items() if k.startswith('ROS_')})
    _header(spec, problem, rate, env, extra)

    from sioc_ros.nodes.monitor import INTERRUPTS, DemoMonitor  # noqa: PLC0415

    monitor = DemoMonitor(problem.model.n_f, spec.mode, NAMESPACE, joints=joints,
                          with_std=_method(problem, extra) == 'noisy')
    mode_arg = ['-p', f'input.mode:={spec.mode}']
    run = _Run(spec.config, env, log_dir, spec.publisher, spec.record, extra)
    finished = False
    try:
        run.start_estimator_and_recorder(mode_arg, spec.mode)
        finished = _drive(run, monitor, mode_arg, spec.steps, rate, spec.timeout)
    except INTERRUPTS:
        print('interrupted', file=sys.stderr)
    finally:
        run.stop_all()
        monitor.close()
    ok = _summary(spec, problem, monitor, run, finished)
    if not ok:
        _print_logs(log_dir, list(run.logs))
        return 1
    return 0


def _summary(spec: DemoSpec, problem: Problem, monitor: DemoMonitor, run: _Run,
             finished: bool) -> bool:
    """The figure and the last lines; ``True`` when the run succeeded."""
    labels = problem.model.labels
    truth = monitor.truth if monitor.truth is not None else problem.demo().q_true
    robot = spec.publisher == 'robot_planner'
    name = f'demo_{spec.config.stem}.png' if robot else 'demo_live.png'
    figure = plot_live(spec.figures / name, monitor, labels,
                       f'sioc live demo: {spec.publisher} → sioc_estimator over DDS'
                       + ('' if spec.noise is None else f', noise σ = {spec.noise:g}'))
    print('processes ended: ' + ', '.join(f'{name} pid {proc.pid}'
                                         for name, proc in run.procs.items()))
    print(f'pairs processed: {len(monitor.dims)} of {spec.steps}; identifications: '
          f'{len(monitor.identified)}; exit codes: {spec.publisher} '
          f'{run.codes.get(spec.publisher)}, estimator {run.codes.get("estimator")}')
    lag = monitor.lag()
    if lag.size:
        print(f'estimator lag behind the publisher (state → its dim): median '
              f'{1e3 * float(np.median(lag)):.1f} ms, p99 {1e3 * float(np.percentile(lag, 99)):.1f}'
              f' ms, max {1e3 * float(lag.max()):.1f} ms over {lag.size} pairs')
    ok = finished and run.clean() and len(monitor.dims) == spec.steps
    recovered = (_report_weights(monitor, truth, spec.tolerance) if spec.noise is None
                 else _report_uncertainty(monitor, truth, labels))
    ok = recovered and ok
    print(f'plot: {figure}')
    if spec.record is not None:
        ok = ok and run.codes.get('record') == 0 and spec.record.exists()
        topics = (f'--state-topic {NAMESPACE}/joint_states' if spec.mode == 'joint_states'
                  else f'--state-topic {NAMESPACE}/state --control-topic {NAMESPACE}/control')
        print(f'recorded: {spec.record} (estimate it offline: sioc estimate {spec.config} '
              f'--data {spec.record} {topics})')
    return ok


def noise_params(extra: Sequence[str]) -> dict[str, list[float]]:
    """The noise keys of :func:`noise_args`, as the nodes will read them."""
    out = {}
    for arg in extra[1::2]:
        key, value = arg.split(':=', 1)
        out[key] = [float(v) for v in value.strip('[]').split(',')]
    return out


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
    parser.add_argument('--noise', type=float, metavar='SIGMA',
                        help='measurement noise of SIGMA x the per-coordinate std of a clean '
                             'demo episode on the published x and u; the estimator is told '
                             '(noise.state_std / control_std) and runs the noisy-data method; '
                             'exit 0 when the final estimate is consistent with its covariance')
    args = parser.parse_args(argv)
    if args.record is not None and args.record.exists():
        parser.error(f'--record: {args.record} exists already; bags are never overwritten')
    robot = args.robot is not None
    steps = args.steps if args.steps is not None else (300 if robot else 120)
    rate = args.rate if args.rate is not None or robot else 50.0
    if steps < 1 or (rate is not None and rate <= 0.0):
        parser.error('--steps and --rate must be positive')
    if args.noise is not None and not args.noise > 0.0:
        parser.error(f'--noise must be positive, got {args.noise:g}')
    try:
        config = args.config or config_path(args.robot if robot else 'demo')
        return run_demo(DemoSpec(config, steps, rate, 'joint_states' if robot else args.mode,
                                 args.figures, args.domain_id, args.timeout, args.tolerance,
                                 args.record, 'robot_planner' if robot else 'demo_lqr',
                                 args.noise))
    except (SiocError, FileNotFoundError) as exc:
        print(f'sioc demo: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
