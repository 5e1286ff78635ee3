"""A synthetic fleet: many noisy sim-1 recordings, some corrupt, a few of another robot.

For the tests, ``benchmarks/fleet.py`` and trying ``sioc fleet`` out: :func:`make_fleet`
writes a problem file (the paper's simulation 1 with a ``noise`` section, so the ``noisy``
estimator gives every estimate a covariance) and the recordings — CSVs and bags, each a
closed-loop LQR run from its own start near ``demo.x0`` with its own noise draw — where
``odd`` bags come from a robot whose true weights are ``q_odd`` and ``corrupt`` files are
broken in the ways real collections are (truncated or junk bags, text that is no CSV,
the wrong number of columns, an empty file, a bag of the wrong message type).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sioc_core.data import write_csv
from sioc_core.paper import config_path
from sioc_ros.pipeline import bag
from sioc_ros.pipeline.demo_data import clean_run, measurement_stds
from sioc_ros.pipeline.params import load_problem, problem_from_params

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from sioc_core.problem import Problem

__all__ = ['NOISE', 'Q_ODD', 'SyntheticFleet', 'make_fleet']

#: The ``noise`` section written: a tenth of docs/noise.md's sim-1 stds (about 1e-4 of
#: the signal), where the estimates are close to Gaussian with the covariance reported.
NOISE = {'state_std': [2.2e-4, 1.7e-5, 2.0e-4], 'control_std': [2.4e-4, 3.6e-4]}
#: True weights of the other robot (sim 1's are [1, 4, 2, 3, 1]).
Q_ODD = (1.2, 4.0, 2.0, 3.0, 1.0)
#: The ways a corrupt recording is broken, in turn.
CORRUPTIONS = ('truncated.mcap', 'junk.mcap', 'text.csv', 'columns.csv', 'empty.csv',
               'array.mcap', 'junk.db3')


@dataclass
class SyntheticFleet:
    """What :func:`make_fleet` wrote: the problem file and the recordings by kind."""

    config: Path
    good: list[Path] = field(default_factory=list)
    odd: list[Path] = field(default_factory=list)
    corrupt: list[Path] = field(default_factory=list)

    @property
    def all(self) -> list[Path]:
        """Every recording, sorted."""
        return sorted(self.good + self.odd + self.corrupt)


def write_config(path: Path) -> Path:
    """Sim 1 (config/sim1.yaml) with the :data:`NOISE` section."""
    text = config_path('sim1').read_text().rstrip('\n') + '\n'
    text += (f"    noise: {{state_std: {NOISE['state_std']}, "
             f"control_std: {NOISE['control_std']}}}\n")
    path.write_text(text)
    return path


def _pairs(problem: Problem, rng: np.random.Generator,
           steps: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    x0 = problem.demo().x0 * rng.uniform(0.8, 1.2, problem.model.n)
    xs, us, _ = clean_run(problem, x0, steps)
    sx, su = measurement_stds(problem)
    return xs + rng.normal(0.0, sx, xs.shape), us + rng.normal(0.0, su, us.shape)


def _corrupt(path: Path, how: str, xs: NDArray[np.float64], us: NDArray[np.float64]) -> None:
    if how == 'truncated.mcap':
        bag.write_trajectory(path, xs, us, progress=False)
        data = path.read_bytes()
        path.write_bytes(data[:len(data) // 2])
    elif how in ('junk.mcap', 'junk.db3'):
        path.write_bytes(np.random.default_rng(len(path.name)).bytes(4096))
    elif how == 'text.csv':
        path.write_text('this is not a trajectory\nbut,a,note\n')
    elif how == 'columns.csv':
        write_csv(path, xs[:, :2], us)  # n = 2 state columns for a problem with n = 3
    elif how == 'empty.csv':
        path.write_text('')
    elif how == 'array.mcap':  # Float64MultiArray where the problem reads JointState
        bag.write_trajectory(path, xs, us, layout=bag.BagLayout(mode='array'),
                             progress=False)


def make_fleet(directory: str | Path, count: int = 200, corrupt: int = 20, odd: int = 3,
               bags_every: int = 4, steps: int = 50, seed: int = 0) -> SyntheticFleet:
    """Write ``count`` recordings into ``directory``: good, ``odd`` and ``corrupt`` ones.

    Every ``bags_every``-th good recording is an ``.mcap`` bag, the others CSVs; the
    ``odd`` recordings are bags of a robot with weights :data:`Q_ODD`; the corrupt ones
    cycle through :data:`CORRUPTIONS`. Recording ``i`` draws its start and noise from
    ``default_rng([seed, i])``.
    """
    root = Path(directory)
    root.mkdir(parents=True, exist_ok=True)
    fleet = SyntheticFleet(write_config(root / 'fleet.yaml'))
    problem = load_problem(fleet.config)
    other = problem_from_params({**problem.params, 'demo.q_true': list(Q_ODD)})
    kinds = ['corrupt'] * corrupt + ['odd'] * odd + ['good'] * (count - corrupt - odd)
    order = np.random.default_rng(seed).permutation(count)
    for i, j in enumerate(order):
        kind = kinds[j]
        rng = np.random.default_rng([seed, i])
        xs, us = _pairs(other if kind == 'odd' else problem, rng, steps)
        if kind == 'corrupt':
            how = CORRUPTIONS[len(fleet.corrupt) % len(CORRUPTIONS)]
            path = root / f'rec{i:04d}-{how}'
            _corrupt(path, how, xs, us)
            fleet.corrupt.append(path)
        elif kind == 'odd':
            path = root / f'rec{i:04d}.mcap'
            bag.write_trajectory(path, xs, us, progress=False)
            fleet.odd.append(path)
        else:
            is_bag = len(fleet.good) % bags_every == 0
            path = root / f"rec{i:04d}.{'mcap' if is_bag else 'csv'}"
            if is_bag:
                bag.write_trajectory(path, xs, us, progress=False)
            else:
                write_csv(path, xs, us)
            fleet.good.append(path)
    return fleet
