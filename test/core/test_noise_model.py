"""The noise stds (sioc_core.noise_model): one validation, a typed Noise from the problem file."""

from __future__ import annotations

import numpy as np
import pytest

from sioc_core.constraints import Normalization
from sioc_core.errors import ConfigError, SiocError
from sioc_core.noise_model import Noise, noise_from_params, stds


def test_stds_take_one_value_or_one_per_coordinate() -> None:
    assert stds('sigma_x', 1e-3, 3).tolist() == [1e-3] * 3
    assert stds('sigma_x', [1e-3, 2e-3], 2).tolist() == [1e-3, 2e-3]
    for bad in (0.0, -1.0, np.nan, np.inf, [1e-3, 2e-3], 'abc', [1e-3, 0.0, 1.0]):
        with pytest.raises(SiocError, match='sigma_x must be a positive'):
            stds('sigma_x', bad, 3)  # type: ignore[arg-type]


def test_noise_of_validates_both_and_the_scale() -> None:
    noise = Noise.of(1e-3, [1e-2, 2e-2], 3, 2, 'estimate')
    assert noise.state_std.tolist() == [1e-3] * 3 and noise.scale == 'estimate'
    with pytest.raises(SiocError, match='control_std'):
        Noise.of(1e-3, [1e-2, 1e-2], 3, 3)  # 3 controls, 2 values
    with pytest.raises(SiocError, match='scale'):
        Noise.of(1e-3, 1e-3, 3, 2, 'guess')


def test_noise_from_params_names_the_key() -> None:
    assert noise_from_params({'noise.scale': 'given'}, 3, 2) is None
    noise = noise_from_params({'noise.state_std': np.array([1e-3]),
                               'noise.control_std': np.array([1e-2, 2e-2]),
                               'noise.scale': 'given'}, 3, 2)
    assert noise is not None and noise.control_std.tolist() == [1e-2, 2e-2]
    cases = [({'noise.state_std': np.array([1e-3])}, 'noise.control_std', 'missing'),
             ({'noise.scale': 'estimate'}, 'noise.state_std', 'missing'),
             ({'noise.state_std': np.array([1e-3, 1e-3]), 'noise.control_std': np.array([1.0])},
              'noise.state_std', 'expected 1 or 3 values'),
             ({'noise.state_std': np.array([1e-3]), 'noise.control_std': np.array([-1.0])},
              'noise.control_std', 'positive'),
             ({'noise.scale': 'sometimes'}, 'noise.scale', 'given')]
    for params, key, what in cases:
        with pytest.raises(ConfigError, match=what) as info:
            noise_from_params(params, 3, 2)
        assert info.value.key == key


def test_the_normalisation_index_is_checked_once() -> None:
    Normalization(index=4).check(5)
    Normalization(norm=1.0).check(5)
    with pytest.raises(SiocError, match='index 5 out of range: q has 5 elements'):
        Normalization(index=5).check(5)
