"""The estimator node under overload: do /diagnostics and ``~/reset`` stay responsive?

A publisher (``bench_node.py --role publisher``) floods ``state``/``control`` with
stamped sim 1 pairs at ``--rate`` (5000 pairs/s by default, beyond what one core can
estimate); this process listens to ``/diagnostics``, calls ``~/reset`` every second and
samples the node's RSS. Per executor (``node.executor``) it reports:

- ``diag_max_gap_s``: the longest pause between two /diagnostics messages during the
  flood (the node publishes one per ``diagnostics.period`` = 1 s);
- ``reset_max_s``: the slowest ``~/reset`` answer (``inf``: one never came);
- ``rss_ratio``: the node's largest RSS during the flood over its RSS before;
- ``sent`` / ``processed`` / ``pairs_lost``: pairs the publisher sent, the node
  estimated, and the node counted lost from the stamps' gaps (its diagnostics).

Targets (issue 19): gap <= 2.5 s, reset <= 2 s, RSS < 2x. Run (network rule)::

    . scripts/rosenv.sh
    in_netns .venv/bin/python benchmarks/overload.py --executors events,single
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sioc_ros.cli.rosenv import ros_env  # noqa: E402

CONFIG = ROOT / 'config' / 'sim1.yaml'


def rss_kb(pid: int) -> int:
    """Resident set size of ``pid`` (kB, /proc)."""
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1])
    return 0


def run(executor: str, rate: float, duration: float, domain: int, tmp: str) -> dict:
    """One flood against the node with ``executor``; the figures of the module docstring."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node
    from std_srvs.srv import Trigger

    env = ros_env(domain, str(Path(tmp) / 'roslog'))
    env['OPENBLAS_NUM_THREADS'] = '1'
    os.environ.update({k: env[k] for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE',
                                           'ROS_LOG_DIR')})
    chosen = [] if executor == 'default' else ['-p', f'node.executor:={executor}']
    node_proc = subprocess.Popen(
        [sys.executable, '-m', 'sioc_ros.nodes.estimator', '--ros-args', '--params-file',
         str(CONFIG), *chosen, '-p', f'input.period:={1.0 / rate}'],
        env=env, cwd=str(ROOT), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    rclpy.init()
    node = Node('overload_driver')
    diags: list[tuple[float, dict[str, str]]] = []

    def on_diag(msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.endswith(': input'):
                diags.append((time.monotonic(), {kv.key: kv.value for kv in status.values}))

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    client = node.create_client(Trigger, '/sioc_estimator/reset')

    def spin_for(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.01)

    try:
        end = time.monotonic() + 30
        while not diags and time.monotonic() < end:
            spin_for(0.1)
        assert client.wait_for_service(timeout_sec=10), 'no ~/reset'
        base_rss = rss_kb(node_proc.pid)
        count = int(rate * duration)
        out = str(Path(tmp) / f'sent_{executor}')
        pub = subprocess.Popen(
            [sys.executable, str(ROOT / 'benchmarks' / 'bench_node.py'), '--role',
             'publisher', '--rate', str(rate), '--count', str(count), '--out', out],
            env=env, cwd=str(ROOT), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        flood_start = None
        resets: list[float] = []
        peak = base_rss
        pending: tuple[float, object] | None = None
        last_call = 0.0
        while pub.poll() is None or (pending is not None
                                     and time.monotonic() - pending[0] < 10):
            rclpy.spin_once(node, timeout_sec=0.01)
            now = time.monotonic()
            if flood_start is None and diags and int(diags[-1][1].get('state_messages', 0)):
                flood_start = now
            if pending is not None and pending[1].done():  # type: ignore[attr-defined]
                resets.append(now - pending[0])
                pending = None
            if pending is None and now - last_call >= 1.0 and pub.poll() is None:
                pending, last_call = (now, client.call_async(Trigger.Request())), now
            peak = max(peak, rss_kb(node_proc.pid))
        flood_end = time.monotonic()
        if pending is not None:
            resets.append(float('inf'))
        spin_for(2.5)  # the counters after the flood
        times = [t for t, _ in diags if flood_start is not None and t >= flood_start - 1.0]
        times.append(min(flood_end, time.monotonic()))
        gaps = [b - a for a, b in itertools.pairwise(times)]
        last = diags[-1][1]
        achieved = float(Path(out + '.rate').read_text()) if Path(out + '.rate').exists() else 0
        return {'executor': executor, 'rate': round(achieved), 'sent': count,
                'processed': int(last.get('pairs_processed', 0)),
                'pairs_lost': int(last.get('pairs_lost', -1)),
                'rejected_total': int(last.get('rejected_total', 0)),
                'diag_max_gap_s': round(max(gaps, default=float('inf')), 2),
                'reset_max_s': round(max(resets, default=float('inf')), 3),
                'resets': len(resets), 'rss_base_mb': round(base_rss / 1024, 1),
                'rss_ratio': round(peak / max(base_rss, 1), 2)}
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        node_proc.terminate()
        try:
            node_proc.wait(15)
        except subprocess.TimeoutExpired:
            node_proc.kill()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--executors', default='events,single,multi',
                        help="node.executor values to compare ('default': the node's own)")
    parser.add_argument('--rate', type=float, default=5000.0, help='pairs per second')
    parser.add_argument('--duration', type=float, default=10.0, help='seconds of flood')
    parser.add_argument('--domain', type=int, default=228)
    parser.add_argument('--json', default='')
    args = parser.parse_args()
    rows = []
    for executor in args.executors.split(','):
        with tempfile.TemporaryDirectory() as tmp:
            rows.append(run(executor, args.rate, args.duration, args.domain, tmp))
        print(json.dumps(rows[-1]), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps({'rows': rows}, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
