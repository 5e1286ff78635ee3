"""SIOC against its peers on the same data, in one run: tables, PNGs and ``--json``.

Usage::

    .venv/bin/python benchmarks/compare.py [--quick] [--json OUT] [--figures DIR]
                                           [--no-figures]

Methods (names as in ``--json``): ``sioc`` (``rows``), ``sioc_paper`` (``paper``),
``sioc_robust`` (``robust``), ``sioc_robust_svd`` (``robust`` with the singular-vector
solver; noise section only), ``molloy2020``, ``molloy2020_pd1e-12`` (its PD threshold
lowered from sqrt(eps) to 1e-12: sooner, less accurate), ``jin2021``, ``batch``, and the
offline peer ``output_error_ml`` (:func:`sioc_core.output_error.fit_output_error`: the
LQR-model maximum likelihood, one fit on the whole run; starts: the robust estimate without
forgetting, the flat start and one random; noise stds as the cases draw them, 1e-6 × rms
on noise-free data; its own section, timed per fit). Every method gets
the same pairs and the same harness: each ``update`` is timed on its own
(``perf_counter_ns``, BLAS pinned to one thread), repetitions alternate the methods so
load drift hits all alike;
"memory held" is the largest total ``nbytes`` of the arrays an estimator keeps between
updates (its own state, not the shared model), sampled after every update.

Cases
-----
- ``sim1``, ``sim2``: the paper's simulations as shipped (config/sim*.yaml: x0 and 50
  steps of clipped ``control.dlqr``).
- ``random``: random stable systems, n = 3 … 10, m = 2, diagonal quadratic features,
  spectral radius 0.6-0.95, ``q`` uniform in [0.5, 5] with the last weight known (= 1),
  x0 standard normal, 80 steps; ``seeds`` systems per n. Aggregates: medians over the
  systems (errors: max of the max, median of the medians); per n in the JSON as
  ``random_n<n>``.
- noise: ``sim1`` with random x0 and ``random`` systems, noise of standard deviation
  ``σ · rms(x)`` on every observed state and ``σ · rms(u)`` on every control (rms over the
  trajectory), σ ∈ {0, 1e-4, 1e-3, 1e-2}; ``batch`` and ``sioc_robust`` share the window
  ``W`` (``batch``: the last W pairs; ``robust``: forgetting β = 1 - 1/W). Cases
  ``sim1_noise_<σ>`` and ``random_noise_<σ>``: median over runs of the run's median
  relative error, max over all, fraction of runs with an identification.
- scaling: µs per update on one random system per n ∈ {3, 10, 20, 50} (m = 2), cases
  ``scaling_n<n>``.

Metrics: ``steps_to_first_id`` (pairs consumed up to and including the first
identification), ``steps_per_cycle`` (median ``steps_in_cycle`` of the identifying
records: the pairs an estimate rests on), ``max_rel_error`` / ``median_rel_error``
(``‖q̂ − q‖/‖q‖`` over the identifications), ``identifications``, ``us_per_update``
(median), ``memory_bytes``; ``applicable`` false with ``reason`` when a method refuses.
"""

from __future__ import annotations

import os

# One BLAS thread for every method: on a shared 2-core machine a multi-threaded BLAS made
# the n = 50 updates ~10x slower and erratic (measured: lu_solve 50x102 8 ms vs 0.8 ms).
for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections import deque  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from sioc_core.errors import SiocError  # noqa: E402
from sioc_core.online import batch  # noqa: E402
from sioc_core.output_error import fit_output_error  # noqa: E402
from sioc_core.paper import config_path  # noqa: E402
from sioc_core.problem import Problem, load_problem, problem_from_params  # noqa: E402
from sioc_core.robust import RobustSIOC  # noqa: E402
from sioc_core.simulate import dlqr_gain, simulate_lqr  # noqa: E402

SIGMAS = (0.0, 1e-4, 1e-3, 1e-2)
SCALING_N = (3, 10, 20, 50)
WINDOWS = (10, 20, 50)  # sim 1 noise: batch W = robust 1/(1-β); 20 is the main one
METHODS = ('sioc', 'sioc_paper', 'sioc_robust', 'molloy2020', 'molloy2020_pd1e-12', 'jin2021',
           'batch')
NOISE_METHODS = ('sioc', 'sioc_robust', 'sioc_robust_svd', 'molloy2020', 'jin2021',
                 'batch')
PROBLEM_METHOD = {'sioc': 'rows', 'sioc_paper': 'paper', 'sioc_robust': 'robust',
                  'molloy2020': 'molloy2020', 'jin2021': 'jin2021', 'batch': 'batch'}


# ----------------------------------------------------------------------------- data
def make_estimator(name: str, problem: Problem) -> Any:
    """A fresh estimator ``name`` for ``problem`` (the factories of ``sioc estimate``)."""
    if name == 'molloy2020_pd1e-12':
        params = dict(problem.params)
        params['estimator.pd_tol'] = 1e-12
        return Problem(problem.model, problem.normalization, problem.box,
                       params).estimator('molloy2020')
    if name == 'sioc_robust_svd':
        robust = problem.estimator('robust')
        return RobustSIOC(problem.model, problem.normalization, problem.box,
                          forgetting=robust.forgetting, gap_min=robust.gap_min,
                          floor=problem.params['estimator.floor'], solver='svd')
    return problem.estimator(PROBLEM_METHOD[name])


def random_problem(n: int, m: int, seed: int, window: int) -> tuple[Problem, np.ndarray]:
    """A random stable system with diagonal features; returns the problem and x0."""
    rng = np.random.default_rng(seed)
    while True:
        A = rng.normal(size=(n, n))
        A *= rng.uniform(0.6, 0.95) / np.max(np.abs(np.linalg.eigvals(A)))
        s = np.linalg.svd(A, compute_uv=False)
        if s[-1] > 1e-3 * s[0]:  # invertible enough for molloy2020 to apply
            break
    B = rng.normal(size=(n, m))
    q = rng.uniform(0.5, 5.0, n + m)
    q[-1] = 1.0
    flat = {'system.n': n, 'system.m': m, 'system.A': A.ravel().tolist(),
            'system.B': B.ravel().tolist(), 'normalization.index': n + m - 1,
            'estimator.window': window, 'demo.q_true': q.tolist(),
            'demo.x0': rng.normal(size=n).tolist()}
    problem = problem_from_params(flat)
    return problem, np.asarray(flat['demo.x0'])


def with_window(problem: Problem, window: int) -> Problem:
    """``problem`` with ``estimator.window`` set (batch W, robust β = 1 - 1/W)."""
    params = dict(problem.params)
    params['estimator.window'] = window
    return Problem(problem.model, problem.normalization, problem.box, params)


def trajectory(problem: Problem, x0: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free clipped-LQR pairs of ``problem`` from ``x0``."""
    model = problem.linear
    assert model is not None
    gain = dlqr_gain(model, problem.demo().q_true)
    return simulate_lqr(model, gain, x0, steps, problem.box)


def add_noise(xs: np.ndarray, us: np.ndarray, sigma: float,
              rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Observed pairs: Gaussian noise of std σ·rms(x) on x and σ·rms(u) on u."""
    if sigma == 0.0:
        return xs, us
    sx = float(np.sqrt(np.mean(xs ** 2)))
    su = float(np.sqrt(np.mean(us ** 2)))
    return (xs + sigma * sx * rng.normal(size=xs.shape),
            us + sigma * su * rng.normal(size=us.shape))


# ----------------------------------------------------------------------------- harness
def held_bytes(obj: Any) -> int:
    """Total ``nbytes`` of the arrays an estimator holds (not its model, box, normalisation)."""
    seen: set[int] = set()
    total = 0
    todo: deque[Any] = deque([obj])
    while todo:
        item = todo.popleft()
        if id(item) in seen:
            continue
        seen.add(id(item))
        if isinstance(item, np.ndarray):
            total += item.nbytes
        elif isinstance(item, (list, tuple, deque)):
            todo.extend(item)
        elif isinstance(item, dict):
            todo.extend(item.values())
        elif hasattr(item, '__dict__') and not isinstance(item, type):
            todo.extend(v for k, v in vars(item).items()
                        if k not in ('model', 'box', 'normalization'))
    return total


def timed_run(est: Any, xs: np.ndarray, us: np.ndarray) -> tuple[list[Any], np.ndarray]:
    """Records and the wall time of each ``update`` in µs."""
    clock = time.perf_counter_ns
    out = np.empty(xs.shape[0])
    records = []
    for i in range(xs.shape[0]):
        x, u = xs[i], us[i]
        t0 = clock()
        rec = est.update(x, u)
        out[i] = (clock() - t0) * 1e-3
        records.append(rec)
    return records, out


def memory_run(est: Any, xs: np.ndarray, us: np.ndarray) -> int:
    peak = 0
    for x, u in zip(xs, us, strict=True):
        est.update(x, u)
        peak = max(peak, held_bytes(est))
    return peak


def errors_of(records: list[Any], q: np.ndarray) -> list[float]:
    return [float(np.linalg.norm(r.weights - q) / np.linalg.norm(q))
            for r in records if r.identified and r.weights is not None]


def evaluate(names: tuple[str, ...], problem: Problem, xs: np.ndarray, us: np.ndarray,
             reps: int, memory: bool = True) -> dict[str, dict[str, Any]]:
    """Every method on the same pairs; ``reps`` timed repetitions, methods alternating."""
    q = problem.demo().q_true
    out: dict[str, dict[str, Any]] = {}
    live: list[str] = []
    for name in names:
        try:
            make_estimator(name, problem)
        except SiocError as exc:
            out[name] = {'applicable': False, 'reason': str(exc)}
        else:
            live.append(name)
    times: dict[str, list[np.ndarray]] = {name: [] for name in live}
    records: dict[str, list[Any]] = {}
    for _rep in range(reps):
        for name in live:
            recs, t = timed_run(make_estimator(name, problem), xs, us)
            times[name].append(t)
            records.setdefault(name, recs)
    for name in live:
        recs = records[name]
        errs = errors_of(recs, q)
        ident = [r for r in recs if r.identified]
        first = next((i for i, r in enumerate(recs) if r.identified), None)
        out[name] = {
            'applicable': True,
            'steps_to_first_id': None if first is None else first + 1,
            'steps_per_cycle': (float(np.median([r.steps_in_cycle for r in ident]))
                                if ident else None),
            'steps_per_cycle_max': max((r.steps_in_cycle for r in ident), default=None),
            'identifications': len(ident),
            'max_rel_error': max(errs) if errs else None,
            'median_rel_error': float(np.median(errs)) if errs else None,
            'us_per_update': float(np.median(np.concatenate(times[name]))),
            'memory_bytes': (memory_run(make_estimator(name, problem), xs, us)
                             if memory else None),
            'last_reason': recs[-1].reason if recs else None,
        }
    return out


def aggregate(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Metrics of one method over several systems."""
    ok = [r for r in runs if r.get('applicable')]
    if not ok:
        return {'applicable': False, 'reason': runs[0].get('reason', '') if runs else ''}

    def values(key: str) -> list[float]:
        return [r[key] for r in ok if r.get(key) is not None]

    def med(key: str) -> float | None:
        v = values(key)
        return float(np.median(v)) if v else None

    return {
        'applicable': True,
        'systems': len(ok),
        'identified_fraction': sum(1 for r in ok if r['identifications']) / len(ok),
        'steps_to_first_id': med('steps_to_first_id'),
        'steps_per_cycle': med('steps_per_cycle'),
        'identifications': med('identifications'),
        'max_rel_error': max(values('max_rel_error'), default=None),
        'median_rel_error': med('median_rel_error'),
        'us_per_update': med('us_per_update'),
        'memory_bytes': max(values('memory_bytes'), default=None),
    }


def noise_runs(names: tuple[str, ...], runs: list[tuple[Problem, np.ndarray, np.ndarray]],
               sigma: float, seed: int) -> dict[str, dict[str, Any]]:
    """Error statistics of each method over noisy copies of ``runs`` (same noise for all)."""
    rng = np.random.default_rng(seed)
    per: dict[str, list[list[float]]] = {name: [] for name in names}
    refused: dict[str, str] = {}
    for problem, xs, us in runs:
        xn, un = add_noise(xs, us, sigma, rng)
        q = problem.demo().q_true
        for name in names:
            try:
                est = make_estimator(name, problem)
            except SiocError as exc:
                refused[name] = str(exc)
                continue
            recs = batch(est, xn, un)
            errs = errors_of(recs, q)
            if any(not math.isfinite(e) for e in errs):
                msg = f'{name}: non-finite estimate at sigma={sigma}'
                raise RuntimeError(msg)
            per[name].append(errs)
    out: dict[str, dict[str, Any]] = {}
    for name in names:
        lists = per[name]
        if not lists:
            out[name] = {'applicable': False, 'reason': refused.get(name, '')}
            continue
        medians = [float(np.median(e)) for e in lists if e]
        pooled = [v for e in lists for v in e]
        out[name] = {
            'applicable': True,
            'runs': len(lists),
            'identified_fraction': len(medians) / len(lists),
            'median_rel_error': float(np.median(medians)) if medians else None,
            'p90_rel_error': float(np.percentile(pooled, 90)) if pooled else None,
            'max_rel_error': max(pooled) if pooled else None,
        }
    return out


# ----------------------------------------------------------------------------- offline ML
OFFLINE = 'output_error_ml'


def ml_fit(problem: Problem, xs: np.ndarray, us: np.ndarray,
           sigma: float) -> tuple[np.ndarray, float]:
    """The output-error ML estimate of one run and its wall time (s).

    Noise stds as :func:`add_noise` draws them (``σ · rms``; ``1e-6 · rms`` when σ = 0: the
    estimate depends only on their ratio).
    """
    level = sigma if sigma > 0.0 else 1e-6
    sx = level * float(np.sqrt(np.mean(xs ** 2)))
    su = level * float(np.sqrt(np.mean(us ** 2)))
    t0 = time.perf_counter()
    robust = RobustSIOC(problem.model, problem.normalization, problem.box, forgetting=1.0)
    start = next((r.weights for r in reversed(batch(robust, xs, us))
                  if r.weights is not None), None)
    fit = fit_output_error(problem.model, xs, us, sx, su, problem.normalization, problem.box,
                           q0=start, n_random=1)
    return fit.q, time.perf_counter() - t0


def offline_runs(runs: list[tuple[Problem, np.ndarray, np.ndarray]], sigma: float,
                 seed: int) -> dict[str, Any]:
    """The ML fit over noisy copies of ``runs``: the same draws as :func:`noise_runs`."""
    rng = np.random.default_rng(seed)
    errs, times = [], []
    for problem, xs, us in runs:
        xn, un = add_noise(xs, us, sigma, rng)
        q_hat, seconds = ml_fit(problem, xn, un, sigma)
        q = problem.demo().q_true
        err = float(np.linalg.norm(q_hat - q) / np.linalg.norm(q))
        if not math.isfinite(err):
            msg = f'{OFFLINE}: non-finite estimate at sigma={sigma}'
            raise RuntimeError(msg)
        errs.append(err)
        times.append(seconds)
    return {'applicable': True, 'runs': len(runs), 'identified_fraction': 1.0,
            'identifications': 1, 'median_rel_error': float(np.median(errs)),
            'p90_rel_error': float(np.percentile(errs, 90)), 'max_rel_error': max(errs),
            'ms_per_fit': 1e3 * float(np.median(times)),
            'us_per_pair': 1e6 * float(np.median(times)) / runs[0][1].shape[0]}


def print_offline(cases: dict[str, dict[str, Any]]) -> None:
    print(f'\n## {OFFLINE} (LQR model, offline: one fit on the whole run; the noise cases '
          'use the same draws as above)')
    print(f"{'case':<20}{'runs':>6}{'med err':>11}{'p90 err':>11}{'max err':>11}"
          f"{'ms/fit':>9}{'µs/pair':>9}")
    for case, r in cases.items():
        print(f"{case:<20}{r['runs']:>6}{fmt(r['median_rel_error'], 'e'):>11}"
              f"{fmt(r['p90_rel_error'], 'e'):>11}{fmt(r['max_rel_error'], 'e'):>11}"
              f"{r['ms_per_fit']:>9.0f}{r['us_per_pair']:>9.0f}")


# ----------------------------------------------------------------------------- output
def fmt(value: Any, kind: str = 'g') -> str:
    if value is None:
        return '-'
    if isinstance(value, bool):
        return 'yes' if value else 'no'
    if kind == 'e':
        return f'{value:.1e}'
    if kind == 'i':
        return f'{value:.0f}'
    if kind == 'kb':
        return f'{value / 1024:.1f}'
    return f'{value:.3g}'


COLUMNS = (('steps_to_first_id', 'first id', 'i'), ('steps_per_cycle', 'per cycle', 'g'),
           ('identifications', 'ids', 'i'), ('identified_fraction', "sys id'd", 'g'),
           ('max_rel_error', 'max err', 'e'),
           ('median_rel_error', 'med err', 'e'), ('us_per_update', 'µs/upd', 'g'),
           ('memory_bytes', 'KiB held', 'kb'))


def print_table(title: str, results: dict[str, dict[str, Any]]) -> None:
    print(f'\n## {title}')
    head = f"{'method':<18}" + ''.join(f'{label:>11}' for _k, label, _f in COLUMNS)
    print(head)
    for name, res in results.items():
        if not res.get('applicable'):
            print(f"{name:<18}  not applicable: {res.get('reason', '')[:100]}")
            continue
        line = f'{name:<18}' + ''.join(f'{fmt(res.get(k), f):>11}' for k, _l, f in COLUMNS)
        if res.get('identifications') == 0 and res.get('last_reason'):
            line += f"   (never identified: {res['last_reason']})"
        print(line)


def print_noise(title: str, table: dict[float, dict[str, dict[str, Any]]],
                names: tuple[str, ...]) -> None:
    print(f'\n## {title}: median relative error (fraction of runs identified)')
    print(f"{'method':<16}" + ''.join(f'{"σ=" + format(s, "g"):>17}' for s in table))
    for name in names:
        cells = []
        for sigma in table:
            res = table[sigma][name]
            if not res.get('applicable'):
                cells.append(f'{"n/a":>17}')
                continue
            frac = res['identified_fraction']
            cells.append(f"{fmt(res['median_rel_error'], 'e'):>10} ({frac:.2f})")
        print(f'{name:<16}' + ''.join(f'{c:>17}' for c in cells))


def figures(outdir: Path, results: dict[str, dict[str, dict[str, Any]]],
            sim1_records: dict[str, list[Any]], q1: np.ndarray) -> list[Path]:
    import matplotlib as mpl
    mpl.use('Agg')
    import matplotlib.pyplot as plt

    outdir.mkdir(parents=True, exist_ok=True)
    paths = []
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, family in zip(axes, ('sim1', 'random'), strict=True):
        for name, cases in results.items():
            xs, ys = [], []
            for sigma in SIGMAS:
                res = cases.get(f'{family}_noise_{sigma:g}')
                if res and res.get('median_rel_error') is not None:
                    xs.append(sigma if sigma > 0 else 3e-5)
                    ys.append(max(res['median_rel_error'], 1e-16))
            if xs:
                ax.loglog(xs, ys, 'o-', label=name)
        ax.set_title(f'{family}: median relative error vs noise')
        ax.set_xlabel('σ / state scale (σ = 0 drawn at 3e-5)')
        ax.grid(True, which='both', alpha=0.3)
    axes[0].set_ylabel('median ‖q̂ − q‖ / ‖q‖')
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    paths.append(outdir / 'noise.png')
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5.5, 4))
    for name, cases in results.items():
        pts = [(n, cases[f'scaling_n{n}']['us_per_update']) for n in SCALING_N
               if cases.get(f'scaling_n{n}', {}).get('us_per_update') is not None]
        if pts:
            ax.loglog(*zip(*pts, strict=True), 'o-', label=name)
    ax.set_xticks(SCALING_N, [str(n) for n in SCALING_N])
    ax.minorticks_off()
    ax.set_xlabel('state dimension n (m = 2)')
    ax.set_ylabel('median µs per update')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    paths.append(outdir / 'scaling.png')
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6.5, 4))
    for name, recs in sim1_records.items():
        pts = [(r.step, max(float(np.linalg.norm(r.weights - q1) / np.linalg.norm(q1)), 1e-16))
               for r in recs if r.identified and r.weights is not None]
        if pts:
            ax.semilogy(*zip(*pts, strict=True), 'o', label=name, ms=4)
    ax.set_xlabel('step')
    ax.set_ylabel('relative error at each identification')
    ax.set_title('sim 1, noise-free')
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    paths.append(outdir / 'sim1_errors.png')
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    return paths


def goals(results: dict[str, dict[str, dict[str, Any]]]) -> list[tuple[str, bool, str]]:
    """The issue's goals, with the numbers they rest on."""
    out = []
    s1 = results_case(results, 'sim1')
    peers = ('molloy2020', 'jin2021')
    first = {n: s1[n].get('steps_to_first_id') for n in ('sioc', *peers)}
    med = {n: s1[n].get('median_rel_error') for n in ('sioc', *peers)}
    worst = {n: s1[n].get('max_rel_error') for n in ('sioc', *peers)}
    known = all(v is not None for v in (*first.values(), *med.values()))
    ok = known and all(first['sioc'] < first[p] and med['sioc'] <= med[p] for p in peers)
    out.append(('sim 1: SIOC identifies in fewer steps than molloy2020 and jin2021, '
                '(median) error no worse', ok,
                '; '.join(f'{n}: first id after {first[n]} pairs, median err '
                          f'{fmt(med[n], "e")}, max err {fmt(worst[n], "e")}' for n in first)))
    for family in ('sim1', 'random'):
        for window in WINDOWS:
            case = f'{family}_noise_0.001' + ('' if window == 20 else f'_W{window}')
            a = results['sioc_robust'].get(case, {}).get('median_rel_error')
            b = results['batch'].get(case, {}).get('median_rel_error')
            if a is None and b is None:
                continue
            ok = a is not None and b is not None and a <= b
            where = (f'window {window}' + (' (main)' if window == 20 else '')
                     if family == 'sim1' else 'window max(20, 2⌈N/m⌉)')
            out.append((f'{family}, σ = 1e-3, {where}: sioc_robust median error ≤ batch', ok,
                        f'sioc_robust {fmt(a, "e")}, batch {fmt(b, "e")}'))
    applicable = {n: r.get('max_rel_error') for n, r in s1.items() if r.get('applicable')
                  and n in ('sioc', 'sioc_paper', 'sioc_robust', 'molloy2020', 'jin2021',
                            'batch')}
    ok = all(v is not None and v <= 1e-6 for v in applicable.values())
    out.append(('sim 1 noise-free: every method ≤ 1e-6 relative (max over identifications)', ok,
                ', '.join(f'{n} {fmt(v, "e")}' for n, v in applicable.items())))
    return out


def results_case(results: dict[str, dict[str, dict[str, Any]]],
                 case: str) -> dict[str, dict[str, Any]]:
    return {name: cases.get(case, {}) for name, cases in results.items()}


# ----------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='fewer systems and repetitions')
    parser.add_argument('--json', metavar='OUT', help='write {method: {case: {metric: v}}}')
    parser.add_argument('--figures', metavar='DIR', default='out/compare',
                        help='directory of the PNGs (default out/compare)')
    parser.add_argument('--no-figures', action='store_true')
    args = parser.parse_args(argv)
    t_start = time.perf_counter()
    quick = args.quick
    reps = 3 if quick else 15
    seeds = 1 if quick else 3
    noise_seeds = 12 if quick else 24  # random systems; sim 1 always 24 (cheap, and at
    sim1_seeds = 24  # σ = 1e-3 its medians are near 1 and need the runs to settle)
    noise_ns = (3, 6, 10) if quick else (3, 4, 5, 6, 7, 8, 9, 10)
    scaling_steps = 40 if quick else 100
    results: dict[str, dict[str, dict[str, Any]]] = {
        name: {} for name in (*METHODS, 'sioc_robust_svd')}
    offline: dict[str, dict[str, Any]] = {}

    def put(case: str, table: dict[str, dict[str, Any]]) -> None:
        for name, res in table.items():
            results[name][case] = res

    # paper simulations, as shipped
    sim_records: dict[str, list[Any]] = {}
    for sim in ('sim1', 'sim2'):
        problem = load_problem(config_path(sim))
        demo = problem.demo()
        xs, us = trajectory(problem, demo.x0, demo.steps)
        put(sim, evaluate(METHODS, problem, xs, us, reps))
        offline[sim] = offline_runs([(problem, xs, us)], 0.0, 0)
        if sim == 'sim1':
            for name in METHODS:
                if results[name][sim].get('applicable'):
                    sim_records[name] = batch(make_estimator(name, problem), xs, us)
        print_table(f'{sim} (paper, x0 = {demo.x0.tolist()}, {demo.steps} steps, noise-free)',
                    {n: results[n][sim] for n in METHODS})

    # random stable systems
    per_method: dict[str, list[dict[str, Any]]] = {name: [] for name in METHODS}
    random_clean: list[tuple[Problem, np.ndarray, np.ndarray]] = []
    for n in range(3, 11):
        per_n: dict[str, list[dict[str, Any]]] = {name: [] for name in METHODS}
        for seed in range(seeds):
            m = 2
            window = max(20, 2 * math.ceil((2 * n + m) / m))
            problem, x0 = random_problem(n, m, 1000 * n + seed, window)
            xs, us = trajectory(problem, x0, 80)
            random_clean.append((problem, xs, us))
            res = evaluate(METHODS, problem, xs, us, max(1, reps // 3))
            for name in METHODS:
                per_n[name].append(res[name])
                per_method[name].append(res[name])
        put(f'random_n{n}', {name: aggregate(per_n[name]) for name in METHODS})
    put('random', {name: aggregate(per_method[name]) for name in METHODS})
    offline['random'] = offline_runs(random_clean, 0.0, 0)
    print_table(f'random stable systems (n = 3..10, m = 2, {seeds} per n, 80 steps; '
                'medians over systems, max err = max)', {n: results[n]['random'] for n in METHODS})

    # noise
    sim1 = load_problem(config_path('sim1'))
    rng = np.random.default_rng(7)
    sim1_pairs = [trajectory(sim1, rng.normal(size=sim1.model.n), 50)
                  for _ in range(sim1_seeds)]
    rand_runs = []
    for n in noise_ns:
        for seed in range(max(1, noise_seeds // len(noise_ns))):
            window = max(20, 2 * math.ceil((2 * n + 2) / 2))
            problem, x0 = random_problem(n, 2, 5000 + 100 * n + seed, window)
            xs, us = trajectory(problem, x0, 80)
            rand_runs.append((problem, xs, us))
    sim1_runs = [(with_window(sim1, 20), xs, us) for xs, us in sim1_pairs]
    for family, runs in (('sim1', sim1_runs), ('random', rand_runs)):
        table = {}
        for i, sigma in enumerate(SIGMAS):
            table[sigma] = noise_runs(NOISE_METHODS, runs, sigma, 100 + i)
            put(f'{family}_noise_{sigma:g}', table[sigma])
            offline[f'{family}_noise_{sigma:g}'] = offline_runs(runs, sigma, 100 + i)
        print_noise(f'{family} with noise ({len(runs)} runs; batch and sioc_robust window W = '
                    f'{"20" if family == "sim1" else "max(20, 2(N/m))"})', table,
                    NOISE_METHODS)
    print('\n## sim1, σ = 1e-3: the shared window W (batch: last W pairs; sioc_robust: '
          'β = 1 - 1/W), median relative error')
    print(f"{'W':>4}{'sioc_robust':>14}{'batch':>14}")
    for window in WINDOWS:
        if window == 20:
            res = {k: results[k]['sim1_noise_0.001'] for k in ('sioc_robust', 'batch')}
        else:
            runs = [(with_window(sim1, window), xs, us) for xs, us in sim1_pairs]
            res = noise_runs(('sioc_robust', 'batch'), runs, 1e-3, 102)
            put(f'sim1_noise_0.001_W{window}', res)
        print(f"{window:>4}{fmt(res['sioc_robust']['median_rel_error'], 'e'):>14}"
              f"{fmt(res['batch']['median_rel_error'], 'e'):>14}")

    # scaling
    print('\n## scaling: median µs per update (KiB held), one random system per n, m = 2, '
          f'{scaling_steps} steps')
    print(f"{'method':<16}" + ''.join(f'{"n=" + str(n):>18}' for n in SCALING_N))
    scale_rows: dict[str, list[str]] = {name: [] for name in METHODS}
    for n in SCALING_N:
        window = max(20, 2 * math.ceil((2 * n + 2) / 2))
        problem, x0 = random_problem(n, 2, 9000 + n, window)
        xs, us = trajectory(problem, x0, scaling_steps)
        res = evaluate(METHODS, problem, xs, us, max(1, reps // 3))
        put(f'scaling_n{n}', res)
        for name in METHODS:
            r = res[name]
            scale_rows[name].append('n/a' if not r.get('applicable') else
                                    f"{r['us_per_update']:.0f} ({r['memory_bytes'] / 1024:.1f})")
    for name in METHODS:
        print(f'{name:<16}' + ''.join(f'{c:>18}' for c in scale_rows[name]))

    print_offline(offline)
    results[OFFLINE] = offline

    print('\n## goals')
    for text, ok, detail in goals(results):
        print(f"[{'met' if ok else 'NOT met'}] {text}\n    {detail}")

    if not args.no_figures:
        paths = figures(Path(args.figures), results, sim_records,
                        load_problem(config_path('sim1')).demo().q_true)
        print('\nfigures: ' + ' '.join(str(p) for p in paths))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1, default=float) + '\n',
                                   encoding='utf-8')
        print(f'wrote {args.json}')
    print(f'total {time.perf_counter() - t_start:.1f} s', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
