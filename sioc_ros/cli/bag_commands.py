"""``sioc bag info | record | play | reindex``: the argument parser."""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from sioc_ros.cli.args import positive
from sioc_ros.nodes.bag_control import PlayStart, topic_selector
from sioc_ros.nodes.bag_tools import WAIT_TIMEOUT, play, record
from sioc_ros.pipeline.bag import BagError, bag_info

if TYPE_CHECKING:
    from sioc_ros.cli.args import Subparsers

__all__ = ['add_bag_parser']


def _run_info(args: argparse.Namespace) -> int:
    sys.stdout.write(bag_info(args.bag, args.topic_name))
    return 0


def _run_record(args: argparse.Namespace) -> int:
    if args.out is not None and args.output is not None:
        msg = 'give the bag name once: OUT or -o/--output'
        raise BagError(msg)
    out = args.output or args.out or time.strftime('rosbag2_%Y_%m_%d-%H_%M_%S')
    if not (args.topics or args.all or args.regex):
        msg = 'nothing to record: give --topics, -a/--all or -e/--regex'
        raise BagError(msg)
    try:
        select = topic_selector(args.all, args.regex, args.exclude_regex)
    except re.error as exc:
        msg = f'bad regular expression: {exc}'
        raise BagError(msg) from None
    ros_args = list(args.ros_args)
    if args.use_sim_time:
        ros_args += ['-p', 'use_sim_time:=true']
    return record(out, args.topics or [], args.duration, args.storage, ros_args,
                  select=select)


def _run_reindex(args: argparse.Namespace) -> int:
    from sioc_ros.pipeline.recording import recover  # noqa: PLC0415

    try:
        done = recover(args.bag)
    except OSError as exc:
        msg = f'{args.bag}: cannot repair the bag ({exc.strerror or exc})'
        raise BagError(msg) from None
    print(f'sioc bag reindex: {done}', file=sys.stderr)
    return 0


def _run_play(args: argparse.Namespace) -> int:
    if not Path(args.bag).exists():
        msg = f'{args.bag}: no such bag (file or rosbag2 directory)'
        raise BagError(msg)
    ros_args = [*(a for rule in args.remap for a in ('-r', rule)), *args.ros_args]
    return play(args.bag, args.rate, args.clock, args.loop, args.topics, args.delay,
                args.wait_for_subscribers, ros_args,
                start=PlayStart(args.start_paused, args.start_offset))


def _remap(text: str) -> str:
    if ':=' not in text:
        msg = f'expected FROM:=TO, got {text!r}'
        raise argparse.ArgumentTypeError(msg)
    return text


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        msg = f'expected a number of seconds, got {text!r}'
        raise argparse.ArgumentTypeError(msg) from None
    if not 0.0 <= value < float('inf'):
        msg = f'must be >= 0, got {text}'
        raise argparse.ArgumentTypeError(msg)
    return value


def add_bag_parser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """Add ``sioc bag info``, ``sioc bag record`` and ``sioc bag play`` to the ``sioc`` parser."""
    bag = subparsers.add_parser('bag', help='inspect, record and play rosbag2 bags',
                                description='Inspect rosbag2 bags, record and play them over '
                                            'ROS 2 topics (as ros2 bag info/record/play).')
    sub = bag.add_subparsers(dest='bag_command', required=True)

    p = sub.add_parser('info', help='what a bag holds, as ros2 bag info prints it',
                       description='Files, size, storage, duration, start and end, and per '
                                   "topic its type, count and offered QoS (ros2 bag info's "
                                   'layout, then the QoS).')
    p.add_argument('bag', help='bag (.mcap / .db3 file or rosbag2 directory)')
    p.add_argument('-t', '--topic-name', action='store_true',
                   help='only the topic names, one a line')
    p.set_defaults(run=_run_info)

    p = sub.add_parser('record', help='record topics (serialized) into a bag',
                       description='Record topics into OUT: a .mcap/.db3 file or a '
                                   'rosbag2 directory. Stops on Ctrl-C or after --duration.')
    p.add_argument('out', nargs='?',
                   help='bag to write (.mcap / .db3 file, or a directory name)')
    p.add_argument('-o', '--output', metavar='NAME',
                   help='bag to write, as ros2 bag record -o (default rosbag2_<date-time>)')
    p.add_argument('--topics', nargs='+', metavar='T',
                   help='topics to record (relative names are resolved from the root)')
    p.add_argument('-a', '--all', action='store_true',
                   help='record every topic that has a publisher (hidden ones left out)')
    p.add_argument('-e', '--regex', metavar='RE',
                   help='record the topics whose name matches RE (re.search)')
    p.add_argument('--exclude-regex', metavar='RE',
                   help='leave out the topics matching RE (with --all / --regex)')
    p.add_argument('--use-sim-time', action='store_true',
                   help='receive stamps from /clock; wait for it before recording')
    p.add_argument('--duration', type=positive, metavar='S', help='stop after S seconds')
    p.add_argument('-s', '--storage', choices=('mcap', 'sqlite3'),
                   help='storage of a directory bag (default mcap; a suffix decides for files)')
    p.add_argument('--ros-args', nargs=argparse.REMAINDER, dest='ros_args', default=[],
                   help='ROS arguments (remaps, -p use_sim_time:=true); must come last')
    p.set_defaults(run=_run_record)

    p = sub.add_parser('play', help='publish a bag with its original timing',
                       description='Publish the messages of BAG with their original timing. '
                                   'Services of the node sioc_bag_player (std_srvs/Trigger): '
                                   '~/pause, ~/resume, ~/toggle_paused, ~/play_next.')
    p.add_argument('bag', help='bag to play (.mcap / .db3 file or rosbag2 directory)')
    p.add_argument('-r', '--rate', type=positive, default=1.0, metavar='R',
                   help='speed factor (default 1)')
    p.add_argument('--clock', type=positive, nargs='?', const=40.0, metavar='HZ',
                   help='publish /clock with the bag time (default 40 Hz when given)')
    p.add_argument('-l', '--loop', action='store_true',
                   help='play again from the start at the end')
    p.add_argument('--topics', nargs='+', metavar='T', help='play only these topics')
    p.add_argument('-d', '--delay', type=float, default=0.0, metavar='S',
                   help='sleep S seconds before playing (and before each loop)')
    p.add_argument('-p', '--start-paused', action='store_true',
                   help='start paused: ~/resume or ~/play_next (std_srvs/Trigger) go on')
    p.add_argument('--start-offset', type=_seconds, default=0.0, metavar='S',
                   help='start S seconds into the bag (every pass)')
    p.add_argument('--remap', nargs='+', type=_remap, default=[], metavar='FROM:=TO',
                   help='remap topics, e.g. /state:=/robot/state (as -r in --ros-args)')
    p.add_argument('--wait-for-subscribers', type=int, default=0, metavar='N',
                   help='first wait until each topic is matched with N subscriptions '
                        f'(at most {WAIT_TIMEOUT:g} s; DDS matching can take seconds)')
    p.add_argument('--ros-args', nargs=argparse.REMAINDER, dest='ros_args', default=[],
                   help='ROS arguments (remaps, ...); must come last')
    p.set_defaults(run=_run_play)

    p = sub.add_parser('reindex', help='make a bag readable after its recorder was killed',
                       description='Repair a bag whose recorder was killed (kill -9, power '
                                   'loss) or stopped by a full disk: an MCAP gets a footer '
                                   'after its last complete record, a db3 its WAL folded in, '
                                   'a directory bag its metadata.yaml. A complete bag is '
                                   'left unchanged.')
    p.add_argument('bag', help='bag to repair (.mcap / .db3 file or rosbag2 directory)')
    p.set_defaults(run=_run_reindex)
    return bag
