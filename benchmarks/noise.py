"""Every estimator on noisy data, against the Cramér–Rao floor, in one run.

Usage::

    .venv/bin/python benchmarks/noise.py [--seeds 24] [--quick] [--json OUT]

Systems (clean data, then noise):

- ``sim1``: config/sim1.yaml, x0 = [1, 1, 1], 50 pairs (clipped ``control.dlqr`` loop);
- ``sim1_b``: the same system from x0 = [-2, 0.5, 1.5];
- ``sim2``: config/sim2.yaml as shipped (rank-2 A, u_min = -0.2 active on steps 16-34);
- ``random4``: a random stable n = 4, m = 2 system (:func:`random_system`, seed 4), 60 pairs;
- ``pendulum``: ``sioc_core.examples.pendulum`` (dt = 0.05), q = [2, 0.5, 1],
  x0 = [1.5, 0], 50 pairs of the finite-horizon optimum (``optimal_trajectory``).

Noise (as ``/work/shared/notes/noise.md``): Gaussian, std σ × the per-coordinate std of the
clean trajectory over its ``K + 1`` states (``x.std(axis=0)``) and ``K`` controls; per seed
``rng = numpy.random.default_rng(seed)`` draws the state noise ``(K + 1, n)`` first, then
the control noise ``(K, m)``; the estimators see the first ``K`` noisy states and the
``K`` noisy controls. Seeds ``0 … seeds-1``; every method gets the same noisy pairs.

Methods: ``rows`` (the default), ``robust`` (as shipped: window 20), ``robust_f1``
(forgetting 1.0), ``batch`` (as shipped: W = 20), ``jin2021``, ``molloy2020`` (where
``∂f/∂x`` is invertible), ``output_error_ml`` (linear systems: the LQR-model maximum
likelihood, :func:`sioc_core.output_error.fit_output_error`, offline: one fit on the whole
run, starts ``robust_f1``'s estimate, the flat start and 4 random), and any estimator in
the registry that is not listed here (the new noisy-data estimator: it gets the noise stds
through ``noise.state_std`` / ``noise.control_std`` when the schema has them). Hook:
:data:`EXTRA_METHODS`.

Columns, per system, σ and method: median and p90 over the runs that published of the
final estimate's relative error ``‖q̂ − q‖/‖q‖`` (the latest published estimate after the
last pair), each also as a ratio to an efficient estimator's (``e ~ N(0, C_q)``, C_q the
PMP-model Cramér–Rao bound at the clean data); coverage of ``q̂ ± 1.96·std`` over the
free weights (methods whose records carry ``std``); the fraction of runs that published;
µs per pair (online: median ``update`` time over every pair of every run; offline: the
fit's time / K, median over the runs). BLAS pinned to one thread.
"""

from __future__ import annotations

import os

# One BLAS thread, as the other benchmarks: a multi-threaded BLAS on a shared 2-core
# machine makes small dense solves slower and erratic.
for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
import scipy  # noqa: E402

from sioc_core import crb  # noqa: E402
from sioc_core.errors import SiocError  # noqa: E402
from sioc_core.examples import pendulum  # noqa: E402
from sioc_core.output_error import fit_output_error  # noqa: E402
from sioc_core.paper import config_path  # noqa: E402
from sioc_core.problem import Problem, load_problem, problem_from_params  # noqa: E402
from sioc_core.registry import METHODS as REGISTRY  # noqa: E402
from sioc_core.robust import RobustSIOC  # noqa: E402
from sioc_core.schema import KEYS  # noqa: E402
from sioc_core.simulate import dlqr_gain, optimal_trajectory, simulate_lqr  # noqa: E402

SIGMAS = (1e-4, 1e-3, 1e-2)
KNOWN = ('rows', 'paper', 'robust', 'molloy2020', 'jin2021', 'batch')
ONLINE = ('rows', 'robust', 'robust_f1', 'batch', 'jin2021', 'molloy2020')
OFFLINE = 'output_error_ml'
#: Hook: registry names to run besides the detected new ones (one line for the lead).
EXTRA_METHODS: tuple[str, ...] = ()


def new_methods() -> tuple[str, ...]:
    """Registry methods this script does not know (the noisy-data estimator), plus the hook."""
    try:  # the noisy-data estimator's module registers itself, if it exists
        import sioc_core.noisy  # noqa: F401
    except ImportError:
        pass
    found = [name for name in REGISTRY if name not in KNOWN]
    return tuple(dict.fromkeys([*found, *EXTRA_METHODS]))


# ----------------------------------------------------------------------------- systems
@dataclass
class System:
    """A clean run: ``K + 1`` states, ``K`` controls, and its problem."""

    name: str
    title: str
    problem: Problem
    q: np.ndarray
    xs_all: np.ndarray  # (K + 1, n)
    us: np.ndarray  # (K, m)


def random_system(seed: int = 4, n: int = 4, m: int = 2,
                  steps: int = 60) -> tuple[dict[str, Any], np.ndarray]:
    """Problem parameters of a random stable system and its x0 (diagonal features).

    ``A`` normal, scaled to a spectral radius uniform in [0.6, 0.95] and kept when
    invertible enough for ``molloy2020``; ``B`` normal; ``q`` uniform in [0.5, 5] with the
    last weight known (= 1); ``x0 = 2 · normal``.
    """
    rng = np.random.default_rng(seed)
    while True:
        A = rng.normal(size=(n, n))
        A *= rng.uniform(0.6, 0.95) / np.max(np.abs(np.linalg.eigvals(A)))
        s = np.linalg.svd(A, compute_uv=False)
        if s[-1] > 1e-3 * s[0]:
            break
    B = rng.normal(size=(n, m))
    q = rng.uniform(0.5, 5.0, n + m)
    q[-1] = 1.0
    x0 = 2.0 * rng.normal(size=n)
    flat = {'system.n': n, 'system.m': m, 'system.A': A.ravel().tolist(),
            'system.B': B.ravel().tolist(), 'normalization.index': n + m - 1,
            'demo.q_true': q.tolist(), 'demo.x0': x0.tolist(), 'demo.steps': steps}
    return flat, x0


def linear_system(name: str, title: str, problem: Problem, x0: np.ndarray,
                  steps: int) -> System:
    model = problem.linear
    assert model is not None
    q = problem.demo().q_true
    xs, us = simulate_lqr(model, dlqr_gain(model, q), x0, steps + 1, problem.box)
    return System(name, title, problem, q, xs, us[:steps])


def systems() -> list[System]:
    sim1 = load_problem(config_path('sim1'))
    sim2 = load_problem(config_path('sim2'))
    flat, x0 = random_system()
    rand = problem_from_params(flat)
    out = [linear_system('sim1', 'sim 1, x0 = [1, 1, 1], 50 pairs', sim1,
                         np.array([1.0, 1.0, 1.0]), 50),
           linear_system('sim1_b', 'sim 1, x0 = [-2, 0.5, 1.5], 50 pairs', sim1,
                         np.array([-2.0, 0.5, 1.5]), 50),
           linear_system('sim2', 'sim 2 (singular A, u_min active on 16-34), 50 pairs', sim2,
                         sim2.demo().x0, 50),
           linear_system('random4', 'random stable n = 4, m = 2 (seed 4), 60 pairs', rand, x0,
                         60)]
    pend = problem_from_params({'system.model': 'sioc_core.examples:pendulum',
                                'system.params.dt': 0.05, 'normalization.index': 2})
    q = np.array([2.0, 0.5, 1.0])
    model = pendulum()
    xs, us = optimal_trajectory(model, q, np.array([1.5, 0.0]), 50)
    xs_all = np.vstack((xs, model.f(xs[-1], us[-1])))
    out.append(System('pendulum', 'pendulum (nonlinear), x0 = [1.5, 0], 50 pairs', pend, q,
                      xs_all, us))
    return out


# ----------------------------------------------------------------------------- methods
def make_online(name: str, system: System, sx: np.ndarray, su: np.ndarray) -> Any:
    """A fresh online estimator ``name`` (``SiocError`` when it refuses the problem)."""
    p = system.problem
    if name == 'robust_f1':
        return RobustSIOC(p.model, p.normalization, p.box, forgetting=1.0)
    if name in KNOWN:
        return p.estimator(name)
    params = dict(p.params)
    if 'noise.state_std' in KEYS:  # the noise model, for an estimator that reads it
        params['noise.state_std'] = np.asarray(sx, dtype=float)
        params['noise.control_std'] = np.asarray(su, dtype=float)
        params['noise.scale'] = 'given'
    return REGISTRY[name].from_params(p.model, p.normalization, p.box, params)


@dataclass
class Run:
    """One method on one noisy run."""

    error: float | None  # of the final published estimate; None: nothing published
    covered: list[bool]  # per free weight, when the method publishes std
    us_per_pair: list[float]


def run_online(est: Any, xs: np.ndarray, us: np.ndarray, q: np.ndarray,
               known: int | None) -> Run:
    clock = time.perf_counter_ns
    times = []
    rec = None
    for x, u in zip(xs, us, strict=True):
        t0 = clock()
        rec = est.update(x, u)
        times.append((clock() - t0) * 1e-3)
    weights = None if rec is None else rec.weights
    if weights is None or not np.all(np.isfinite(weights)):
        return Run(None, [], times)
    w = np.asarray(weights, dtype=float)
    covered: list[bool] = []
    std = getattr(rec, 'std', None)
    if std is not None:
        s = np.asarray(std, dtype=float)
        covered = [bool(abs(w[i] - q[i]) <= 1.96 * s[i]) for i in range(q.shape[0])
                   if i != known]
    return Run(float(np.linalg.norm(w - q) / np.linalg.norm(q)), covered, times)


def run_ml(system: System, xs: np.ndarray, us: np.ndarray, sx: np.ndarray,
           su: np.ndarray) -> Run:
    p = system.problem
    t0 = time.perf_counter()
    robust = RobustSIOC(p.model, p.normalization, p.box, forgetting=1.0)
    start = next((r.weights for r in reversed(robust.batch(xs, us))
                  if r.weights is not None), None)
    fit = fit_output_error(p.model, xs, us, sx, su, p.normalization, p.box, q0=start)
    seconds = time.perf_counter() - t0
    known = p.normalization.index
    q = system.q
    covered = [bool(abs(fit.q[i] - q[i]) <= 1.96 * fit.std[i]) for i in range(q.shape[0])
               if i != known]
    return Run(float(np.linalg.norm(fit.q - q) / np.linalg.norm(q)), covered,
               [1e6 * seconds / xs.shape[0]])


# ----------------------------------------------------------------------------- the run
def floor(system: System, sigma: float) -> dict[str, Any]:
    """CRB of the clean run at σ: PMP (and LQR for linear systems), efficient quantiles."""
    p = system.problem
    K = system.us.shape[0]
    sx, su = crb.relative_noise(system.xs_all, system.us, sigma)
    xs = system.xs_all[:K]
    pmp = crb.crb_pmp(p.model, system.q, xs, system.us, sx, su, p.normalization, p.box)
    med, p90 = (float(v) for v in pmp.efficient_error())
    out = {'sigma_x': sx.tolist(), 'sigma_u': su.tolist(), 'pmp_rms': pmp.rms,
           'efficient_median': med, 'efficient_p90': p90, 'lqr_rms': None,
           'pmp_std': pmp.std.tolist()}
    if p.linear is not None:
        lqr = crb.crb_lqr(p.model, system.q, xs[0], K, sx, su, p.normalization, p.box)
        out['lqr_rms'] = lqr.rms
        out['lqr_std'] = lqr.std.tolist()
    return out


def case(system: System, sigma: float, seeds: int, names: tuple[str, ...]) -> dict[str, Any]:
    """Every method over ``seeds`` noisy copies of one system at σ."""
    K = system.us.shape[0]
    n, m = system.problem.model.n, system.problem.model.m
    sx, su = crb.relative_noise(system.xs_all, system.us, sigma)
    known = system.problem.normalization.index
    runs: dict[str, list[Run]] = {name: [] for name in names}
    refused: dict[str, str] = {}
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        xn = system.xs_all + rng.normal(size=(K + 1, n)) * sx  # states first (K + 1)
        un = system.us + rng.normal(size=(K, m)) * su  # then controls (K)
        xn = xn[:K]
        for name in names:
            if name in refused:
                continue
            if name == OFFLINE:
                if system.problem.linear is None:
                    refused[name] = 'the LQR model needs a linear system'
                    continue
                runs[name].append(run_ml(system, xn, un, sx, su))
                continue
            try:
                est = make_online(name, system, sx, su)
            except SiocError as exc:
                refused[name] = str(exc)
                continue
            try:
                runs[name].append(run_online(est, xn, un, system.q, known))
            except (SiocError, ValueError, np.linalg.LinAlgError) as exc:
                runs[name].append(Run(None, [], []))
                refused.setdefault(f'{name}:errors', str(exc))
    out: dict[str, Any] = {}
    for name in names:
        if name in refused and not runs[name]:
            out[name] = {'applicable': False, 'reason': refused[name]}
            continue
        errs = [r.error for r in runs[name] if r.error is not None]
        cover = [c for r in runs[name] for c in r.covered]
        times = [t for r in runs[name] for t in r.us_per_pair]
        out[name] = {
            'applicable': True, 'runs': len(runs[name]),
            'published': len(errs) / max(len(runs[name]), 1),
            'median': float(np.median(errs)) if errs else None,
            'p90': float(np.percentile(errs, 90)) if errs else None,
            'coverage': float(np.mean(cover)) if cover else None,
            'us_per_pair': float(np.median(times)) if times else None,
            'errors': [r.error for r in runs[name]],
        }
    return out


# ----------------------------------------------------------------------------- output
def g(v: float | None, digits: int = 2) -> str:
    if v is None:
        return '–'
    if not math.isfinite(v):
        return 'inf'
    if v == 0.0:
        return '0'
    return f'{v:.{digits}g}' if abs(v) >= 1e-3 else f'{v:.{digits - 1}e}'


def print_tables(results: dict[str, Any], names: tuple[str, ...]) -> None:
    print('\n### The floor (Cramér–Rao bound at the clean run)\n')
    print('| system | σ | PMP rms | LQR rms | efficient median | efficient p90 |')
    print('|---|---|---|---|---|---|')
    for sys_name, entry in results['systems'].items():
        for sigma_key, c in entry['cases'].items():
            f = c['floor']
            print(f"| {sys_name} | {sigma_key} | {g(f['pmp_rms'])} | {g(f['lqr_rms'])} | "
                  f"{g(f['efficient_median'])} | {g(f['efficient_p90'])} |")
    print('\n### Every method (median / p90 of the final error; ×eff: ratio to the efficient '
          'value of the PMP bound)\n')
    print('| system | σ | method | median | ×eff | p90 | ×eff | coverage 95 % | published | '
          'µs/pair |')
    print('|---|---|---|---|---|---|---|---|---|---|')
    for sys_name, entry in results['systems'].items():
        for sigma_key, c in entry['cases'].items():
            f = c['floor']
            for name in names:
                r = c['methods'][name]
                if not r.get('applicable'):
                    print(f'| {sys_name} | {sigma_key} | {name} | n/a | | | | | | |')
                    continue
                med, p90 = r['median'], r['p90']
                rm = None if med is None else med / f['efficient_median']
                rp = None if p90 is None else p90 / f['efficient_p90']
                print(f"| {sys_name} | {sigma_key} | {name} | {g(med)} | {g(rm)} | {g(p90)} | "
                      f"{g(rp)} | {g(r['coverage'], 3)} | {g(r['published'], 3)} | "
                      f"{g(r['us_per_pair'], 3)} |")


def git_commit() -> str:
    try:
        out = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], capture_output=True,
                             text=True, check=False, cwd=Path(__file__).resolve().parent)
        dirty = subprocess.run(['git', 'status', '--porcelain', '--untracked-files=no'],
                               capture_output=True, text=True, check=False,
                               cwd=Path(__file__).resolve().parent).stdout.strip()
    except OSError:
        return 'unknown'
    return out.stdout.strip() + (' (plus uncommitted changes)' if dirty else '')


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seeds', type=int, default=24,
                        help='noisy runs per system and σ (default 24; judge targets '
                             'with ≥ 96)')
    parser.add_argument('--quick', action='store_true', help='6 seeds')
    parser.add_argument('--json', metavar='OUT', help='write every number (and per-run errors)')
    args = parser.parse_args(argv)
    seeds = 6 if args.quick else args.seeds
    if seeds < 1:
        parser.error('--seeds must be 1 or more')
    t_start = time.perf_counter()
    extra = new_methods()
    names = (*ONLINE, OFFLINE, *extra)
    meta = {'command': ' '.join(['benchmarks/noise.py', *(argv if argv is not None
                                                        else sys.argv[1:])]),
            'date': time.strftime('%Y-%m-%d'), 'commit': git_commit(), 'seeds': seeds,
            'python': platform.python_version(), 'numpy': np.__version__,
            'scipy': scipy.__version__, 'methods': list(names)}
    results: dict[str, Any] = {'meta': meta, 'systems': {}}
    print(f"noise benchmark: {seeds} seeds, methods {', '.join(names)}"
          + ('' if extra else ' (no new noisy-data estimator in the registry)'))
    for system in systems():
        entry: dict[str, Any] = {'title': system.title, 'q': system.q.tolist(), 'cases': {}}
        for sigma in SIGMAS:
            t0 = time.perf_counter()
            c = {'floor': floor(system, sigma), 'methods': case(system, sigma, seeds, names)}
            entry['cases'][f'{sigma:g}'] = c
            print(f'  {system.name} σ={sigma:g}: {time.perf_counter() - t0:.1f} s',
                  file=sys.stderr)
        results['systems'][system.name] = entry
    meta['seconds'] = time.perf_counter() - t_start
    print(f"\n{meta['date']}, commit {meta['commit']}, python {meta['python']}, numpy "
          f"{meta['numpy']}, scipy {meta['scipy']}; {meta['seconds']:.0f} s")
    for name, entry in results['systems'].items():
        print(f'- {name}: {entry["title"]}, q = {entry["q"]}')
    print_tables(results, names)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1) + '\n', encoding='utf-8')
        print(f'\nwrote {args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
