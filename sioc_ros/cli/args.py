"""Argument types shared by the ``sioc`` sub-commands."""

from __future__ import annotations

import argparse
import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from typing import TypeAlias

    #: What ``parser.add_subparsers()`` returns, for the ``add_*_parser`` functions.
    Subparsers: TypeAlias = argparse._SubParsersAction[argparse.ArgumentParser]

__all__ = ['add_allow_code', 'floats', 'positive']


def positive(text: str) -> float:
    """A positive, finite number."""
    try:
        value = float(text)
    except ValueError:
        msg = f'expected a number, got {text!r}'
        raise argparse.ArgumentTypeError(msg) from None
    if not (value > 0.0 and math.isfinite(value)):
        msg = f'must be positive and finite, got {text}'
        raise argparse.ArgumentTypeError(msg)
    return value


def floats(text: str) -> NDArray[np.float64]:
    """Comma-separated numbers, e.g. ``1,0.5,-2``."""
    try:
        return np.array([float(v) for v in text.split(',')], dtype=float)
    except ValueError:
        msg = f'expected comma-separated numbers, got {text!r}'
        raise argparse.ArgumentTypeError(msg) from None


def add_allow_code(parser: argparse.ArgumentParser) -> None:
    """``--allow-code``: the opt-in that lets a problem file's ``system.model`` run code."""
    parser.add_argument('--allow-code', action='store_true',
                        help="let system.model 'package.module:factory' import and run that "
                             'Python code (refused without it; built-in models and '
                             'system.urdf need no opt-in)')
