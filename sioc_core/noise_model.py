"""The measurement noise of the observed pairs: one validation, one typed value.

The observed pairs are ``x̃_k = x_k + v_k``, ``ũ_k = u_k + w_k`` with independent
Gaussian noise of standard deviations ``σ_x`` (n,) and ``σ_u`` (m,). :func:`stds` is the
one check of a std argument (one positive finite value for every coordinate, or one per
coordinate); :class:`Noise` is the problem file's ``noise`` section, built once by
:func:`noise_from_params` (which names the offending key) and handed to whoever needs it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from sioc_core.errors import ConfigError, SiocError

if TYPE_CHECKING:
    from collections.abc import Mapping

    from numpy.typing import ArrayLike, NDArray

    Array = NDArray[np.float64]

__all__ = ['SCALES', 'Noise', 'Scale', 'noise_from_params', 'stds']

#: ``given``: the stds are the noise; ``estimate``: only their ratios are known.
Scale = Literal['given', 'estimate']
SCALES: tuple[Scale, ...] = ('given', 'estimate')


def stds(name: str, value: ArrayLike, size: int) -> Array:
    """``value`` as ``size`` standard deviations: one positive finite number, or ``size``.

    Raises
    ------
    SiocError
        (a ``ValueError``) naming ``name``, for anything else.
    """
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        msg = f'{name} must be a positive number or {size} of them, got {value!r}'
        raise SiocError(msg) from None
    if arr.shape[0] == 1:
        arr = np.full(size, float(arr[0]))
    if arr.shape[0] != size or not np.all(np.isfinite(arr)) or not np.all(arr > 0.0):
        msg = f'{name} must be a positive finite number or {size} of them, got {arr.tolist()}'
        raise SiocError(msg)
    return arr


@dataclass(frozen=True)
class Noise:
    """Gaussian measurement noise on the observed ``x`` and ``u`` (the ``noise`` section).

    Attributes
    ----------
    state_std : ndarray (n,)
        Absolute standard deviation per state coordinate.
    control_std : ndarray (m,)
        Absolute standard deviation per control coordinate.
    scale : {'given', 'estimate'}
        ``estimate``: only the ratios are known; a common factor is estimated.
    """

    state_std: Array
    control_std: Array
    scale: Scale = 'given'

    @classmethod
    def of(cls, state_std: ArrayLike, control_std: ArrayLike, n: int, m: int,
           scale: str = 'given') -> Noise:
        """Validated: ``state_std`` of ``n`` (or one), ``control_std`` of ``m`` (or one)."""
        if scale not in SCALES:
            msg = f"scale must be 'given' or 'estimate', got {scale!r}"
            raise SiocError(msg)
        return cls(stds('state_std', state_std, n), stds('control_std', control_std, m),
                   'estimate' if scale == 'estimate' else 'given')


def noise_from_params(params: Mapping[str, Any], n: int, m: int) -> Noise | None:
    """The ``noise.*`` keys of a mapping as a :class:`Noise`, or ``None`` without them.

    Both stds or neither (``noise.scale: estimate`` needs both); each one value or one per
    coordinate (``n`` states, ``m`` controls); ``noise.scale`` ``given`` (default) or
    ``estimate``.

    Raises
    ------
    ConfigError
        Naming the missing or bad key.
    """
    state, control = params.get('noise.state_std'), params.get('noise.control_std')
    scale = params.get('noise.scale') or 'given'
    if scale not in SCALES:
        raise ConfigError('noise.scale', f"expected 'given' or 'estimate', got {scale!r}")
    if state is None and control is None:
        if scale != 'given':
            raise ConfigError('noise.state_std', 'missing (noise.scale needs both stds)')
        return None
    values = []
    for key, value, size, what in (('noise.state_std', state, n, 'n'),
                                   ('noise.control_std', control, m, 'm')):
        if value is None:
            raise ConfigError(key, 'missing (a noise section needs state_std and control_std)')
        count = np.asarray(value).reshape(-1).shape[0]
        if count not in (1, size):
            raise ConfigError(key, f'expected 1 or {size} values ({what}={size}), got {count}')
        try:
            values.append(stds(key, value, size))
        except SiocError as exc:
            raise ConfigError(key, str(exc).removeprefix(f'{key} ')) from None
    return Noise(values[0], values[1], 'estimate' if scale == 'estimate' else 'given')
