"""The active-control rule (sioc_core.active): one width for the noisy estimator and the bound."""

from __future__ import annotations

import numpy as np

from sioc_core import active
from sioc_core.constraints import Box


def test_a_noisy_control_within_five_stds_of_a_bound_is_active() -> None:
    box = Box(np.array([-1.0, -2.0]), np.array([1.0, np.inf]))
    su = np.array([1e-2, 1e-3])
    assert active.WIDTH == 5.0
    us = np.array([[1.0 - 4.9e-2, 0.0],    # within 5 σ of u1's upper bound: active
                   [1.0 - 5.1e-2, 0.0],    # outside: interior
                   [0.0, -2.0 + 4e-3],     # within 5 σ of u2's lower bound
                   [0.0, 1e9]])            # no upper bound on u2
    assert active.active_steps(us, box, su).tolist() == [True, False, True, False]
    # a scale factor widens the margin (an estimated noise scale)
    assert active.active_steps(us[1:2], box, su, scale=1.1).tolist() == [True]
    # exact data: the box's tolerance alone
    assert active.active_steps(us, box).tolist() == [False] * 4
    assert active.active_steps(np.array([[1.0, 0.0]]), box).tolist() == [True]
    assert active.active_steps(us, None, su).tolist() == [False] * 4


def test_active_steps_and_the_per_pair_test_agree() -> None:
    rng = np.random.default_rng(0)
    box = Box(np.array([-0.5, -0.2]), np.array([0.5, 0.3]), tolerance=1e-3)
    us = rng.uniform(-0.6, 0.6, (400, 2))
    su = np.array([1e-4, 1e-2])  # u1: the tolerance wins; u2: 5 σ
    within = active.margin(box, su)
    assert np.array_equal(within, [1e-3, 5e-2])
    per_pair = [not box.interior(u, within) for u in us]
    assert active.active_steps(us, box, su).tolist() == per_pair
    assert 0 < sum(per_pair) < 400


def test_interior_runs_split_at_active_steps_and_missing_steps() -> None:
    interior = np.array([True, True, False, True, True, True, True])
    steps = np.array([0, 1, 2, 3, 4, 6, 7])
    assert active.interior_runs(7, interior, steps) == [(0, 2), (3, 5), (5, 7)]
    assert active.interior_runs(3) == [(0, 3)]


def test_clipped_controls_of_a_noisy_run_are_all_active() -> None:
    """Sim 2's clipped loop plus noise: every clipped pair active at 5 σ_u (3 σ_u missed some)."""
    from sioc_core.paper import config_path
    from sioc_core.problem import load_problem
    from sioc_core.simulate import dlqr_gain, simulate_lqr

    problem = load_problem(config_path('sim2'))
    model, box = problem.linear, problem.box
    assert model is not None and box is not None
    demo = problem.demo()
    _xs, us = simulate_lqr(model, dlqr_gain(model, demo.q_true), demo.x0, 50, box)
    clipped = box.on_bound(us)
    assert clipped.sum() >= 15  # the paper's shaded window
    su = np.array([2e-3, 2e-3])
    missed_at_3 = missed_at_5 = 0
    for seed in range(200):
        noisy = us + np.random.default_rng(seed).normal(0.0, su, us.shape)
        missed_at_5 += int(np.sum(clipped & ~active.active_steps(noisy, box, su)))
        missed_at_3 += int(np.sum(clipped & ~box.on_bound(noisy, 3.0 * su)))
    assert missed_at_5 == 0
    assert missed_at_3 > 0  # the width sioc crb used to take
