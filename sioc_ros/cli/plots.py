"""Figures like the paper's Figs. 1-6: states, controls, dimensions, weights, errors."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Sequence

    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from numpy.typing import NDArray

    from sioc_core.records import Estimate
    from sioc_ros.nodes.monitor import DemoMonitor

__all__ = ['live_figure', 'plot_live', 'plot_run', 'plot_weights', 'signal_names',
           'weight_style']

#: Line styles and markers cycled per weight, so that weights whose curves coincide
#: (equal true values: sim 1's x1² and u2² are both 1) stay distinguishable.
LINESTYLES = ('-', '--', '-.', ':', (0, (5, 1, 1, 1)), (0, (1, 1)), (0, (8, 2)))
MARKERS = ('o', 's', '^', 'v', 'D', 'P', 'X', '*', 'h', '<', '>')


def weight_style(i: int) -> dict[str, Any]:
    """Colour, line style and marker of the ``i``-th weight: no two weights share all three."""
    return {'color': f'C{i % 10}', 'ls': LINESTYLES[i % len(LINESTYLES)],
            'marker': MARKERS[i % len(MARKERS)]}


def plot_weights(ax: Axes, steps: NDArray[np.float64] | Sequence[int],
                 weights: NDArray[np.float64], labels: Sequence[str],
                 q_true: NDArray[np.float64] | None, markers: int = 8) -> list[Line2D]:
    """One curve per weight (own colour, line style and marker) and the true values.

    Markers are spread along each curve with a different offset per weight, so that
    coinciding curves show every marker. Each distinct true value is one thin grey line
    labelled with the weights that share it (``truth x1², u2² = 1``).
    """
    steps = np.asarray(steps)
    lines = []
    every = max(len(steps) // markers, 1)
    for i, label in enumerate(labels):
        line, = ax.plot(steps, weights[:, i], label=f'q̂ {label}', lw=1.2, ms=4,
                        markevery=(i * every // max(len(labels), 1) % every, every),
                        **weight_style(i))
        lines.append(line)
    if q_true is not None:
        groups: list[tuple[float, list[str]]] = []
        for value, label in zip(q_true, labels, strict=True):
            for group in groups:
                if np.isclose(group[0], value, rtol=1e-9, atol=0.0):
                    group[1].append(label)
                    break
            else:
                groups.append((float(value), [label]))
        for value, names in groups:
            ax.axhline(value, color='0.45', ls=(0, (2, 2)), lw=0.8, zorder=0)
            ax.annotate(f"truth {', '.join(names)} = {value:g}", xy=(1.0, value),
                        xycoords=('axes fraction', 'data'), xytext=(-3, 2),
                        textcoords='offset points', ha='right', va='bottom', fontsize=7,
                        color='0.3')
    return lines


def _finish(ax: Axes, ylabel: str, legend: dict[str, Any] | None = None,
            which: Literal['major', 'minor', 'both'] = 'major') -> None:
    """Axis labels (x: the step), an optional legend, a light grid."""
    ax.set_xlabel('step k')
    ax.set_ylabel(ylabel)
    if legend is not None:
        ax.legend(loc='best', **legend)
    ax.grid(alpha=0.3, which=which)


def plot_run(out_dir: str | Path, name: str, xs: NDArray[np.float64], us: NDArray[np.float64],
             records: Sequence[Estimate], q_true: NDArray[np.float64] | None,
             labels: Sequence[str], box_active: Sequence[bool] | None = None) -> list[Path]:
    """Write ``{name}_states.png``, ``_controls``, ``_dims``, ``_weights``, ``_error``.

    Returns the paths written. ``box_active`` shades the steps whose control was on a
    constraint (as the paper's Fig. 5).
    """
    import matplotlib as mpl  # noqa: PLC0415 - only the CLI and the demo plot

    mpl.use('Agg')
    import matplotlib.pyplot as plt  # noqa: PLC0415

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    steps = np.array([r.step for r in records])
    paths: list[Path] = []

    def shade(ax: Axes) -> None:
        if box_active is None:
            return
        for k, active in zip(steps, box_active, strict=False):
            if active:
                ax.axvspan(k - 0.5, k + 0.5, color='0.85', lw=0)

    def save(fig: Figure, suffix: str) -> None:
        path = out / f'{name}_{suffix}.png'
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)

    for data, sym, suffix in ((xs, 'x', 'states'), (us, 'u', 'controls')):
        fig, ax = plt.subplots(figsize=(7, 3.2))
        shade(ax)
        for i in range(data.shape[1]):
            ax.plot(steps[:data.shape[0]], data[:, i], label=f'{sym}{i + 1}')
        _finish(ax, suffix, {'fontsize': 8})
        save(fig, suffix)

    fig, ax = plt.subplots(figsize=(7, 3.2))
    shade(ax)
    dims = [np.nan if r.dim is None else r.dim for r in records]
    ax.step(steps, dims, where='mid', color='tab:red', label='dim of intersection')
    ident = [r for r in records if r.identified]
    ax.plot([r.step for r in ident], [r.steps_in_cycle for r in ident], 'o:', color='tab:blue',
            label='steps in cycle (at identification)')
    _finish(ax, 'dimension / steps', {'fontsize': 8})
    save(fig, 'dims')

    fig, ax = plt.subplots(figsize=(7, 3.2))
    weights = np.array([np.full(len(labels), np.nan) if r.weights is None else r.weights
                        for r in records])
    plot_weights(ax, steps, weights, labels, q_true)
    _finish(ax, 'weights (grey: truth)', {'fontsize': 7, 'ncol': 2})
    save(fig, 'weights')

    if q_true is not None and ident:
        fig, ax = plt.subplots(figsize=(7, 3.2))
        found = [(r.step, r.weights) for r in ident if r.weights is not None]
        err = [float(np.linalg.norm(q - q_true)) for _, q in found]  # eq. (22)
        ax.semilogy([k for k, _ in found], np.maximum(err, 1e-17), 'o-')
        _finish(ax, 'e = ‖q̂ − q‖', which='both')
        save(fig, 'error')
    return paths


def _truth_steps(ax: Axes, truths: Sequence[tuple[int, NDArray[np.float64]]], last: int,
                 labels: Sequence[str]) -> None:
    """Truths that switch: one thin grey step line per weight (from each truth's step on)."""
    starts = [max(step, 0) for step, _ in truths] + [last]
    for i in range(len(labels)):
        xs: list[float] = []
        ys: list[float] = []
        for (_, q), a, b in zip(truths, starts[:-1], starts[1:], strict=True):
            xs += [a, b]
            ys += [float(q[i]), float(q[i])]
        ax.plot(xs, ys, color='0.45', ls=(0, (2, 2)), lw=0.8, zorder=0)


def _bands(ax: Axes, steps: NDArray[np.float64], qs: NDArray[np.float64],
           stds: NDArray[np.float64], truths: Sequence[NDArray[np.float64]]) -> None:
    """±2σ around each weight's estimate, within y limits of the truths and final estimates.

    The first estimates of a noisy run (and of a restart after a change) are far off,
    with bands as wide: the limits are not theirs.
    """
    for i in range(qs.shape[1]):
        ax.fill_between(steps, qs[:, i] - 2.0 * stds[:, i], qs[:, i] + 2.0 * stds[:, i],
                        color=weight_style(i)['color'], alpha=0.15, lw=0)
    values = np.concatenate([qs[-1], *truths])
    lo, hi = float(np.min(values)), float(np.max(values))
    pad = 0.25 * (hi - lo) + 1e-9
    ax.set_ylim(lo - pad, hi + pad)


def _matched_stds(monitor: DemoMonitor) -> NDArray[np.float64] | None:
    """One std per identification (paired by index), or ``None`` when the method gave none."""
    count = len(monitor.identified)
    std_of = getattr(monitor, 'std_of', None)
    stds = [None if std_of is None else std_of(i) for i in range(count)]
    if count == 0 or any(s is None for s in stds):
        return None
    return np.array(stds, dtype=float)


def plot_live(path: Path, monitor: DemoMonitor, labels: Sequence[str],
              title: str = 'sioc live demo: demo_lqr → sioc_estimator over DDS') -> Path:
    """One PNG: states and controls, dimension per step, weights at identifications, error.

    ``monitor`` is what the demo's listener collected: ``xs``, ``us``, ``dims``,
    ``identified`` (step, q̂) and ``truth``, and when it has them ``truths`` (step, q) and
    ``std_of(i)`` (:class:`~sioc_ros.nodes.monitor.DemoMonitor` has all). When the
    estimates carry a std (the noisy-data estimator), the weights have ±2σ bands and the
    error panel shows the relative rms std ``‖std‖/‖q‖`` beside the error; truths that
    switch mid-run (``demo.q_switch``) are drawn as steps.
    """
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig = live_figure(monitor, labels, title)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100, bbox_inches='tight')
    plt.close(fig)
    return path


def signal_names(monitor: DemoMonitor, n: int, m: int) -> tuple[list[str], list[str]]:
    """Legend names of x and u: the joints' when the monitor read joints, else x1…, u1….

    A URDF arm's state is the joint positions then velocities and its control the
    torques: ``q <joint>``, ``v <joint>``, ``τ <joint>``.
    """
    joints = list(getattr(monitor, 'joints', None) or [])
    if joints and n == 2 * len(joints) and m == len(joints):
        return ([f'q {j}' for j in joints] + [f'v {j}' for j in joints],
                [f'τ {j}' for j in joints])
    return [f'x{i + 1}' for i in range(n)], [f'u{i + 1}' for i in range(m)]


def _legend_outside(ax: Axes, count: int) -> None:
    """A legend right of the axes (never over the data), in columns of at most 12."""
    ax.legend(loc='upper left', bbox_to_anchor=(1.01, 1.0), fontsize=7,
              ncol=max(1, -(-count // 12)), frameon=False)


def live_figure(monitor: DemoMonitor, labels: Sequence[str],
                title: str = 'sioc live demo') -> Figure:
    """The figure of :func:`plot_live` (returned open; the caller closes it)."""
    import matplotlib as mpl  # noqa: PLC0415

    mpl.use('Agg')
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, axes = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    xs, us = np.array(monitor.xs, dtype=float), np.array(monitor.us, dtype=float)
    x_names, u_names = signal_names(monitor, xs.shape[1] if xs.ndim == 2 else 0,
                                    us.shape[1] if us.ndim == 2 else 0)
    for arr, names, style in ((xs, x_names, '-'), (us, u_names, ':')):
        for i in range(arr.shape[1] if arr.ndim == 2 else 0):
            axes[0].plot(np.arange(arr.shape[0]), arr[:, i], style, label=names[i])
    _legend_outside(axes[0], len(x_names) + len(u_names))
    axes[0].set_ylabel('published x, u')
    axes[1].step(np.arange(len(monitor.dims)), monitor.dims, where='mid', color='tab:red')
    axes[1].set_ylabel('intersection dim')
    steps = np.array([s for s, _ in monitor.identified])
    qs = np.array([q for _, q in monitor.identified])
    truth = monitor.truth
    truths = getattr(monitor, 'truths', [])
    switches = len(truths) > 1
    stds = _matched_stds(monitor)
    if qs.size:
        plot_weights(axes[2], steps, qs, labels, None if switches else truth)
        if switches:
            _truth_steps(axes[2], truths, len(monitor.dims), labels)
        if stds is not None:
            _bands(axes[2], steps, qs, stds,
                   [q for _, q in truths] or ([] if truth is None else [truth]))
        _legend_outside(axes[2], len(axes[2].get_legend_handles_labels()[1]))
        if truth is not None:
            want = np.array([_truth_at(monitor, k, truth) for k in steps])
            err = np.linalg.norm(qs - want, axis=1) / np.linalg.norm(want, axis=1)
            axes[3].semilogy(steps, np.maximum(err, 1e-17), 'o-', ms=3, label='error')
        if stds is not None:
            size = (np.linalg.norm(qs, axis=1) if truth is None else
                    np.linalg.norm([_truth_at(monitor, k, truth) for k in steps], axis=1))
            rel = np.linalg.norm(stds, axis=1) / size
            axes[3].semilogy(steps, rel, '--', color='0.3', label='relative rms std')
            axes[3].legend(loc='best', fontsize=8)
    axes[2].set_ylabel('weights (grey: truth' + (', bands ±2σ)' if stds is not None else ')'))
    axes[3].set_ylabel('‖q̂ − q‖ / ‖q‖')
    axes[3].set_xlabel('step k')
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def _truth_at(monitor: DemoMonitor, step: int, truth: NDArray[np.float64],
              ) -> NDArray[np.float64]:
    """The truth in force at ``step`` (the latest one published by then; else ``truth``)."""
    truths = getattr(monitor, 'truths', [])
    current = truths[0][1] if truths else truth
    for start, q in truths:
        if start <= step:
            current = q
    return current
