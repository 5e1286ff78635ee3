"""What both bag commands do around ROS: message classes, start and end, one-line notes."""

from __future__ import annotations

import importlib
import sys
from typing import TYPE_CHECKING, Any

from sioc_ros.pipeline.bag import BagError

if TYPE_CHECKING:
    from rclpy.node import Node

__all__ = ['err', 'finish_ros', 'init_ros', 'message_class']


def message_class(msgtype: str) -> Any:
    """The rclpy message class of ``'pkg/msg/Name'`` (importlib; no rosidl_runtime_py).

    Any: the rosidl-generated message classes carry no annotations.
    """
    parts = msgtype.split('/')
    if len(parts) != 3 or not all(parts):
        msg = f"message type {msgtype!r} is not of the form 'package/msg/Name'"
        raise BagError(msg)
    pkg, sub, name = parts
    try:
        return getattr(importlib.import_module(f'{pkg}.{sub}'), name)
    except (ImportError, AttributeError):
        msg = f'message type {msgtype} is not installed (no Python module {pkg}.{sub}.{name})'
        raise BagError(msg) from None


def init_ros(ros_args: list[str] | None) -> None:
    """``rclpy.init`` with the command's ``--ros-args``, rclpy's signal handlers off."""
    import rclpy  # noqa: PLC0415
    from rclpy.signals import SignalHandlerOptions  # noqa: PLC0415

    args = ['sioc', '--ros-args', *ros_args] if ros_args else ['sioc']
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001 - rcl reports bad --ros-args as RuntimeError etc.
        msg = f'cannot start ROS: {exc}'
        raise BagError(msg) from None


def finish_ros(node: Node | None) -> None:
    """Destroy the command's node (if any) and shut ROS down."""
    from rclpy.utilities import try_shutdown  # noqa: PLC0415

    if node is not None:
        node.destroy_node()
    try_shutdown()


def err(text: str) -> None:
    """A line on stderr, at once (the commands' notes and summaries)."""
    print(text, file=sys.stderr, flush=True)
