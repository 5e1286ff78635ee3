"""pytest configuration: ``helpers_*`` importable, and the network rule for this process.

Tests that run rclpy in the pytest process itself get loopback-only discovery and a log
directory even when pytest is started by hand (``scripts/test.sh`` also sets them, and runs
everything in a private network namespace). Child processes get ``sioc_ros.cli.rosenv.ros_env``.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='sioc-test-roslog-'))
