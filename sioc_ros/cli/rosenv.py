"""The network rule for ROS processes this project starts (tests, demo, benchmarks).

Every process gets loopback-only discovery, a private ``ROS_DOMAIN_ID`` and its own
``ROS_LOG_DIR``; nothing multicasts out of the machine's interfaces.
"""

from __future__ import annotations

import os
import tempfile

__all__ = ['ros_env']


def ros_env(domain_id: int | None = None, log_dir: str | None = None,
            base: dict[str, str] | None = None) -> dict[str, str]:
    """Environment for a ROS child process: the network rule on top of ``base``.

    Parameters
    ----------
    domain_id : int, optional
        ``ROS_DOMAIN_ID``; default: the inherited one, else one derived from the pid
        (101-200, away from the default 0).
    log_dir : str, optional
        ``ROS_LOG_DIR``; default: the inherited one, else a new temporary directory.
    base : dict, optional
        Environment to start from (default ``os.environ``).
    """
    env = dict(os.environ if base is None else base)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    else:
        env.setdefault('ROS_DOMAIN_ID', str(101 + os.getpid() % 100))
    if log_dir is not None:
        env['ROS_LOG_DIR'] = log_dir
    else:
        env.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='sioc-roslog-'))
    return env

