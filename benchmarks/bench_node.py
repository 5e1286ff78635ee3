"""Estimator node CPU, throughput and latency over real DDS, against a no-op relay.

Three processes on loopback: a publisher pushes stamped JointState pairs (sim 1
closed-loop LQR data) to the target process; this process listens to its
``~/intersection_dim`` (one message per processed pair). Targets, in the same run:

- ``relay``: the middleware floor, a node named ``sioc_estimator`` with the same topics,
  QoS and executor that pairs by stamp with a dict and publishes one
  ``~/intersection_dim`` per pair (no conversion, no estimation);
- ``node``: the ``sioc_estimator`` node on ``config/sim1.yaml``.

Reported per run: pairs sent vs dims received, the target's own drop counters, its CPU
time per pair (all threads, from /proc; ``thread_cpu_us_per_pair`` splits it by thread)
and the latency pair-in → estimate-out (publish of a pair's second message → arrival of
its dim here, both CLOCK_MONOTONIC): p50 / p99 / max. ``--repeats`` alternates relay and
node runs and the summary takes medians. Targets: node CPU <= 1.6 x relay CPU, p99 <= 5 ms
at 1000 pairs/s. BLAS is pinned to one thread in every process.

Run (network rule: loopback only, private domain, own namespace)::

    . scripts/rosenv.sh
    in_netns .venv/bin/python benchmarks/bench_node.py --quick --repeats 2 --json out/q.json
    in_netns .venv/bin/python benchmarks/bench_node.py --json out/bench_node.json  # + sweep

``--json`` holds ``rows`` and ``summary`` with ``node_cpu_us_per_pair``,
``relay_cpu_us_per_pair``, ``cpu_ratio`` and ``p99_ms`` (the node's, at
``--latency-rate``, 1000 pairs/s by default).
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



# ------------------------------------------------------------------ relay role
def relay(depth: int, diag_period: float) -> int:
    """The middleware floor: a node named like the estimator, same topics and executor.

    It subscribes to ``state`` and ``control`` (JointState, the estimator's input QoS),
    pairs them by stamp with a dict and publishes one ``~/intersection_dim`` per pair,
    plus a ``/diagnostics`` message every ``diag_period`` s; no conversion, no
    estimation. It is spun by the estimator's own ``run``, with the executor of the
    node's default ``node.executor`` (``BENCH_EXECUTOR`` overrides it for both).
    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import UInt32

    from sioc_ros.nodes import common

    input_qos = getattr(common, 'input_qos', common.data_qos)

    from sioc_ros.pipeline.params import NODE_KEYS

    class Relay(Node):
        executor_kind = os.environ.get('BENCH_EXECUTOR') or NODE_KEYS['node.executor'].default

        def __init__(self) -> None:
            super().__init__('sioc_estimator')
            self.waiting: dict[int, int] = {}
            self.dim = UInt32()
            self.pairs = 0
            self.pub = self.create_publisher(UInt32, '~/intersection_dim',
                                             common.data_qos(depth))
            self.diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
            self.create_subscription(JointState, 'state', self.half, input_qos(depth))
            self.create_subscription(JointState, 'control', self.half, input_qos(depth))
            self.create_timer(diag_period, self.report)

        def half(self, msg: JointState) -> None:
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            if self.waiting.pop(stamp, None) is None:
                self.waiting[stamp] = 1
                if len(self.waiting) > depth:
                    del self.waiting[next(iter(self.waiting))]
                return
            self.pairs += 1
            self.pub.publish(self.dim)

        def report(self) -> None:
            array = DiagnosticArray()
            array.status = [DiagnosticStatus(name='relay: input', values=[
                KeyValue(key='pairs_processed', value=str(self.pairs))])]
            self.diag.publish(array)

    return common.run(Relay, 'sioc_estimator', sys.argv[:1])


# ------------------------------------------------------------------ listener / driver
def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (Linux /proc)."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def thread_cpu(pid: int) -> dict[str, float]:
    """CPU seconds per thread name of a process (the main thread is the process name)."""
    out: dict[str, float] = {}
    for task in Path(f'/proc/{pid}/task').iterdir():
        try:
            text = (task / 'stat').read_text()
        except OSError:
            continue
        name = text[text.index('(') + 1:text.rindex(')')]
        fields = text.rsplit(')', 1)[1].split()
        key = 'main' if task.name == str(pid) else name
        out[key] = out.get(key, 0.0) + (int(fields[11]) + int(fields[12])) / os.sysconf(
            'SC_CLK_TCK')
    return out


def run_rate(listener, env: dict, rate: float, duration: float, tmp: str, est_pid: int) -> dict:
    """One run at ``rate``: start the publisher, collect dims, match by order."""
    count = max(int(rate * duration), 50)
    cpu0 = cpu_seconds(est_pid)
    threads0 = thread_cpu(est_pid)
    out = os.path.join(tmp, f'sent_{int(rate)}.npy')
    listener.clear()
    before = listener.diag_counts()
    pub = subprocess.Popen([sys.executable, __file__, '--role', 'publisher', '--rate', str(rate),
                            '--count', str(count), '--out', out], env=env)
    listener.spin_until(lambda: pub.poll() is not None, timeout=duration * 4 + 30)
    # the tail: until every dim arrived (or 1 s + 20 %); CPU is read then, before idling
    listener.spin_until(lambda: len(listener.times) >= count, timeout=1.0 + duration * 0.2)
    cpu = cpu_seconds(est_pid) - cpu0
    threads = {k: v - threads0.get(k, 0.0) for k, v in thread_cpu(est_pid).items()}
    listener.spin_until(lambda: listener.diag_counts() != before, timeout=2.5)
    try:
        rc = pub.wait(timeout=10)
    except subprocess.TimeoutExpired:
        pub.kill()
        rc = pub.wait()
    if rc != 0:
        msg = f'publisher failed with {rc}'
        raise RuntimeError(msg)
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
           'cpu_us_per_pair': 1e6 * cpu / max(int(recv.size), 1),
           'thread_cpu_us_per_pair': {k: round(1e6 * v / max(int(recv.size), 1), 1)
                                      for k, v in sorted(threads.items()) if v > 0}}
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

    def spin_until(self, done, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while not done() and time.monotonic() < end:
            self.rclpy.spin_once(self.node, timeout_sec=0.01)
        return bool(done())

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.try_shutdown()


def start_target(target: str, env: dict, listener: Listener, depth: int) -> subprocess.Popen:
    """Start the estimator node or the relay; return once its output is discovered."""
    if target == 'node':
        cmd = [sys.executable, '-m', 'sioc_ros.nodes.estimator', '--ros-args',
               '--params-file', str(CONFIG), '-p', f'input.qos_depth:={depth}',
               '-p', f'diagnostics.period:={DIAG_PERIOD}', '--log-level', 'warn']
        if os.environ.get('BENCH_EXECUTOR'):  # the same executor as the relay's
            cmd[-2:-2] = ['-p', f"node.executor:={os.environ['BENCH_EXECUTOR']}"]
    else:
        cmd = [sys.executable, __file__, '--role', 'relay', '--count', str(depth)]
    listener.diag = {}  # the previous target's last counters are not this one's baseline
    proc = subprocess.Popen(cmd, env=env)
    ok = listener.spin_until(lambda: listener.node.count_publishers(
        '/sioc_estimator/intersection_dim') > 0, timeout=20)
    if not ok:
        proc.kill()
        msg = f'{target}: no /sioc_estimator/intersection_dim publisher after 20 s'
        raise RuntimeError(msg)
    listener.spin_for(0.5)
    return proc


def stop_target(proc: subprocess.Popen, listener: Listener) -> int | str:
    """SIGINT, wait for the exit and for its publisher to disappear from the graph."""
    proc.send_signal(2)
    try:
        rc: int | str = proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        rc = 'killed (no exit 10 s after SIGINT)'
    listener.spin_until(lambda: listener.node.count_publishers(
        '/sioc_estimator/intersection_dim') == 0, timeout=10)
    return rc


#: Seconds between the node's (and the relay's) /diagnostics messages in the bench.
DIAG_PERIOD = 0.5


def print_rows(rows: list[dict]) -> None:
    print(f"{'target':>6} {'kind':>10} {'rate':>7} {'achieved':>9} {'sent':>6} {'recv':>6} "
          f"{'drop':>5} {'p50 ms':>7} {'p99 ms':>7} {'max ms':>7} {'cpu us':>7}  node drops")
    for r in rows:
        def f(key, r=r):
            return f'{r[key]:7.3f}' if key in r else f"{'-':>7}"
        print(f"{r['target']:>6} {r['kind']:>10} {r['rate']:7.0f} {r['achieved_rate']:9.0f} "
              f"{r['sent']:6d} {r['received']:6d} {r['dropped']:5d} {f('p50_ms')} "
              f"{f('p99_ms')} {f('max_ms')} {r['cpu_us_per_pair']:7.0f}"
              f"  {r['node_drops'] or ''}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--role', default='driver', choices=('driver', 'publisher', 'relay'))
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--count', type=int, default=1000)
    parser.add_argument('--out', default='')
    parser.add_argument('--rates', default='500,1000,2000,3000,4000',
                        help='comma-separated pair rates of the throughput sweep')
    parser.add_argument('--latency-rate', type=float, default=1000.0)
    parser.add_argument('--duration', type=float, default=3.0, help='seconds per rate')
    parser.add_argument('--repeats', type=int, default=1,
                        help='alternate relay and node runs this many times (medians)')
    parser.add_argument('--quick', action='store_true',
                        help='only the latency run at --latency-rate, relay then node '
                             '(under 60 s)')
    parser.add_argument('--targets', default='relay,node')
    parser.add_argument('--domain-id', type=int, default=135)
    parser.add_argument('--json', help='write the results here')
    args = parser.parse_args()
    if args.role == 'publisher':
        return publisher(args.rate, args.count, args.out, wait=20.0)
    if args.role == 'relay':
        return relay(args.count, DIAG_PERIOD)

    depth = 1000
    rates = [] if args.quick else [float(r) for r in args.rates.split(',') if r]
    targets = [t for t in args.targets.split(',') if t]
    tmp = tempfile.mkdtemp(prefix='sioc-bench-node-')
    env = ros_env(args.domain_id, os.path.join(tmp, 'log'))
    for var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
        env[var] = '1'  # tiny matrices: BLAS threads only add spinning
    os.environ.update(env)
    listener = Listener()
    rows: list[dict] = []
    exit_codes: dict[str, list] = {t: [] for t in targets}
    try:
        for repeat in range(args.repeats):
            for target in targets:
                proc = start_target(target, env, listener, depth)
                try:
                    for kind, rate in [('latency', args.latency_rate),
                                       *[('throughput', r) for r in rates]]:
                        row = run_rate(listener, env, rate, args.duration, tmp, proc.pid)
                        row.update(kind=kind, target=target, repeat=repeat)
                        rows.append(row)
                finally:
                    exit_codes[target].append(stop_target(proc, listener))
    finally:
        listener.close()
    print_rows(rows)

    def med(target: str, key: str, kind: str = 'latency') -> float:
        vals = [r[key] for r in rows if r['target'] == target and r['kind'] == kind
                and key in r]
        return float(np.median(vals)) if vals else float('nan')

    # sustained: nothing dropped and no queue building up (median latency <= 5 ms)
    sustained = {t: max([r['achieved_rate'] for r in rows if r['target'] == t
                         and r['kind'] == 'throughput' and r['dropped'] == 0
                         and not r['node_drops'] and r.get('p50_ms', 1e9) <= 5.0],
                        default=0.0) for t in targets}
    node_cpu, relay_cpu = med('node', 'cpu_us_per_pair'), med('relay', 'cpu_us_per_pair')
    summary = {'rate': args.latency_rate,
               'node_cpu_us_per_pair': node_cpu, 'relay_cpu_us_per_pair': relay_cpu,
               'cpu_ratio': node_cpu / relay_cpu,
               'p50_ms': med('node', 'p50_ms'), 'p99_ms': med('node', 'p99_ms'),
               'relay_p50_ms': med('relay', 'p50_ms'), 'relay_p99_ms': med('relay', 'p99_ms'),
               'sustained_pairs_per_s': sustained,
               'load_average': os.getloadavg(),
               'targets': {'cpu_ratio': 1.6, 'p99_ms': 5.0},
               'exit_codes': exit_codes}
    print(f"at {args.latency_rate:.0f} pairs/s: node {node_cpu:.0f} us CPU/pair, relay "
          f"{relay_cpu:.0f} us/pair (ratio {summary['cpu_ratio']:.2f}, target <= 1.6); "
          f"node p50 {summary['p50_ms']:.3f} ms, p99 {summary['p99_ms']:.3f} ms "
          f"(relay p99 {summary['relay_p99_ms']:.3f} ms); sustained {sustained}; "
          f"exit codes {exit_codes}; load average {os.getloadavg()[0]:.2f}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({'rows': rows, 'summary': summary}, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
