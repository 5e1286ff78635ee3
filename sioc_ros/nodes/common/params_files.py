"""The ``--params-file`` files of a node's command line: which, too big, and what is wrong.

rcl parses these files itself, before any sioc code sees a parameter; these read them
again as the ``sioc`` CLI does, to refuse what rcl has no limit for and to name the key
rcl's own messages do not. No rclpy import.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from sioc_core.errors import ConfigError
from sioc_ros.pipeline.params import KEYS

if TYPE_CHECKING:
    from collections.abc import Sequence

__all__ = ['check_params_files', 'explain_params_files', 'params_files']


def params_files(argv: Sequence[str]) -> list[str]:
    """The files given by ``--params-file FILE`` in ``argv``, in their order."""
    return [argv[i + 1] for i, arg in enumerate(argv[:-1]) if arg == '--params-file']


def explain_params_files(argv: Sequence[str], name: str) -> str | None:
    """Why the ``--params-file`` files of ``argv`` are bad, naming the key; ``None`` if fine.

    rcl's own parser refuses some files (mixed-type lists, YAML syntax) and rclpy some
    values (an empty list has no parameter type) without naming the key; this reads the
    files as the ``sioc`` CLI does (:func:`sioc_core.schema.load_params` for the node
    ``name``, then :func:`sioc_core.schema.validate`) to say which key is wrong.
    """
    from sioc_core.schema import load_params, validate  # noqa: PLC0415

    for path in params_files(argv):
        try:
            validate(load_params(path, name), KEYS)
        except ConfigError as exc:
            return f'{exc} (in {path})'
    return None


def check_params_files(argv: Sequence[str]) -> str | None:
    """Why a ``--params-file`` of ``argv`` is beyond the problem-file limits, or ``None``.

    :func:`sioc_core.schema.read_yaml` bounds the file size, the nesting depth and the
    aliases (an alias bomb, 500 nested lists); the message names the file.
    """
    from sioc_core.limits import read_yaml  # noqa: PLC0415

    for path in params_files(argv):
        try:
            read_yaml(path)
        except ConfigError as exc:
            return str(exc)
    return None
