"""Reproduce the paper's two simulations (Section IV, Figs. 1-6)."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sioc_core.problem import Problem, load_problem
from sioc_core.simulate import dlqr_gain, simulate_lqr

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from sioc_core.records import Estimate

    Array = NDArray[np.float64]

__all__ = ['PaperRun', 'config_path', 'run_simulation']

SIMULATIONS = ('sim1', 'sim2')


def config_path(name: str) -> Path:
    """Path of a shipped config file (``config/NAME.yaml``).

    Looks beside the source tree (a checkout or ``pip install -e``), then in the
    ``share/sioc_ros/config`` of the running environment (``pip install .``, colcon).
    """
    here = Path(__file__).resolve().parent
    candidates = [here.parent / 'config' / f'{name}.yaml',
                  Path(sys.prefix) / 'share' / 'sioc_ros' / 'config' / f'{name}.yaml',
                  here.parents[3] / 'share' / 'sioc_ros' / 'config' / f'{name}.yaml'
                  if len(here.parents) > 3 else here]
    for path in candidates:
        if path.is_file():
            return path
    msg = f'config {name}.yaml not found (looked in {", ".join(map(str, candidates))})'
    raise FileNotFoundError(msg)


@dataclass(frozen=True)
class PaperRun:
    """One simulation and the estimator's records over it."""

    name: str
    problem: Problem
    xs: Array
    us: Array
    records: list[Estimate]

    @property
    def q_true(self) -> Array:
        """The weights the data were generated with."""
        return self.problem.demo().q_true

    def errors(self) -> list[tuple[int, float]]:
        """``(step, ‖q̂ − q‖ / ‖q‖)`` at every identification (eq. 22, relative)."""
        q = self.q_true
        return [(r.step, float(np.linalg.norm(r.weights - q) / np.linalg.norm(q)))
                for r in self.records if r.identified and r.weights is not None]


def run_simulation(name: str, method: str | None = None, x0: Array | None = None,
                   steps: int | None = None) -> PaperRun:
    """Simulate ``sim1`` or ``sim2`` with ``control.dlqr`` and run the estimator on it."""
    if name not in SIMULATIONS:
        msg = f'unknown simulation {name!r}; expected one of {", ".join(SIMULATIONS)}'
        raise ValueError(msg)
    problem = load_problem(config_path(name))
    demo = problem.demo()
    model = problem.linear
    if model is None:  # pragma: no cover - the shipped configs are linear
        msg = f'{name} is not a linear problem'
        raise ValueError(msg)
    gain = dlqr_gain(model, demo.q_true)
    xs, us = simulate_lqr(model, gain, demo.x0 if x0 is None else x0,
                          demo.steps if steps is None else steps, problem.box)
    records = problem.estimator(method).batch(xs, us)
    return PaperRun(name, problem, xs, us, records)
