"""``python -m sioc_ros.cli``: the ``sioc`` command."""

import sys

from sioc_ros.cli.main import main

sys.exit(main())
