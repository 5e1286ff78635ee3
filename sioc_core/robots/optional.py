"""The optional robot stack (Pinocchio, Crocoddyl, example-robot-data), imported on use."""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sioc_core.errors import ModelError

if TYPE_CHECKING:
    from numpy.typing import ArrayLike, NDArray

    Array = NDArray[np.float64]

__all__ = ['EXAMPLE_PREFIX', 'INSTALL_HINT', 'INTEGRATORS', 'as_vector', 'example_urdf',
           'load_urdf', 'optional_module', 'pinocchio', 'resolve_urdf']


#: What to run when Pinocchio (or Crocoddyl) is missing.
INSTALL_HINT = ("install the robots extra: pip install 'sioc_ros[robots]' (Pinocchio, "
                "Crocoddyl, example-robot-data), or run bash scripts/setup.sh")


INTEGRATORS = ('euler',)


#: A URDF named ``example-robot-data:NAME`` is example-robot-data's robot ``NAME``.
EXAMPLE_PREFIX = 'example-robot-data:'


def optional_module(name: str, what: str) -> Any:
    """Import an optional module (``pinocchio``, ``crocoddyl``) or say what to install."""
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        msg = f'{what} needs the Python module {name!r} ({exc}); {INSTALL_HINT}'
        raise ModelError(msg) from None


def pinocchio() -> Any:
    """The ``pinocchio`` module (typed ``Any``: it has no stubs)."""
    return optional_module('pinocchio', 'a URDF model')


def load_urdf(pin: Any, path: Path) -> Any:
    """Pinocchio's model of the URDF at ``path``; refuses joints with ``nq ≠ nv``."""
    if not path.is_file():
        msg = f'URDF file {str(path)!r} not found'
        raise ModelError(msg)
    try:
        model = pin.buildModelFromUrdf(str(path))
    except Exception as exc:  # noqa: BLE001 - Pinocchio raises ValueError, RuntimeError...
        msg = f'URDF file {str(path)!r} cannot be read by Pinocchio: {exc}'
        raise ModelError(msg) from None
    for j in range(1, model.njoints):
        joint = model.joints[j]
        if joint.nq != joint.nv:
            msg = (f'URDF {path.name}: joint {model.names[j]!r} ({joint.shortname()}) has '
                   f'{joint.nq} configuration but {joint.nv} velocity coordinates; only '
                   f'joints with nq = nv (revolute, prismatic) are supported, not '
                   f'continuous, planar or floating ones')
            raise ModelError(msg)
    if model.nv == 0:
        msg = f'URDF {path.name}: the robot has no movable joint'
        raise ModelError(msg)
    return model


def as_vector(value: ArrayLike | None, size: int, name: str, what: str) -> Array:
    """A finite float vector of length ``size`` (zeros for ``None``)."""
    if value is None:
        return np.zeros(size)
    out = np.asarray(value, dtype=float).reshape(-1)
    if out.shape[0] != size:
        msg = f'{name} must have {size} values ({what}), got {out.shape[0]}'
        raise ModelError(msg)
    if not np.all(np.isfinite(out)):
        msg = f'{name} must be finite, got {out.tolist()}'
        raise ModelError(msg)
    return out


def resolve_urdf(urdf: str | Path) -> Path:
    """The file of ``urdf``: ``'example-robot-data:NAME'`` via :func:`example_urdf`, else a path.

    The example name keeps a problem file portable (no absolute path to a venv); a
    plain path is returned unchanged (relative to the working directory; the problem
    file loader makes it relative to the file's directory first).
    """
    text = str(urdf)
    if text.startswith(EXAMPLE_PREFIX):
        return example_urdf(text[len(EXAMPLE_PREFIX):])
    return Path(urdf)


def example_urdf(name: str) -> Path:
    """Path of a URDF shipped by example-robot-data (``'ur5'``, ``'xarm7'``, ...).

    Only the file's path is resolved: no model is built and no mesh is loaded.
    """
    loaders = optional_module('example_robot_data.robots_loader', 'example_urdf')
    robots = loaders.ROBOTS
    if name not in robots:
        msg = f"example-robot-data has no robot {name!r}; known: {', '.join(sorted(robots))}"
        raise ModelError(msg)
    cls = robots[name]
    rel = f'{cls.path}/{cls.urdf_subpath}/{cls.urdf_filename}'
    return Path(loaders.getModelPath(rel)) / rel
