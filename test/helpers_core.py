"""Shared data makers for the core tests (no ROS)."""

from __future__ import annotations

import numpy as np

from sioc_core.models import LinearModel
from sioc_core.paper import config_path
from sioc_core.problem import Problem, load_problem
from sioc_core.simulate import dlqr_gain, simulate_lqr


def sim_problem(name: str) -> Problem:
    """The shipped problem file of the paper's simulation ``name``."""
    return load_problem(config_path(name))


def sim_data(name: str, x0: list[float] | None = None, steps: int = 50,
             clip: bool = True) -> tuple[Problem, np.ndarray, np.ndarray]:
    """Problem and closed-loop dlqr data (clipped to the box unless not ``clip``)."""
    problem = sim_problem(name)
    model = problem.linear
    assert model is not None
    demo = problem.demo()
    gain = dlqr_gain(model, demo.q_true)
    xs, us = simulate_lqr(model, gain, demo.x0 if x0 is None else np.asarray(x0, float),
                          steps, problem.box if clip else None)
    return problem, xs, us


def lqr_episodes(model: LinearModel, gain: np.ndarray, rng: np.random.Generator,
                 count: int, length: int, x_scale: float) -> tuple[np.ndarray, np.ndarray]:
    """``count`` LQR episodes of ``length`` pairs, each from ``x_scale · N(0, I)``
    (drawn from ``rng`` in turn), stacked: states ``(count·length, n)`` and controls."""
    xs, us = [], []
    for _ in range(count):
        x, u = simulate_lqr(model, gain, x_scale * rng.normal(size=model.n), length + 1)
        xs.append(x[:length])
        us.append(u[:length])
    return np.concatenate(xs), np.concatenate(us)


def rel_err(w: np.ndarray, q: np.ndarray) -> float:
    """``‖w − q‖ / ‖q‖``."""
    return float(np.linalg.norm(np.asarray(w) - q) / np.linalg.norm(q))


def cycles(records: list) -> list[list[int | None]]:
    """Dimensions per cycle: a cycle ends at an identification (which the next one reuses)."""
    out: list[list[int | None]] = [[]]
    for rec in records:
        if rec.dim is not None:
            out[-1].append(rec.dim)
        if rec.identified:
            out.append([])
    return [c for c in out if c]
