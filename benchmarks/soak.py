"""Soak: 10⁶ updates through the core, 10⁵ pairs through the node; memory flat, ids keep coming.

Usage (the node part starts ROS processes: run it under the network rule)::

    . scripts/rosenv.sh && in_netns .venv/bin/python benchmarks/soak.py [--json OUT]
    .venv/bin/python benchmarks/soak.py --node-pairs 0          # core only

Core: ``SIOC.update`` on a re-exciting sim 1 stream (episodes of 40 steps from random
x0, a missing step between episodes, as the demo publisher does), 10⁶ updates. The
table gives, per tenth of the run, the resident memory (``/proc/self/statm``), the
identifications, the certified ones, the worst relative error, and the
floating-point warnings (overflow, invalid) seen; a non-finite weight or an exception
would abort the run.

Node: the estimator node and the demo publisher (``demo.rate`` pairs/s, episodes of
``demo.episode_steps``) as separate processes; this process samples the node's
resident memory (``/proc/PID/statm``) and its ``/diagnostics`` counters every second
until ``--node-pairs`` pairs were processed.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from sioc_core.paper import config_path
from sioc_core.problem import load_problem
from sioc_core.simulate import dlqr_gain, simulate_lqr

PAGE = os.sysconf('SC_PAGE_SIZE')
ROOT = Path(__file__).resolve().parents[1]
DOMAIN = 185


def rss_mb(pid: int | str = 'self') -> float:
    """Resident set size in MiB (``/proc/PID/statm``, second field)."""
    with open(f'/proc/{pid}/statm', encoding='ascii') as fh:
        return int(fh.read().split()[1]) * PAGE / 2**20


# ------------------------------------------------------------------ core
def soak_core(updates: int, seed: int = 0) -> dict[str, object]:
    problem = load_problem(config_path('sim1'))
    model = problem.linear
    assert model is not None
    q = problem.demo().q_true
    gain = dlqr_gain(model, q)
    rng = np.random.default_rng(seed)
    est = problem.estimator()
    blocks = 10
    per_block = updates // blocks
    rows = []
    done = 0
    t0 = time.perf_counter()
    rss_start = None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        for b in range(blocks):
            ids = cert = 0
            worst = 0.0
            n_warn = len(caught)
            while done < (b + 1) * per_block:
                xs, us = simulate_lqr(model, gain, rng.normal(size=model.n), 40)
                est.break_sequence()  # the hole between episodes
                for x, u in zip(xs, us, strict=True):
                    rec = est.update(x, u)
                    done += 1
                    if rec.identified:
                        w = rec.weights
                        if not np.all(np.isfinite(w)):
                            msg = f'non-finite weights at update {done}: {w}'
                            raise RuntimeError(msg)
                        ids += 1
                        cert += rec.certified
                        worst = max(worst, float(np.linalg.norm(w - q) / np.linalg.norm(q)))
                    if done == 10_000:
                        rss_start = rss_mb()
            rows.append({'updates': done, 'rss_mb': rss_mb(), 'identified': ids,
                         'certified': cert, 'worst_rel_error': worst,
                         'fp_warnings': len(caught) - n_warn,
                         'seconds': time.perf_counter() - t0})
    finite = bool(np.all(np.isfinite(est.R)))
    return {'updates': done, 'rss_start_mb': rss_start, 'rss_end_mb': rss_mb(),
            'blocks': rows, 'state_finite': finite, 'pairs_counter': est.k,
            'seconds': time.perf_counter() - t0}


def print_core(res: dict[str, object]) -> None:
    print(f"core: {res['updates']} updates in {res['seconds']:.0f} s; RSS after 10^4 "
          f"updates {res['rss_start_mb']:.1f} MiB, at the end {res['rss_end_mb']:.1f} MiB; "
          f"estimator state finite: {res['state_finite']}")
    print(f"{'updates':>9} {'RSS MiB':>8} {'ids':>6} {'certified':>9} {'worst err':>10} "
          f"{'fp warn':>7}")
    for r in res['blocks']:  # type: ignore[attr-defined]
        print(f"{r['updates']:>9} {r['rss_mb']:>8.1f} {r['identified']:>6} "
              f"{r['certified']:>9} {r['worst_rel_error']:>10.1e} {r['fp_warnings']:>7}")


# ------------------------------------------------------------------ node
def soak_node(pairs: int, rate: float, timeout: float) -> dict[str, object]:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor

    from sioc_ros.cli.rosenv import ros_env

    log_dir = tempfile.mkdtemp(prefix='sioc-soak-')
    env = ros_env(DOMAIN, log_dir)
    os.environ.update({k: v for k, v in env.items() if k.startswith('ROS_')})
    sim1 = str(config_path('sim1'))
    common = ['--ros-args', '--params-file', sim1]
    est = subprocess.Popen([sys.executable, '-m', 'sioc_ros.nodes.estimator', *common,
                            '-p', 'diagnostics.period:=1.0', '-p', 'input.qos_depth:=1000'],
                           env=env, cwd=ROOT, stdout=subprocess.DEVNULL,
                           stderr=subprocess.PIPE)
    demo = subprocess.Popen([sys.executable, '-m', 'sioc_ros.nodes.demo_lqr', *common,
                             '-p', f'demo.rate:={rate}', '-p', 'demo.episode_steps:=40',
                             '-p', 'demo.wait_for_subscribers:=1',
                             '-p', 'input.qos_depth:=1000'],
                            env=env, cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    node = rclpy.create_node('soak_monitor', context=ctx)
    samples: list[dict[str, float]] = []

    def on_diag(msg: DiagnosticArray) -> None:
        values = {}
        for status in msg.status:
            values.update({kv.key: kv.value for kv in status.values})
        if 'identifications' not in values:
            return
        samples.append({'t': time.monotonic(), 'rss_mb': rss_mb(est.pid),
                        'pairs': float(values.get('pairs_processed', 0)),
                        'identifications': float(values['identifications']),
                        'certified': float(values.get('certified', 0)),
                        'rejected': float(values.get('rejected_total', 0)),
                        'missing_steps': float(values.get('missing_steps', 0))})

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    end = time.monotonic() + timeout
    try:
        while time.monotonic() < end and est.poll() is None:
            executor.spin_once(timeout_sec=0.1)
            if samples and samples[-1]['pairs'] >= pairs:
                break
    finally:
        for proc in (demo, est):
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        rc = [proc.wait(20) for proc in (demo, est)]
        errs = [proc.stderr.read().decode(errors='replace') if proc.stderr else ''
                for proc in (demo, est)]
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    first = next((s for s in samples if s['pairs'] >= 1000), samples[0] if samples else None)
    last = samples[-1] if samples else None
    # identifications in each tenth of the run (they must keep coming)
    tenths: list[float] = []
    if first and last and last['pairs'] > first['pairs']:
        edges = np.linspace(first['pairs'], last['pairs'], 11)
        at = np.interp(edges, [s['pairs'] for s in samples],
                       [s['identifications'] for s in samples])
        tenths = [float(v) for v in np.diff(at)]
    return {'pairs': last['pairs'] if last else 0, 'rss_start_mb': first['rss_mb'] if first
            else None, 'rss_end_mb': last['rss_mb'] if last else None,
            'rss_max_mb': max((s['rss_mb'] for s in samples), default=None),
            'identifications': last['identifications'] if last else 0,
            'certified': last['certified'] if last else 0,
            'rejected': last['rejected'] if last else 0,
            'ids_per_tenth': tenths, 'seconds': (last['t'] - samples[0]['t']) if last else 0,
            'exit_codes': rc, 'tracebacks': sum('Traceback' in e for e in errs)}


def print_node(res: dict[str, object]) -> None:
    print(f"node: {res['pairs']:.0f} pairs in {res['seconds']:.0f} s; node RSS after 10^3 "
          f"pairs {res['rss_start_mb']:.1f} MiB, at the end {res['rss_end_mb']:.1f} MiB "
          f"(max {res['rss_max_mb']:.1f}); identifications {res['identifications']:.0f} "
          f"(certified {res['certified']:.0f}); rejected {res['rejected']:.0f}; exit codes "
          f"{res['exit_codes']}, tracebacks {res['tracebacks']}")
    print('identifications per tenth of the run: '
          + ' '.join(f'{v:.0f}' for v in res['ids_per_tenth']))  # type: ignore[attr-defined]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--core-updates', type=int, default=1_000_000)
    parser.add_argument('--node-pairs', type=int, default=100_000)
    parser.add_argument('--rate', type=float, default=1000.0, help='demo pairs per second')
    parser.add_argument('--timeout', type=float, default=900.0, help='node part, seconds')
    parser.add_argument('--json', metavar='OUT')
    args = parser.parse_args()
    out: dict[str, object] = {}
    if args.core_updates:
        out['core'] = soak_core(args.core_updates)
        print_core(out['core'])  # type: ignore[arg-type]
    if args.node_pairs:
        out['node'] = soak_node(args.node_pairs, args.rate, args.timeout)
        print_node(out['node'])  # type: ignore[arg-type]
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as fh:
            json.dump(out, fh, indent=2)


if __name__ == '__main__':
    main()
