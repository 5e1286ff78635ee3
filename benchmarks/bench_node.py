"""Estimator node throughput and latency over real DDS (three processes, loopback only).

A publisher process pushes stamped JointState pairs (sim 1 closed-loop LQR data) to
the ``sioc_estimator`` process; this process listens to ``~/intersection_dim`` (one
message per processed pair). Reported:

- latency pair-in → estimate-out: from the publish of a pair's second message (in
  the publisher) to the arrival of its ``intersection_dim`` here, both on the
  system-wide CLOCK_MONOTONIC; p50 / p99 / max at ``--latency-rate``;
- throughput: for each rate of ``--rates``, pairs sent vs dims received, the node's
  own drop counters and its CPU time per pair; "sustained" is the highest rate with no
  drop and no queue building up (median latency <= 5 ms).

Targets (issue 3): p50 <= 1 ms, p99 <= 5 ms, >= 2000 pairs/s without drops.

Run (network rule: loopback only, private domain, own namespace)::

    . scripts/rosenv.sh
    in_netns .venv/bin/python benchmarks/bench_node.py --json out/bench_node.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sioc_ros.cli.rosenv import ros_env  # noqa: E402

CONFIG = ROOT / 'config' / 'sim1.yaml'


# ------------------------------------------------------------------ publisher role
def publisher(rate: float, count: int, out: str, wait: float) -> int:
    """Publish ``count`` pairs at ``rate``; write the send times (monotonic ns) to ``out``."""
    import rclpy
    from builtin_interfaces.msg import Time
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from sioc_core.problem import load_problem
    from sioc_core.simulate import dlqr_gain, simulate_lqr
    from sioc_ros.nodes.common import data_qos

    problem = load_problem(CONFIG)
    demo = problem.demo()
    model = problem.linear
    gain = dlqr_gain(model, demo.q_true)
    # episodes of 40 steps from varied x0 (no stamp holes: the bench needs 1 dim per pair)
    rng = np.random.default_rng(0)
    chunks = [simulate_lqr(model, gain, rng.normal(size=3), 40) for _ in range(8)]
    xs = np.vstack([c[0] for c in chunks])
    us = np.vstack([c[1] for c in chunks])
    rclpy.init()
    node = Node('bench_publisher')
    state_pub = node.create_publisher(JointState, 'state', data_qos(1000))
    control_pub = node.create_publisher(JointState, 'control', data_qos(1000))
    deadline = time.monotonic() + wait
    while (state_pub.get_subscription_count() < 1 or control_pub.get_subscription_count() < 1):
        if time.monotonic() > deadline:
            print('publisher: no subscriber', file=sys.stderr)
            return 1
        time.sleep(0.01)
    time.sleep(0.3)
    period = 1.0 / rate
    period_ns = round(1e9 * period)
    sent = np.zeros(count, dtype=np.int64)
    state, control = JointState(), JointState()
    state.name = ['x1', 'x2', 'x3']
    control.name = ['u1', 'u2']
    t_wall = time.time_ns()
    start = time.monotonic()
    for k in range(count):
        target = start + k * period
        while True:
            now = time.monotonic()
            if now >= target:
                break
            if target - now > 2e-4:
                time.sleep(target - now - 1e-4)
        stamp = t_wall + k * period_ns
        t = Time(sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000)
        i = k % xs.shape[0]
        state.header.stamp = t
        state.position = xs[i].tolist()
        control.header.stamp = t
        control.effort = us[i].tolist()
        state_pub.publish(state)
        control_pub.publish(control)
        sent[k] = time.monotonic_ns()
    achieved = count / max(time.monotonic() - start, 1e-9)
    np.save(out, sent)
    Path(out + '.rate').write_text(f'{achieved}')
    time.sleep(0.5)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


# ------------------------------------------------------------------ listener / driver
def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (Linux /proc)."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def run_rate(listener, env: dict, rate: float, duration: float, tmp: str, est_pid: int) -> dict:
    """One run at ``rate``: start the publisher, collect dims, match by order."""
    count = max(int(rate * duration), 50)
    cpu0 = cpu_seconds(est_pid)
    out = os.path.join(tmp, f'sent_{int(rate)}.npy')
    listener.clear()
    before = listener.diag_counts()
    pub = subprocess.Popen([sys.executable, __file__, '--role', 'publisher', '--rate', str(rate),
                            '--count', str(count), '--out', out], env=env)
    listener.spin_until(lambda: pub.poll() is not None, timeout=duration * 4 + 30)
    listener.spin_for(1.0 + duration * 0.2)  # let the tail arrive
    listener.spin_until(lambda: listener.diag_counts() != before, timeout=2.5)
    try:
        rc = pub.wait(timeout=10)
    except subprocess.TimeoutExpired:
        pub.kill()
        rc = pub.wait()
    if rc != 0:
        msg = f'publisher failed with {rc}'
        raise RuntimeError(msg)
    cpu = cpu_seconds(est_pid) - cpu0
    sent = np.load(out)
    achieved = float(Path(out + '.rate').read_text())
    recv = np.array(listener.times, dtype=np.int64)
    after = listener.diag_counts()
    node_drops = {k: after.get(k, 0) - before.get(k, 0) for k in after
                  if k.startswith('rejected.') and after.get(k, 0) != before.get(k, 0)}
    row = {'rate': rate, 'achieved_rate': achieved, 'sent': int(sent.size),
           'received': int(recv.size), 'dropped': int(sent.size - recv.size),
           'node_drops': node_drops,
           'pairs_processed': after.get('pairs_processed', 0) - before.get('pairs_processed', 0),
           'node_cpu_us_per_pair': 1e6 * cpu / max(int(recv.size), 1)}
    if recv.size == sent.size:
        lat = (recv - sent) * 1e-6  # ms
        row.update(p50_ms=float(np.median(lat)), p99_ms=float(np.percentile(lat, 99)),
                   max_ms=float(lat.max()))
    return row


class Listener:
    """Dims arrival times and the estimator's diagnostics counters."""

    def __init__(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.node import Node
        from std_msgs.msg import UInt32

        from sioc_ros.nodes.common import data_qos

        rclpy.init()
        self.rclpy = rclpy
        self.node = Node('bench_listener')
        self.times: list[int] = []
        self.diag: dict[str, int] = {}
        self.node.create_subscription(UInt32, 'sioc_estimator/intersection_dim', self._dim,
                                      data_qos(100000))
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._diag, 10)

    def _dim(self, msg) -> None:
        del msg
        self.times.append(time.monotonic_ns())

    def _diag(self, msg) -> None:
        for status in msg.status:
            for kv in status.values:
                if kv.value.isdigit():
                    self.diag[kv.key] = int(kv.value)

    def diag_counts(self) -> dict[str, int]:
        return dict(self.diag)

    def clear(self) -> None:
        self.times = []

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.rclpy.spin_once(self.node, timeout_sec=0.01)

    def spin_until(self, done, timeout: float) -> None:
        end = time.monotonic() + timeout
        while not done() and time.monotonic() < end:
            self.rclpy.spin_once(self.node, timeout_sec=0.01)

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.try_shutdown()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--role', default='driver', choices=('driver', 'publisher'))
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--count', type=int, default=1000)
    parser.add_argument('--out', default='')
    parser.add_argument('--rates', default='500,1000,2000,3000,4000',
                        help='comma-separated pair rates of the throughput sweep')
    parser.add_argument('--latency-rate', type=float, default=500.0)
    parser.add_argument('--duration', type=float, default=3.0, help='seconds per rate')
    parser.add_argument('--domain-id', type=int, default=135)
    parser.add_argument('--json', help='write the results here')
    args = parser.parse_args()
    if args.role == 'publisher':
        return publisher(args.rate, args.count, args.out, wait=20.0)

    tmp = tempfile.mkdtemp(prefix='sioc-bench-node-')
    env = ros_env(args.domain_id, os.path.join(tmp, 'log'))
    os.environ.update(env)
    est = subprocess.Popen([sys.executable, '-m', 'sioc_ros.nodes.estimator', '--ros-args',
                            '--params-file', str(CONFIG), '-p', 'input.qos_depth:=1000',
                            '-p', 'diagnostics.period:=0.5', '--log-level', 'warn'], env=env)
    listener = Listener()
    rows = []
    try:
        listener.spin_until(lambda: listener.node.count_publishers(
            '/sioc_estimator/intersection_dim') > 0, timeout=20)
        listener.spin_for(0.5)
        lat = run_rate(listener, env, args.latency_rate, args.duration, tmp, est.pid)
        lat['kind'] = 'latency'
        rows.append(lat)
        for rate in [float(r) for r in args.rates.split(',') if r]:
            row = run_rate(listener, env, rate, args.duration, tmp, est.pid)
            row['kind'] = 'throughput'
            rows.append(row)
    finally:
        listener.close()
        est.send_signal(2)
        try:
            est_rc = est.wait(timeout=10)
        except subprocess.TimeoutExpired:
            est.kill()
            est.wait()
            est_rc = 'killed (no exit 10 s after SIGINT)'
    print(f"{'kind':>10} {'rate':>7} {'achieved':>9} {'sent':>6} {'recv':>6} {'drop':>5} "
          f"{'p50 ms':>7} {'p99 ms':>7} {'max ms':>7} {'cpu us':>7}  node drops")
    for r in rows:
        def f(key, r=r):
            return f'{r[key]:7.3f}' if key in r else f"{'-':>7}"
        print(f"{r['kind']:>10} {r['rate']:7.0f} {r['achieved_rate']:9.0f} {r['sent']:6d} "
              f"{r['received']:6d} {r['dropped']:5d} {f('p50_ms')} {f('p99_ms')} {f('max_ms')}"
              f" {r['node_cpu_us_per_pair']:7.0f}"
              f"  {r['node_drops'] or ''}")
    # sustained: nothing dropped and no queue building up (median latency <= 5 ms)
    sustained = max([r['achieved_rate'] for r in rows
                     if r['kind'] == 'throughput' and r['dropped'] == 0
                     and not r['node_drops'] and r.get('p50_ms', 1e9) <= 5.0], default=0.0)
    cpu = float(np.median([r['node_cpu_us_per_pair'] for r in rows if r['dropped'] == 0]
                          or [float('nan')]))
    lat = rows[0]
    verdict = {'p50_ms': lat.get('p50_ms'), 'p99_ms': lat.get('p99_ms'),
               'sustained_pairs_per_s': sustained,
               'node_cpu_us_per_pair_median': cpu,
               'load_average': os.getloadavg(),
               'targets': {'p50_ms': 1.0, 'p99_ms': 5.0, 'pairs_per_s': 2000.0},
               'estimator_exit_code': est_rc}
    print(f"latency at {lat['rate']:.0f} pairs/s: p50 {lat.get('p50_ms', float('nan')):.3f} ms, "
          f"p99 {lat.get('p99_ms', float('nan')):.3f} ms; highest rate without drops: "
          f"{sustained:.0f} pairs/s (no drop, p50 <= 5 ms); node CPU {cpu:.0f} us/pair "
          f"(one free core: ~{1e6 / cpu:.0f} pairs/s); estimator exit {est_rc}; "
          f"load average {os.getloadavg()[0]:.2f}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({'rows': rows, 'summary': verdict}, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
