"""The robot planner over DDS: achieved rate, inter-arrival times, FDDP time per episode.

Usage (inside the network rule: loopback discovery, a private namespace)::

    . scripts/rosenv.sh
    in_netns .venv/bin/python benchmarks/robot_planner.py [--config config/ur5.yaml]
        [--pairs 1000] [--domain-id 209] [--json OUT]

Starts ``robot_planner`` (a child process) on the problem file with
``demo.max_steps = --pairs``, receives ``joint_states`` in this process with a plain
rclpy subscription, and prints: messages received, the target and achieved message rate
(messages over the span from the first to the last), the inter-arrival median, p99 and
max within episodes (holes excluded), and the planner's own summary (sample times per
second of its timer, FDDP planning time per episode in the worker process).
"""

from __future__ import annotations

import os

for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')

import argparse  # noqa: E402
import json  # noqa: E402
import re  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from sioc_ros.cli.rosenv import ros_env  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--config', type=Path, default=ROOT / 'config' / 'ur5.yaml')
    parser.add_argument('--pairs', type=int, default=1000)
    parser.add_argument('--domain-id', type=int, default=209)
    parser.add_argument('--json', metavar='OUT')
    args = parser.parse_args()

    env = ros_env(args.domain_id, tempfile.mkdtemp(prefix='sioc-bench-planner-'))
    os.environ.update({k: v for k, v in env.items() if k.startswith('ROS_')})
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node('planner_bench')
    arrivals: list[tuple[float, int]] = []

    def on_msg(msg: JointState) -> None:
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        arrivals.append((time.perf_counter(), stamp))

    node.create_subscription(JointState, '/joint_states', on_msg,
                             QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE))
    proc = subprocess.Popen(
        [sys.executable, '-m', 'sioc_ros.nodes.robot_planner', '--ros-args', '--params-file',
         str(args.config), '-p', f'demo.max_steps:={args.pairs}',
         '-p', 'demo.wait_for_subscribers:=1'], env=env, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True)
    try:
        end = time.monotonic() + 60.0 + args.pairs * 0.05
        while proc.poll() is None and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        settle = time.monotonic() + 2.0
        while len(arrivals) < args.pairs and time.monotonic() < settle:
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        if proc.poll() is None:
            proc.terminate()
        log = proc.communicate(timeout=30)[0]
        node.destroy_node()
        rclpy.try_shutdown()

    t = np.array([a for a, _ in arrivals])
    stamps = np.array([s for _, s in arrivals])
    period = int(np.median(np.diff(stamps)))
    inside = np.diff(stamps) == period  # consecutive samples of one episode
    gaps = np.diff(t)[inside] * 1e3
    summary = next((line for line in log.splitlines() if 'published' in line), '')
    timer = re.search(r'([\d.]+) sample times/s \(target ([\d.]+), largest catch-up (\d+)\)',
                      summary)
    plan = re.search(r'median (\d+) ms, max (\d+) ms', summary)
    result = {
        'received': len(arrivals), 'pairs': args.pairs,
        'target_hz': float(timer.group(2)) if timer else float('nan'),
        'timer_sample_times_per_s': float(timer.group(1)) if timer else float('nan'),
        'largest_catch_up': int(timer.group(3)) if timer else -1,
        'received_per_s': (len(t) - 1) / float(t[-1] - t[0]),
        'interarrival_median_ms': float(np.median(gaps)),
        'interarrival_p99_ms': float(np.percentile(gaps, 99)),
        'interarrival_max_ms': float(gaps.max()),
        'episodes': int((~inside).sum()) + 1,
        'fddp_median_ms': float(plan.group(1)) if plan else float('nan'),
        'fddp_max_ms': float(plan.group(2)) if plan else float('nan'),
        'exit_code': proc.returncode,
    }
    print(f"config {args.config.name}: {result['received']} of {args.pairs} messages, "
          f"{result['episodes']} episodes, planner exit code {result['exit_code']}")
    print(f"{'target Hz':>10} {'timer/s':>8} {'recv/s':>7} {'gap p50':>8} {'gap p99':>8} "
          f"{'gap max':>8} {'FDDP p50':>9} {'FDDP max':>9}")
    print(f"{result['target_hz']:>10.1f} {result['timer_sample_times_per_s']:>8.1f} "
          f"{result['received_per_s']:>7.1f} {result['interarrival_median_ms']:>6.2f}ms "
          f"{result['interarrival_p99_ms']:>6.2f}ms {result['interarrival_max_ms']:>6.2f}ms "
          f"{result['fddp_median_ms']:>7.0f}ms {result['fddp_max_ms']:>7.0f}ms")
    print(f'planner: {summary.split("]: ", 1)[-1]}')
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as fh:
            json.dump(result, fh, indent=2)


if __name__ == '__main__':
    main()
