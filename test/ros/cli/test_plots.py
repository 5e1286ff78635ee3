"""Figures: weights whose true values coincide stay distinguishable."""

from __future__ import annotations

from types import SimpleNamespace

import matplotlib as mpl
import numpy as np
from helpers_core import sim_data

from sioc_ros.cli.plots import plot_live, plot_run, plot_weights, weight_style

mpl.use('Agg')
import matplotlib.pyplot as plt


def test_every_weight_has_its_own_line_style_and_marker():
    styles = [weight_style(i) for i in range(7)]
    assert len({(s['ls'] if isinstance(s['ls'], str) else str(s['ls']), s['marker'])
                for s in styles}) == 7
    assert len({s['color'] for s in styles}) == 7


def test_coinciding_weights_are_told_apart():
    """Sim 1: x1² and u2² are both 1; their converged curves lie on each other."""
    problem, xs, us = sim_data('sim1')
    records = problem.estimator().batch(xs, us)
    labels = problem.model.labels
    q = problem.demo().q_true
    steps = np.array([r.step for r in records])
    weights = np.array([np.full(len(labels), np.nan) if r.weights is None else r.weights
                        for r in records])
    fig, ax = plt.subplots()
    lines = plot_weights(ax, steps, weights, labels, q)
    i, j = labels.index('x1^2'), labels.index('u2^2')
    np.testing.assert_allclose(weights[-1, i], weights[-1, j], rtol=1e-6)  # they coincide
    a, b = lines[i], lines[j]
    assert (a.get_linestyle(), a.get_marker()) != (b.get_linestyle(), b.get_marker())
    assert a.get_markevery()[0] != b.get_markevery()[0]  # markers not on top of each other
    assert len({(ln.get_color(), ln.get_linestyle(), ln.get_marker()) for ln in lines}) == 5
    notes = sorted(t.get_text() for t in ax.texts)
    assert notes == ['truth u1^2 = 3', 'truth x1^2, u2^2 = 1', 'truth x2^2 = 4',
                     'truth x3^2 = 2']
    plt.close(fig)


def test_plot_files(tmp_path):
    problem, xs, us = sim_data('sim1')
    records = problem.estimator().batch(xs, us)
    q = problem.demo().q_true
    paths = plot_run(tmp_path, 'sim1', xs, us, records, q, problem.model.labels)
    assert [p.name for p in paths] == ['sim1_states.png', 'sim1_controls.png',
                                       'sim1_dims.png', 'sim1_weights.png', 'sim1_error.png']
    assert all(p.stat().st_size > 1000 for p in paths)
    # what the live demo's listener collected (its data only; no ROS needed to plot it)
    ident = [(r.step, r.weights) for r in records if r.identified]
    monitor = SimpleNamespace(xs=xs.tolist(), us=us.tolist(),
                              dims=[8 if r.dim is None else r.dim for r in records],
                              identified=ident, truth=q)
    path = plot_live(tmp_path / 'live.png', monitor, problem.model.labels)
    assert path.stat().st_size > 1000


def test_live_figure_names_joints_and_keeps_legends_off_the_data():
    """A URDF arm's live figure: joint names in the x/u legend (not x1…x12), and both
    legends (x, u and the 19 weights) right of their axes, never over the data."""
    import matplotlib.pyplot as plt

    from sioc_ros.cli.plots import live_figure

    joints = [f'joint_{k}' for k in range(6)]
    rng = np.random.default_rng(0)
    steps = 40
    labels = [f'w{k}' for k in range(19)]
    monitor = SimpleNamespace(xs=rng.normal(size=(steps, 12)).tolist(),
                              us=rng.normal(size=(steps, 6)).tolist(),
                              dims=[1] * steps, joints=joints,
                              identified=[(k, np.ones(19) + 0.01 * k) for k in range(5, steps)],
                              truth=np.ones(19))
    fig = live_figure(monitor, labels)
    fig.canvas.draw()
    axes = fig.axes
    names = [t.get_text() for t in axes[0].get_legend().get_texts()]
    assert names == ([f'q {j}' for j in joints] + [f'v {j}' for j in joints]
                     + [f'τ {j}' for j in joints])
    for ax in axes[:3:2]:
        legend = ax.get_legend().get_window_extent()
        assert legend.x0 >= ax.get_window_extent().x1  # outside, right of the plot
    assert len(axes[2].get_legend().get_texts()) >= 19
    plt.close(fig)
