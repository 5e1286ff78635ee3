"""``python -m sioc_ros.cli``: the ``sioc`` command."""

import os
import signal
import sys


def _interrupted_at_start(signum: int, frame: object) -> None:
    """SIGINT/SIGTERM while Python still imports the command: nothing to clean up yet."""
    del frame
    sys.stderr.write(f'sioc: interrupted ({signal.Signals(signum).name})\n')
    os._exit(128 + signum)


for _sig in (signal.SIGINT, signal.SIGTERM):
    signal.signal(_sig, _interrupted_at_start)

from sioc_ros.cli.main import console  # noqa: E402 - after the handlers: imports take a while

sys.exit(console())
