"""The live estimator's input settings: the ``input.*`` and ``diagnostics.*`` keys.

:class:`InputSettings` reads them from a parameter mapping (:data:`NODE_KEYS`, the joint
lists of a URDF model as defaults); :func:`check_fits` says whether they fit a model's
dimensions, naming the key that does not.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from sioc_core.errors import ConfigError
from sioc_core.robots import URDFModel
from sioc_core.schema import validate
from sioc_ros.pipeline.params import NODE_KEYS

if TYPE_CHECKING:
    from collections.abc import Mapping

    from sioc_core.models import Model

__all__ = ['InputSettings', 'check_fits']


@dataclass(frozen=True)
class InputSettings:
    """The ``input.*`` and ``diagnostics.*`` keys of a problem file (:data:`NODE_KEYS`)."""

    mode: str = 'stamped'
    state_joints: tuple[str, ...] | None = None
    control_joints: tuple[str, ...] | None = None
    velocity: bool = False
    slop: float = 0.0
    buffer: int = 10
    max_age: float = 1.0
    period: float | None = None
    gap_factor: float = 1.5
    reliability: str = 'best_effort'
    qos_depth: int = 100
    diagnostics_period: float = 1.0
    warn_after: float = 10.0

    @classmethod
    def from_params(cls, params: Mapping[str, Any],
                    model: Model | None = None) -> InputSettings:
        """From a parameter mapping; the node keys it lacks get their defaults.

        In ``joint_states`` mode with a URDF ``model`` (:class:`~sioc_core.robots.URDFModel`),
        unset joint lists are its joints in the model's order (``model.joints``): the
        state is their position and velocity, the control their effort, as the URDF
        defines x and u.

        Raises
        ------
        ConfigError
            A joint list missing in ``joint_states`` mode (and no URDF to take it from),
            given in ``array`` mode, or naming a joint twice.
        """
        p = validate({k: v for k, v in params.items() if k in NODE_KEYS}, NODE_KEYS)
        period = p['input.period']
        mode = str(p['input.mode'])
        urdf_joints = (list(model.joints)
                       if isinstance(model, URDFModel) and mode == 'joint_states' else None)
        joints: dict[str, tuple[str, ...] | None] = {}
        for key in ('input.state_joints', 'input.control_joints'):
            names = p[key] if p[key] is not None else urdf_joints
            if names is None and mode == 'joint_states':
                raise ConfigError(key, 'missing (required by input.mode joint_states unless '
                                       'system.urdf names the joints)')
            if names is not None and mode == 'array':
                raise ConfigError(key, 'joints are named only in input.mode joint_states '
                                       'or stamped, not array')
            if names is not None and len(set(names)) != len(names):
                twice = sorted({j for j in names if list(names).count(j) > 1})
                raise ConfigError(key, f"names a joint twice: {', '.join(twice)}")
            joints[key] = None if names is None else tuple(names)
        return cls(mode=mode, state_joints=joints['input.state_joints'],
                   control_joints=joints['input.control_joints'],
                   velocity=bool(p['input.velocity']),
                   slop=float(p['input.slop']), buffer=int(p['input.buffer']),
                   max_age=float(p['input.max_age']),
                   period=None if period is None else float(period),
                   gap_factor=float(p['input.gap_factor']),
                   reliability=str(p['input.reliability']),
                   qos_depth=int(p['input.qos_depth']),
                   diagnostics_period=float(p['diagnostics.period']),
                   warn_after=float(p['diagnostics.warn_after']))


def check_fits(s: InputSettings, model: Model) -> None:
    """Check that settings ``s`` fit ``model``'s dimensions ``n`` and ``m``.

    Raises
    ------
    ConfigError
        ``input.velocity`` with an odd ``n`` (or unset with a URDF model in
        ``joint_states`` mode), joint lists of the wrong length; naming the key.
    """
    per_joint = 2 if s.velocity else 1
    if isinstance(model, URDFModel) and not s.velocity and s.mode == 'joint_states':
        raise ConfigError('input.velocity', 'must be true for a URDF model: its state '
                                            'is x = [q; v] (position, then velocity)')
    if s.velocity and model.n % 2:
        raise ConfigError('input.velocity',
                          f'needs an even state dimension n, got n={model.n}')
    if s.state_joints is not None and per_joint * len(s.state_joints) != model.n:
        what = 'position and velocity' if s.velocity else 'position'
        raise ConfigError('input.state_joints', (
            f'{len(s.state_joints)} joints give {per_joint * len(s.state_joints)} '
            f'values ({what}), but the state dimension is n={model.n}'))
    if s.control_joints is not None and len(s.control_joints) != model.m:
        raise ConfigError('input.control_joints', (
            f'{len(s.control_joints)} joints, but the control dimension is '
            f'm={model.m}'))
