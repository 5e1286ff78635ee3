"""Every estimator on noisy data, against the Cramér–Rao floor, in one run.

Usage::

    .venv/bin/python benchmarks/noise.py [--seeds 96] [--quick] [--json OUT]
                                         [--methods noisy,rows,...] [--systems sim1,...]
    .venv/bin/python benchmarks/noise.py --family [b1_gap,b3_cont,...] [--seeds 96]
                                         [--long-seeds 24] [--json OUT]

``--family``: instead of the table below, ``noisy`` on the issue-18 family
(``benchmarks/families.py``: n 5-8, m 2-3, lightly damped modes, inputs of unequal scale,
a state or a control weight known, LQR episodes of 40 pairs, the noise set per seed by the
Cramér–Rao bound); its cases and columns are ``benchmarks/family_bench.py``'s.

Systems (clean data, then noise):

- ``sim1``: config/sim1.yaml, x0 = [1, 1, 1], 50 pairs (clipped ``control.dlqr`` loop);
- ``sim1_b``: the same system from x0 = [-2, 0.5, 1.5];
- ``sim2``: config/sim2.yaml as shipped (rank-2 A, u_min = -0.2 active on steps 16-34);
- ``random4``: one random stable n = 4, m = 2 system (:func:`random_system`, seed 4), 60
  pairs: a single draw;
- ``random``: the family: seed ``s`` runs on its own random stable n = 4, m = 2 system
  (:func:`random_system` with seed ``s``, 60 pairs), as ``benchmarks/noisy_quick.py``;
- ``pendulum``: ``sioc_core.examples.pendulum`` (dt = 0.05), q = [2, 0.5, 1],
  x0 = [1.5, 0], 50 pairs of the finite-horizon optimum (``optimal_trajectory``).

Noise (the project's convention): Gaussian, std σ × the per-coordinate std of the
clean trajectory over its ``K + 1`` states (``x.std(axis=0)``) and ``K`` controls; per seed
``rng = numpy.random.default_rng(seed)`` draws the state noise ``(K + 1, n)`` first, then
the control noise ``(K, m)``; the estimators see the first ``K`` noisy states and the
``K`` noisy controls. Seeds ``0 … seeds-1``; every method gets the same noisy pairs.

Methods: ``noisy`` (:class:`sioc_core.noisy.NoisyPMP`, the default with a noise section; it
gets each case's absolute noise stds as ``noise.state_std`` / ``noise.control_std``,
``noise.scale: given``), ``output_error_ml`` (linear systems: the LQR-model maximum
likelihood, :func:`sioc_core.output_error.fit_output_error`, offline: one fit on the whole
run, starts ``robust_f1``'s estimate, the flat start and 4 random), ``rows`` (the default
without noise), ``robust`` (as shipped: window 20), ``robust_f1`` (forgetting 1.0),
``batch`` (as shipped: W = 20), ``jin2021``, ``molloy2020`` (where ``∂f/∂x`` is
invertible), and any other estimator in the registry (hook: :data:`EXTRA_METHODS`).

Columns, per system, σ and method: median and p90 over the runs that published of the
final estimate's relative error ``‖q̂ − q‖/‖q‖`` (the latest published estimate after the
last pair), each also as a ratio to an efficient estimator's (``e ~ N(0, C_q)``, C_q the
PMP-model Cramér–Rao bound at the clean data; for the ``random`` family the draws of every
seed's system pooled); coverage of ``q̂ ± 1.96·std`` over the free weights (methods that
publish a std: ``noisy`` and the ML's Gauss–Newton covariance); the fraction of runs that
published; µs per pair, median and mean (online: over every ``update`` of every run;
offline: the fit's time / K per run). Then the targets of the noisy-data estimator (on
sim 1, both x0, and the random family, σ ≤ 1e-3). BLAS pinned to one thread.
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
from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import family_bench  # noqa: E402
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
from sioc_core.simulate import (  # noqa: E402
    dlqr_gain,
    optimal_trajectory,
    simulate_lqr,
)
from sioc_core.simulate import random_system as random_model  # noqa: E402

SIGMAS = (1e-4, 1e-3, 1e-2)
SYSTEMS = ('sim1', 'sim1_b', 'sim2', 'random4', 'random', 'pendulum')
KNOWN = ('rows', 'paper', 'robust', 'molloy2020', 'jin2021', 'batch', 'noisy')
ONLINE = ('noisy', 'rows', 'robust', 'robust_f1', 'batch', 'jin2021', 'molloy2020')
OFFLINE = 'output_error_ml'
#: Hook: registry names to run besides the known ones (one line for the lead).
EXTRA_METHODS: tuple[str, ...] = ()
#: The targets of the noisy-data estimator (issue 10 §7): cases, σ and the limits.
TARGET_METHOD = 'noisy'
TARGET_SYSTEMS = ('sim1', 'sim1_b', 'random')
TARGET_SIGMAS = ('0.0001', '0.001')
TARGET_RATIO = 1.25
TARGET_COVERAGE = (0.90, 0.98)
TARGET_US = 300.0
#: Draws of ``e ~ N(0, C_q)`` for the efficient quantiles (per system, or over a family).
EFFICIENT_DRAWS = 200_000


def all_methods() -> tuple[str, ...]:
    """The table's methods: the known ones, the ML, and any other registry method."""
    others = [name for name in REGISTRY if name not in KNOWN]
    return tuple(dict.fromkeys([*ONLINE[:1], OFFLINE, *ONLINE[1:], *others,
                                *EXTRA_METHODS]))


# ----------------------------------------------------------------------------- systems
@dataclass
class Clean:
    """One clean run: ``K + 1`` states, ``K`` controls, and its problem."""

    problem: Problem
    q: np.ndarray
    xs_all: np.ndarray  # (K + 1, n)
    us: np.ndarray  # (K, m)


@dataclass
class System:
    """A case of the table: one clean run for every seed, or a family (one per seed)."""

    name: str
    title: str
    runs: list[Clean] = field(default_factory=list)

    def clean(self, seed: int) -> Clean:
        return self.runs[seed % len(self.runs)]

    @property
    def family(self) -> bool:
        return len(self.runs) > 1


def random_system(seed: int = 4, n: int = 4, m: int = 2,
                  steps: int = 60) -> tuple[dict[str, Any], np.ndarray]:
    """Problem parameters of :func:`sioc_core.simulate.random_system` and its x0.

    Diagonal features; ``σ_min(A) > 10⁻³ σ_max(A)`` keeps it invertible enough for
    ``molloy2020``.
    """
    model, q, x0 = random_model(seed, n, m)
    A, B = model.A, model.B
    flat = {'system.n': n, 'system.m': m, 'system.A': A.ravel().tolist(),
            'system.B': B.ravel().tolist(), 'normalization.index': n + m - 1,
            'demo.q_true': q.tolist(), 'demo.x0': x0.tolist(), 'demo.steps': steps}
    return flat, x0


def linear_run(problem: Problem, x0: np.ndarray, steps: int) -> Clean:
    model = problem.linear
    assert model is not None
    q = problem.demo().q_true
    xs, us = simulate_lqr(model, dlqr_gain(model, q), x0, steps + 1, problem.box)
    return Clean(problem, q, xs, us[:steps])


def pendulum_run() -> Clean:
    pend = problem_from_params({'system.model': 'sioc_core.examples:pendulum',
                                'system.params.dt': 0.05, 'normalization.index': 2})
    q = np.array([2.0, 0.5, 1.0])
    model = pendulum()
    xs, us = optimal_trajectory(model, q, np.array([1.5, 0.0]), 50)
    xs_all = np.vstack((xs, model.f(xs[-1], us[-1])))
    return Clean(pend, q, xs_all, us)


def systems(seeds: int, names: tuple[str, ...] = SYSTEMS) -> list[System]:
    """The cases (``random`` holds ``seeds`` systems, one per seed)."""
    out: list[System] = []
    for name in names:
        if name in ('sim1', 'sim1_b'):
            x0 = np.array([1.0, 1.0, 1.0] if name == 'sim1' else [-2.0, 0.5, 1.5])
            run = linear_run(load_problem(config_path('sim1')), x0, 50)
            out.append(System(name, f'sim 1, x0 = {x0.tolist()}, 50 pairs', [run]))
        elif name == 'sim2':
            sim2 = load_problem(config_path('sim2'))
            out.append(System(name, 'sim 2 (singular A, u_min active on 16-34), 50 pairs',
                              [linear_run(sim2, sim2.demo().x0, 50)]))
        elif name == 'random4':
            flat, x0 = random_system()
            out.append(System(name, 'random stable n = 4, m = 2 (seed 4), 60 pairs',
                              [linear_run(problem_from_params(flat), x0, 60)]))
        elif name == 'random':
            runs = []
            for seed in range(seeds):
                flat, x0 = random_system(seed)
                runs.append(linear_run(problem_from_params(flat), x0, 60))
            out.append(System(name, f'random stable n = 4, m = 2, a new system per seed '
                                    f'(random_system(seed), seeds 0-{seeds - 1}), 60 pairs',
                              runs))
        elif name == 'pendulum':
            out.append(System(name, 'pendulum (nonlinear), x0 = [1.5, 0], 50 pairs',
                              [pendulum_run()]))
        else:
            msg = f'unknown system {name!r}; expected one of {", ".join(SYSTEMS)}'
            raise SystemExit(msg)
    return out


# ----------------------------------------------------------------------------- methods
def make_online(name: str, clean: Clean, sx: np.ndarray, su: np.ndarray) -> Any:
    """A fresh online estimator ``name`` (``SiocError`` when it refuses the problem).

    ``noisy`` (and any estimator that reads a noise model) gets the case's absolute stds.
    """
    p = clean.problem
    if name == 'robust_f1':
        return RobustSIOC(p.model, p.normalization, p.box, forgetting=1.0)
    if name in KNOWN and name != 'noisy':
        return p.estimator(name)
    params = {**p.params, 'estimator.method': name,
              'noise.state_std': np.asarray(sx, dtype=float),
              'noise.control_std': np.asarray(su, dtype=float), 'noise.scale': 'given'}
    est = REGISTRY[name].from_params(p.model, p.normalization, p.box, params)
    for attr, want in (('sigma_x', sx), ('sigma_u', su)):
        got = getattr(est, attr, None)
        if got is not None and not np.array_equal(np.asarray(got), want):
            msg = f'{name}: {attr} {got} is not the case noise {want}'
            raise RuntimeError(msg)
    return est


@dataclass
class Run:
    """One method on one noisy run."""

    error: float | None  # of the final published estimate; None: nothing published
    covered: list[bool]  # per free weight, when the method publishes std
    us_per_pair: list[float]
    cpu_us: list[float] = field(default_factory=list)  # thread CPU time per update
    weights: list[float] | None = None
    std: list[float] | None = None
    refused: str | None = None  # the method does not apply (n/a)
    failed: str | None = None  # it raised during the run (counts as not published)


def run_online(est: Any, xs: np.ndarray, us: np.ndarray, q: np.ndarray,
               known: int | None) -> Run:
    clock, cpu = time.perf_counter_ns, time.thread_time_ns
    times, cpu_times = [], []
    rec = None
    for x, u in zip(xs, us, strict=True):
        c0 = cpu()
        t0 = clock()
        rec = est.update(x, u)
        times.append((clock() - t0) * 1e-3)
        cpu_times.append((cpu() - c0) * 1e-3)
    weights = None if rec is None else rec.weights
    if weights is None or not np.all(np.isfinite(weights)):
        return Run(None, [], times, cpu_times)
    w = np.asarray(weights, dtype=float)
    covered: list[bool] = []
    std = getattr(rec, 'std', None)
    if std is not None:
        s = np.asarray(std, dtype=float)
        covered = [bool(abs(w[i] - q[i]) <= 1.96 * s[i]) for i in range(q.shape[0])
                   if i != known]
    return Run(float(np.linalg.norm(w - q) / np.linalg.norm(q)), covered, times, cpu_times,
               w.tolist(), None if std is None else np.asarray(std, dtype=float).tolist())


def run_ml(clean: Clean, xs: np.ndarray, us: np.ndarray, sx: np.ndarray,
           su: np.ndarray) -> Run:
    p = clean.problem
    c0 = time.thread_time()
    t0 = time.perf_counter()
    robust = RobustSIOC(p.model, p.normalization, p.box, forgetting=1.0)
    start = next((r.weights for r in reversed(robust.batch(xs, us))
                  if r.weights is not None), None)
    fit = fit_output_error(p.model, xs, us, sx, su, p.normalization, p.box, q0=start)
    seconds = time.perf_counter() - t0
    cpu_seconds = time.thread_time() - c0
    known = p.normalization.index
    q = clean.q
    covered = [bool(abs(fit.q[i] - q[i]) <= 1.96 * fit.std[i]) for i in range(q.shape[0])
               if i != known]
    return Run(float(np.linalg.norm(fit.q - q) / np.linalg.norm(q)), covered,
               [1e6 * seconds / xs.shape[0]], [1e6 * cpu_seconds / xs.shape[0]],
               fit.q.tolist(), fit.std.tolist())


def one_method(name: str, clean: Clean, xn: np.ndarray, un: np.ndarray, sx: np.ndarray,
               su: np.ndarray) -> Run:
    """``name`` on one noisy run (``refused`` set when it does not apply)."""
    if name == OFFLINE:
        if clean.problem.linear is None:
            return Run(None, [], [], refused='the LQR model needs a linear system')
        return run_ml(clean, xn, un, sx, su)
    try:
        est = make_online(name, clean, sx, su)
    except SiocError as exc:
        return Run(None, [], [], refused=str(exc))
    try:
        return run_online(est, xn, un, clean.q, clean.problem.normalization.index)
    except (SiocError, ValueError, np.linalg.LinAlgError) as exc:
        return Run(None, [], [], failed=f'{type(exc).__name__}: {exc}')


# ----------------------------------------------------------------------------- the run
def efficient_quantiles(bounds: list[crb.CramerRaoBound], draws: int = EFFICIENT_DRAWS,
                        seed: int = 0) -> tuple[float, float]:
    """Median and p90 of ``‖e‖/‖q‖``, ``e ~ N(0, C_q)``, the bounds' draws pooled.

    One bound: :func:`sioc_core.crb.efficient_error` (the same draws). Several (a family
    of systems, one per seed): ``draws / len(bounds)`` from each, pooled — the quantiles of
    an efficient estimator's error over the family.
    """
    if len(bounds) == 1:
        med, p90 = (float(v) for v in bounds[0].efficient_error(samples=draws, seed=seed))
        return med, p90
    rng = np.random.default_rng(seed)
    each = max(draws // len(bounds), 1)
    pooled = []
    for b in bounds:
        if b.unidentified.shape[1] or not np.all(np.isfinite(b.covariance)):
            pooled.append(np.full(each, np.inf))
            continue
        w, V = np.linalg.eigh(0.5 * (b.covariance + b.covariance.T))
        root = V * np.sqrt(np.clip(w, 0.0, None))
        z = rng.standard_normal((each, w.shape[0]))
        pooled.append(np.linalg.norm(z @ root.T, axis=1) / float(np.linalg.norm(b.q)))
    med, p90 = np.quantile(np.concatenate(pooled), [0.5, 0.9])
    return float(med), float(p90)


def floor(system: System, sigma: float) -> dict[str, Any]:
    """CRB of the clean run(s) at σ: PMP (and LQR for linear systems), efficient quantiles.

    For a family the rms columns are the median over its systems.
    """
    pmps, lqrs, sxs, sus = [], [], [], []
    for clean in system.runs:
        p = clean.problem
        K = clean.us.shape[0]
        sx, su = crb.relative_noise(clean.xs_all, clean.us, sigma)
        xs = clean.xs_all[:K]
        pmps.append(crb.crb_pmp(p.model, clean.q, xs, clean.us, sx, su, p.normalization,
                                p.box))
        if p.linear is not None:
            lqrs.append(crb.crb_lqr(p.model, clean.q, xs[0], K, sx, su, p.normalization,
                                    p.box))
        sxs.append(sx.tolist())
        sus.append(su.tolist())
    med, p90 = efficient_quantiles(pmps)
    out: dict[str, Any] = {
        'pmp_rms': float(np.median([b.rms for b in pmps])),
        'lqr_rms': float(np.median([b.rms for b in lqrs])) if lqrs else None,
        'efficient_median': med, 'efficient_p90': p90}
    if system.family:
        out['pmp_rms_range'] = [float(min(b.rms for b in pmps)),
                                float(max(b.rms for b in pmps))]
    else:
        out.update(sigma_x=sxs[0], sigma_u=sus[0], pmp_std=pmps[0].std.tolist())
        if lqrs:
            out['lqr_std'] = lqrs[0].std.tolist()
    return out


def summary(runs: list[Run]) -> dict[str, Any]:
    """The table's cells of one method over the runs of a case."""
    applied = [r for r in runs if r.refused is None]
    if not applied:
        return {'applicable': False, 'reason': runs[0].refused if runs else 'no runs'}
    errs = [r.error for r in applied if r.error is not None]
    cover = [c for r in applied for c in r.covered]
    times = [t for r in applied for t in r.us_per_pair]
    cpu = [t for r in applied for t in r.cpu_us]
    return {
        'applicable': True, 'runs': len(applied), 'refused': len(runs) - len(applied),
        'failed': sorted({r.failed for r in applied if r.failed is not None}),
        'published': len(errs) / len(applied),
        'median': float(np.median(errs)) if errs else None,
        'p90': float(np.percentile(errs, 90)) if errs else None,
        'coverage': float(np.mean(cover)) if cover else None,
        'intervals': len(cover),
        'us_median': float(np.median(times)) if times else None,
        'us_mean': float(np.mean(times)) if times else None,
        'cpu_us_median': float(np.median(cpu)) if cpu else None,
        'cpu_us_mean': float(np.mean(cpu)) if cpu else None,
        'errors': [r.error for r in runs],
        'weights': [r.weights for r in runs],
        'std': [r.std for r in runs],
    }


def case(system: System, sigma: float, seeds: int, names: tuple[str, ...]) -> dict[str, Any]:
    """Every method over ``seeds`` noisy copies of one system at σ."""
    runs: dict[str, list[Run]] = {name: [] for name in names}
    refused: set[str] = set()  # a fixed system a method refuses: not tried again
    for seed in range(seeds):
        clean = system.clean(seed)
        K = clean.us.shape[0]
        n, m = clean.problem.model.n, clean.problem.model.m
        sx, su = crb.relative_noise(clean.xs_all, clean.us, sigma)
        rng = np.random.default_rng(seed)
        xn = clean.xs_all + rng.normal(size=(K + 1, n)) * sx  # states first (K + 1)
        un = clean.us + rng.normal(size=(K, m)) * su  # then controls (K)
        xn = xn[:K]
        for name in names:
            if name in refused:
                continue
            r = one_method(name, clean, xn, un, sx, su)
            runs[name].append(r)
            if r.refused is not None and not system.family:
                refused.add(name)
    return {name: summary(runs[name]) for name in names}


# ----------------------------------------------------------------------------- output
def g(v: float | None, digits: int = 2) -> str:
    if v is None:
        return '–'
    if not math.isfinite(v):
        return 'inf'
    if v == 0.0:
        return '0'
    return f'{v:.{digits}g}' if abs(v) >= 1e-3 else f'{v:.{digits - 1}e}'


def ratios(r: dict[str, Any], f: dict[str, Any]) -> tuple[float | None, float | None]:
    med, p90 = r.get('median'), r.get('p90')
    rm = None if med is None else med / f['efficient_median']
    rp = None if p90 is None else p90 / f['efficient_p90']
    return rm, rp


def print_tables(results: dict[str, Any], names: tuple[str, ...]) -> None:
    print('\n### The floor (Cramér–Rao bound at the clean run)\n')
    print('| system | σ | PMP rms | LQR rms | efficient median | efficient p90 |')
    print('|---|---|---|---|---|---|')
    for sys_name, entry in results['systems'].items():
        for sigma_key, c in entry['cases'].items():
            f = c['floor']
            rms = g(f['pmp_rms'])
            if 'pmp_rms_range' in f:
                lo, hi = f['pmp_rms_range']
                rms = f'{rms} (median; {g(lo)}–{g(hi)})'
            print(f"| {sys_name} | {sigma_key} | {rms} | {g(f['lqr_rms'])} | "
                  f"{g(f['efficient_median'])} | {g(f['efficient_p90'])} |")
    print('\n### Every method (median / p90 of the final error; ×eff: ratio to the efficient '
          'value of the PMP bound)\n')
    print('| system | σ | method | median | ×eff | p90 | ×eff | coverage 95 % | published | '
          'µs/pair median | mean |')
    print('|---|---|---|---|---|---|---|---|---|---|---|')
    for sys_name, entry in results['systems'].items():
        for sigma_key, c in entry['cases'].items():
            f = c['floor']
            for name in names:
                r = c['methods'][name]
                if not r.get('applicable'):
                    print(f'| {sys_name} | {sigma_key} | {name} | n/a | | | | | | | |')
                    continue
                rm, rp = ratios(r, f)
                pub = g(r['published'], 3)
                if r['refused']:
                    pub += f" ({r['refused']} refused)"
                print(f"| {sys_name} | {sigma_key} | {name} | {g(r['median'])} | {g(rm, 3)} | "
                      f"{g(r['p90'])} | {g(rp, 3)} | {g(r['coverage'], 3)} | {pub} | "
                      f"{g(r['us_median'], 3)} | {g(r['us_mean'], 3)} |")


def targets(results: dict[str, Any]) -> list[dict[str, Any]]:
    """The target rows of :data:`TARGET_METHOD`, each limit checked."""
    rows = []
    lo, hi = TARGET_COVERAGE
    for sys_name in TARGET_SYSTEMS:
        entry = results['systems'].get(sys_name)
        if entry is None:
            continue
        for sigma_key in TARGET_SIGMAS:
            c = entry['cases'].get(sigma_key)
            if c is None or TARGET_METHOD not in c['methods']:
                continue
            r, f = c['methods'][TARGET_METHOD], c['floor']
            if not r.get('applicable'):
                continue
            rm, rp = ratios(r, f)
            cov = r['coverage']
            rows.append({
                'system': sys_name, 'sigma': sigma_key, 'runs': r['runs'],
                'published': r['published'], 'median': r['median'], 'ratio_median': rm,
                'p90': r['p90'], 'ratio_p90': rp, 'coverage': cov,
                'us_median': r['us_median'], 'us_mean': r['us_mean'],
                'cpu_us_median': r['cpu_us_median'], 'cpu_us_mean': r['cpu_us_mean'],
                'ok_median': rm is not None and rm <= TARGET_RATIO,
                'ok_p90': rp is not None and rp <= TARGET_RATIO,
                'ok_coverage': cov is not None and lo <= cov <= hi,
                'ok_us': (r['us_median'] is not None and r['us_median'] <= TARGET_US
                          if sys_name.startswith('sim1') else None)})
    return rows


def print_targets(rows: list[dict[str, Any]]) -> None:
    def mark(ok: bool | None) -> str:
        return '' if ok is None else ' ✓' if ok else ' ✗'

    lo, hi = TARGET_COVERAGE
    print(f'\n### Targets of `{TARGET_METHOD}` (✓: ×eff ≤ {TARGET_RATIO}, coverage in '
          f"[{lo}, {hi}], median µs/pair ≤ {TARGET_US:.0f} on sim 1, the paper's size)\n")
    print('| system | σ | runs | published | median (×eff) | p90 (×eff) | coverage 95 % | '
          'µs/pair median / mean | CPU µs/pair median / mean |')
    print('|---|---|---|---|---|---|---|---|---|')
    for t in rows:
        print(f"| {t['system']} | {t['sigma']} | {t['runs']} | {g(t['published'], 3)} | "
              f"{g(t['median'])} ({g(t['ratio_median'], 3)}{mark(t['ok_median'])}) | "
              f"{g(t['p90'])} ({g(t['ratio_p90'], 3)}{mark(t['ok_p90'])}) | "
              f"{g(t['coverage'], 3)}{mark(t['ok_coverage'])} | "
              f"{g(t['us_median'], 3)} / {g(t['us_mean'], 3)}{mark(t['ok_us'])} | "
              f"{g(t['cpu_us_median'], 3)} / {g(t['cpu_us_mean'], 3)} |")


def print_saved(path: Path) -> int:
    results = json.loads(path.read_text(encoding='utf-8'))
    meta = results['meta']
    print(f"{meta['command']}: {meta['date']}, commit {meta['commit']}, python "
          f"{meta['python']}, numpy {meta['numpy']}, scipy {meta['scipy']}; "
          f"{meta['seconds']:.0f} s")
    if 'family' in results:
        family_bench.print_family(results['family'])
        return 0
    print_tables(results, tuple(meta['methods']))
    if results.get('targets'):
        print_targets(results['targets'])
    return 0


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


def start_meta(seeds: int, argv: list[str] | None, **extra: Any) -> dict[str, Any]:
    """The run's metadata at its start: command, date, commit, versions, ``extra``, load."""
    return {'command': ' '.join(['benchmarks/noise.py', *(argv if argv is not None
                                                        else sys.argv[1:])]),
            'date': time.strftime('%Y-%m-%d'), 'commit': git_commit(), 'seeds': seeds,
            'python': platform.python_version(), 'numpy': np.__version__,
            'scipy': scipy.__version__, **extra, 'loadavg_start': list(os.getloadavg())}


def finish_meta(meta: dict[str, Any], t_start: float) -> None:
    """Add the run's seconds and final load to ``meta`` and print its summary line."""
    meta['seconds'] = time.perf_counter() - t_start
    meta['loadavg_end'] = list(os.getloadavg())
    print(f"\n{meta['date']}, commit {meta['commit']}, python {meta['python']}, numpy "
          f"{meta['numpy']}, scipy {meta['scipy']}; {meta['seconds']:.0f} s; load average "
          f"{meta['loadavg_start'][0]:.1f} at the start, {meta['loadavg_end'][0]:.1f} at the "
          f"end (2 cores)")


def family_main(args: argparse.Namespace, seeds: int, argv: list[str] | None) -> int:
    """``--family``: the issue-18 family's cases (:mod:`family_bench`), one table."""
    t_start = time.perf_counter()
    cases = tuple(args.family.split(','))
    meta = start_meta(seeds, argv, long_seeds=args.long_seeds)
    print(f'noise benchmark, issue-18 family: {seeds} seeds ({args.long_seeds} for the long '
          f"streams), cases {', '.join(cases)}")
    results = family_bench.run_family(cases, seeds, args.long_seeds)
    finish_meta(meta, t_start)
    family_bench.print_family(results)
    if args.json:
        Path(args.json).write_text(json.dumps({'meta': meta, 'family': results}, indent=1)
                                   + '\n', encoding='utf-8')
        print(f'\nwrote {args.json}')
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seeds', type=int, default=24,
                        help='noisy runs per system and σ (default 24; judge targets '
                             'with ≥ 96)')
    parser.add_argument('--quick', action='store_true', help='6 seeds')
    parser.add_argument('--methods', help='comma-separated subset of the methods')
    parser.add_argument('--systems', help=f'comma-separated subset of {",".join(SYSTEMS)}')
    parser.add_argument('--json', metavar='OUT', help='write every number (and per-run errors, '
                                                      'estimates and stds)')
    parser.add_argument('--family', nargs='?', const=','.join(family_bench.DEFAULT_CASES),
                        metavar='CASES',
                        help='run the issue-18 family instead (benchmarks/families.py): '
                             'comma-separated cases of ' + ','.join(family_bench.CASES)
                             + ' (default all but long10k)')
    parser.add_argument('--long-seeds', type=int, default=8,
                        help="seeds of the family's long streams (default 8)")
    parser.add_argument('--print', metavar='JSON', dest='saved',
                        help='print the tables of a run saved with --json (no new run)')
    args = parser.parse_args(argv)
    if args.saved:
        return print_saved(Path(args.saved))
    seeds = 6 if args.quick else args.seeds
    if seeds < 1:
        parser.error('--seeds must be 1 or more')
    if args.family:
        return family_main(args, seeds, argv)
    names = all_methods()
    if args.methods:
        wanted = tuple(args.methods.split(','))
        unknown = [w for w in wanted if w not in names]
        if unknown:
            parser.error(f'unknown methods {unknown}; expected some of {", ".join(names)}')
        names = tuple(n for n in names if n in wanted)
    sys_names = tuple(args.systems.split(',')) if args.systems else SYSTEMS
    t_start = time.perf_counter()
    meta = start_meta(seeds, argv, methods=list(names))
    results: dict[str, Any] = {'meta': meta, 'systems': {}}
    print(f"noise benchmark: {seeds} seeds, methods {', '.join(names)}")
    for system in systems(seeds, sys_names):
        entry: dict[str, Any] = {'title': system.title, 'cases': {}}
        if not system.family:
            entry['q'] = system.runs[0].q.tolist()
        for sigma in SIGMAS:
            t0 = time.perf_counter()
            c = {'floor': floor(system, sigma), 'methods': case(system, sigma, seeds, names)}
            entry['cases'][f'{sigma:g}'] = c
            print(f'  {system.name} σ={sigma:g}: {time.perf_counter() - t0:.1f} s',
                  file=sys.stderr, flush=True)
        results['systems'][system.name] = entry
    finish_meta(meta, t_start)
    for name, entry in results['systems'].items():
        q = f", q = {entry['q']}" if 'q' in entry else ''
        print(f'- {name}: {entry["title"]}{q}')
    print_tables(results, names)
    results['targets'] = targets(results)
    if results['targets']:
        print_targets(results['targets'])
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1) + '\n', encoding='utf-8')
        print(f'\nwrote {args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
