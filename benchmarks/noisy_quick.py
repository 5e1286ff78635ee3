"""The noisy-data estimator (``sioc_core.noisy.NoisyPMP``) against its floor, in one run.

Usage::

    .venv/bin/python benchmarks/noisy_quick.py [--seeds 96] [--quick] [--json OUT]
                                               [--only accuracy,timing,rss,change]

Sections:

- ``accuracy``: ``sim1`` (config/sim1.yaml, x0 = [1, 1, 1], 50 pairs), ``sim1_b`` (x0 =
  [-2, 0.5, 1.5]), ``random`` (a new random stable n = 4, m = 2 system per seed, as
  ``sioc_core.simulate.random_system(seed)``, 60 pairs), and for information
  ``sim2`` (the shipped x0: u_min active on steps 16-34) and ``pendulum`` (finite-horizon
  optimum from x0 = [1.5, 0], 50 pairs); σ ∈ {1e-4, 1e-3}. Noise as ``noise.py``: std
  σ × the per-coordinate std of the clean trajectory (K + 1 states, K controls),
  ``default_rng(seed)`` draws the states' noise first. Columns:
  median and p90 of the final ``‖q̂ − q‖/‖q‖`` and their ratios to an efficient
  estimator's (``e ~ N(0, C_q)``, ``C_q`` the PMP-model Cramér–Rao bound of each run's
  clean data, :func:`sioc_core.crb.crb_pmp`; 4000 draws per run, pooled over the runs),
  the coverage of ``q̂ ± 1.96·std`` over the free weights, runs certified and certified
  with an error above 0.1, µs per pair (median and mean over every update), re-filters
  per pair.
- ``timing``: µs per update (median, mean, p90) on LQR episodes with re-excitation (new
  x0 every 40 pairs, σ = 1e-3) for n = 3 (sim 1), and random stable systems n = 20 and
  50 (m = 2): 2000 pairs (n = 3, 20), 400 (n = 50).
- ``rss``: resident memory after 10³, 10⁴ and 10⁵ pairs of one estimator on sim 1
  episodes (σ = 1e-3), with the change test on.
- ``change``: sim 1 at σ = 1e-3 with ``q`` switching from ``q_a = [1, 4, 2, 3, 1]`` to
  ``q_b = [3, 1, 1, 1, 1]`` at pair 50 (the state re-excited to x0 = [1, -1, 1] there:
  the controller changes its objective at a new motion), 100 pairs: the pair of the
  alarm, the restart point, the final error and its ratio to the CRB rms of the post-change
  pairs; and false alarms on the constant-``q`` runs of the ``accuracy`` section (pairs
  tested, alarms).
- ``highdim``: n = 20, m = 2 (``random_system(1020 + s)``), 240 pairs of LQR episodes
  (new x0 every 40 pairs), σ ∈ {1e-4, 1e-3}, min(seeds, 16) streams: the final error,
  the streams within 0.1, the change alarms (all false: q is constant), certified.

BLAS pinned to one thread. Every number in the table comes from the same run.
"""

from __future__ import annotations

import os

for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import bench_core  # noqa: E402
import numpy as np  # noqa: E402
import scipy  # noqa: E402

from sioc_core import crb  # noqa: E402
from sioc_core.active import active_steps  # noqa: E402
from sioc_core.constraints import Box, Normalization  # noqa: E402
from sioc_core.examples import pendulum  # noqa: E402
from sioc_core.models import LinearModel, Model  # noqa: E402
from sioc_core.noisy import NoisyPMP  # noqa: E402
from sioc_core.paper import config_path  # noqa: E402
from sioc_core.problem import load_problem  # noqa: E402
from sioc_core.simulate import (  # noqa: E402
    dlqr_gain,
    optimal_trajectory,
    random_system,
    simulate_lqr,
)

SIGMAS = (1e-4, 1e-3)
TARGET_CASES = ('sim1', 'sim1_b', 'random')


@dataclass
class Case:
    """One clean run: its problem pieces, ``K + 1`` states and ``K`` controls."""

    name: str
    model: Model
    normalization: Normalization
    box: Box | None
    q: np.ndarray
    xs_all: np.ndarray
    us: np.ndarray


def linear_case(name: str, model: LinearModel, q: np.ndarray, x0: np.ndarray, steps: int,
                box: Box | None = None) -> Case:
    xs, us = simulate_lqr(model, dlqr_gain(model, q), x0, steps + 1, box)
    return Case(name, model, Normalization(index=q.shape[0] - 1), box, q, xs, us[:steps])


def cases(name: str, seeds: int) -> list[Case]:
    """The clean runs of a case (one per seed for ``random``, else one)."""
    if name in ('sim1', 'sim1_b'):
        p = load_problem(config_path('sim1'))
        assert p.linear is not None
        x0 = np.array([1.0, 1.0, 1.0] if name == 'sim1' else [-2.0, 0.5, 1.5])
        return [linear_case(name, p.linear, p.demo().q_true, x0, 50)]
    if name == 'sim2':
        p = load_problem(config_path('sim2'))
        assert p.linear is not None
        return [linear_case(name, p.linear, p.demo().q_true, p.demo().x0, 50, p.box)]
    if name == 'random':
        out = []
        for seed in range(seeds):
            model, q, x0 = random_system(seed)
            out.append(linear_case(name, model, q, x0, 60))
        return out
    model = pendulum()
    q = np.array([2.0, 0.5, 1.0])
    xs, us = optimal_trajectory(model, q, np.array([1.5, 0.0]), 50)
    xs_all = np.vstack((xs, model.f(xs[-1], us[-1])))
    return [Case('pendulum', model, Normalization(index=2), None, q, xs_all, us)]


def noisy(case: Case, sigma: float, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                        np.ndarray]:
    K = case.us.shape[0]
    sx, su = crb.relative_noise(case.xs_all, case.us, sigma)
    rng = np.random.default_rng(seed)
    xn = case.xs_all + rng.normal(size=case.xs_all.shape) * sx
    un = case.us + rng.normal(size=case.us.shape) * su
    return xn[:K], un, sx, su


def efficient_samples(case: Case, sigma: float, draws: int, rng: np.random.Generator
                      ) -> np.ndarray:
    """``‖e‖/‖q‖`` of ``draws`` samples ``e ~ N(0, C_q)`` (PMP-model CRB of the clean run)."""
    K = case.us.shape[0]
    sx, su = crb.relative_noise(case.xs_all, case.us, sigma)
    active = active_steps(case.us, case.box) if case.box is not None else None
    bound = crb.crb_pmp(case.model, case.q, case.xs_all[:K], case.us, sx, su,
                        case.normalization, case.box, active=active)
    w, V = np.linalg.eigh(0.5 * (bound.covariance + bound.covariance.T))
    e = rng.standard_normal((draws, w.shape[0])) * np.sqrt(np.clip(w, 0.0, None)) @ V.T
    return np.linalg.norm(e, axis=1) / np.linalg.norm(case.q)


class Counting(NoisyPMP):
    """NoisyPMP that counts its re-filters and change tests (for the table only).

    A re-filter is one Gauss–Newton pass over the window (``Window.relinearise``: the
    policy's, the smoothing before pairs leave the window, a rebuild of the prior, the
    mode checks); a change test, an identified pair at which the test ran.
    """

    def reset(self) -> None:
        self.refilters = 0
        self.tested = 0
        self.alarms = 0
        super().reset()

    def _restart_segment(self) -> None:
        super()._restart_segment()
        window = self.window
        relinearise = window.relinearise

        def counted(z: np.ndarray, settled: bool) -> None:
            self.refilters += 1
            relinearise(z, settled)

        window.relinearise = counted  # type: ignore[method-assign]

    def _check_mode(self, fit: Any, change: int | None, e: Any) -> Any:
        settled_at = self._settled_at
        if settled_at is not None and self.k - settled_at >= self.tuning.min_segment:
            self.tested += 1  # the change test ran on this identified pair
        return super()._check_mode(fit, change, e)

    def _changed(self, label: int, action: Any, start: int) -> Any:
        self.alarms += 1
        return super()._changed(label, action, start)


def run(case: Case, xs: np.ndarray, us: np.ndarray, sx: np.ndarray, su: np.ndarray,
        times: list[float] | None = None) -> tuple[Counting, Any]:
    est = Counting(case.model, case.normalization, case.box, state_std=sx, control_std=su)
    clock = time.perf_counter_ns
    rec = None
    for x, u in zip(xs, us, strict=True):
        t0 = clock()
        rec = est.update(x, u)
        if times is not None:
            times.append((clock() - t0) * 1e-3)
    return est, rec


def accuracy(name: str, sigma: float, seeds: int) -> dict[str, Any]:
    runs = cases(name, seeds)
    rng = np.random.default_rng(12345)
    eff = np.concatenate([efficient_samples(c, sigma, 4000, rng) for c in runs])
    errs, cover, times = [], [], []
    certified = wrong = refilters = pairs = tested = alarms = 0
    for seed in range(seeds):
        case = runs[seed % len(runs)]
        xs, us, sx, su = noisy(case, sigma, seed)
        est, rec = run(case, xs, us, sx, su, times)
        refilters += est.refilters
        pairs += xs.shape[0]
        tested += est.tested
        alarms += est.alarms
        if rec is None or rec.weights is None:
            errs.append(np.inf)
            continue
        err = float(np.linalg.norm(rec.weights - case.q) / np.linalg.norm(case.q))
        errs.append(err)
        free = [i for i in range(case.q.shape[0]) if i != case.normalization.index]
        cover += [bool(abs(rec.weights[i] - case.q[i]) <= 1.96 * rec.std[i]) for i in free]
        certified += int(rec.certified)
        wrong += int(rec.certified and err > 0.1)
    e = np.array(errs)
    med, p90 = float(np.median(e)), float(np.percentile(e, 90))
    emed, ep90 = float(np.median(eff)), float(np.percentile(eff, 90))
    return {'case': name, 'sigma': sigma, 'seeds': seeds, 'median': med, 'p90': p90,
            'efficient_median': emed, 'efficient_p90': ep90, 'ratio_median': med / emed,
            'ratio_p90': p90 / ep90, 'coverage': float(np.mean(cover)) if cover else None,
            'published': float(np.mean(np.isfinite(e))), 'certified': certified,
            'certified_wrong': wrong, 'us_median': float(np.median(times)),
            'us_mean': float(np.mean(times)), 'refilters_per_pair': refilters / pairs,
            'change_tests': tested, 'false_alarms': alarms}


def episodes(model: LinearModel, q: np.ndarray, pairs: int, seed: int, sigma: float,
             length: int = 40) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                        np.ndarray]:
    """``bench_core.episodes`` (a hole between episodes), noise σ × the clean std."""
    rng = np.random.default_rng(seed)
    X, U, steps = bench_core.episodes(model, q, pairs, rng, length)
    sx, su = sigma * X.std(axis=0), sigma * U.std(axis=0)
    X = X + rng.normal(size=X.shape) * sx
    U = U + rng.normal(size=U.shape) * su
    return X, U, steps, sx, su


def timing() -> list[dict[str, Any]]:
    out = []
    p = load_problem(config_path('sim1'))
    assert p.linear is not None
    systems: list[tuple[str, LinearModel, np.ndarray, int]] = [
        ('n=3 (sim 1)', p.linear, p.demo().q_true, 2000)]
    for n, pairs in ((20, 2000), (50, 400)):
        model, q, _x0 = random_system(1000 + n, n=n, m=2)
        systems.append((f'n={n}, m=2', model, q, pairs))
    for title, model, q, pairs in systems:
        X, U, steps, sx, su = episodes(model, q, pairs, 7, 1e-3)
        est = Counting(model, Normalization(index=q.shape[0] - 1), state_std=sx,
                       control_std=su)
        clock, cpu = time.perf_counter_ns, time.thread_time_ns
        times, cpu_times = [], []
        last = None
        for x, u, k in zip(X, U, steps, strict=True):
            if last is not None and k != last + 1:
                est.break_sequence()
            c0 = cpu()
            t0 = clock()
            est.update(x, u, step=k)
            times.append((clock() - t0) * 1e-3)
            cpu_times.append((cpu() - c0) * 1e-3)
            last = k
        t, c = np.array(times), np.array(cpu_times)
        out.append({'system': title, 'n': model.n, 'm': model.m, 'n_f': model.n_f,
                    'pairs': pairs, 'us_median': float(np.median(t)),
                    'us_mean': float(t.mean()), 'us_p90': float(np.percentile(t, 90)),
                    'cpu_us_median': float(np.median(c)), 'cpu_us_mean': float(c.mean()),
                    'refilters_per_pair': est.refilters / pairs})
    return out


def rss_kib() -> int:
    with open('/proc/self/statm', encoding='ascii') as fh:
        return int(fh.read().split()[1]) * os.sysconf('SC_PAGE_SIZE') // 1024


def rss(total: int = 100_000) -> dict[str, Any]:
    p = load_problem(config_path('sim1'))
    assert p.linear is not None
    X, U, steps, sx, su = episodes(p.linear, p.demo().q_true, total, 3, 1e-3)
    est = NoisyPMP(p.linear, p.normalization, state_std=sx, control_std=su)
    marks = {}
    t0 = time.perf_counter()
    last = None
    restarts = 0
    for i, (x, u, k) in enumerate(zip(X, U, steps, strict=True)):
        if last is not None and k != last + 1:
            est.break_sequence()
        rec = est.update(x, u, step=k)
        restarts += int(rec.reason.startswith('change detected'))
        last = k
        if i + 1 in (1_000, 10_000, 100_000):
            marks[str(i + 1)] = rss_kib()
    return {'pairs': total, 'rss_kib': marks, 'seconds': time.perf_counter() - t0,
            'change_alarms': restarts}


def change(seeds: int) -> dict[str, Any]:
    p = load_problem(config_path('sim1'))
    model = p.linear
    assert model is not None
    qa = np.array([1.0, 4.0, 2.0, 3.0, 1.0])
    qb = np.array([3.0, 1.0, 1.0, 1.0, 1.0])
    xa, ua = simulate_lqr(model, dlqr_gain(model, qa), np.ones(3), 50)
    xb, ub = simulate_lqr(model, dlqr_gain(model, qb), np.array([1.0, -1.0, 1.0]), 51)
    xs_all = np.vstack((xa, xb))  # 101 states
    us = np.vstack((ua, ub[:50]))
    sx, su = crb.relative_noise(xs_all, us, 1e-3)
    bound = crb.crb_pmp(model, qb, xb[:50], ub[:50], sx, su, p.normalization)
    detected, starts, errs, ratios = [], [], [], []
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        xn = (xs_all + rng.normal(size=xs_all.shape) * sx)[:100]
        un = us + rng.normal(size=us.shape) * su
        est = NoisyPMP(model, p.normalization, state_std=sx, control_std=su)
        first = None
        start = None
        rec = None
        for k in range(100):
            rec = est.update(xn[k], un[k])
            if est.change is not None and first is None and k >= 50:
                first, start = k, est.change
        detected.append(first)
        starts.append(start)
        if rec is not None and rec.weights is not None:
            err = float(np.linalg.norm(rec.weights - qb) / np.linalg.norm(qb))
            errs.append(err)
            ratios.append(err / bound.rms)
        else:
            errs.append(np.inf)
    found = [d for d in detected if d is not None]
    return {'seeds': seeds, 'detected': len(found),
            'alarm_pair_median': float(np.median(found)) if found else None,
            'alarm_pair_max': max(found) if found else None,
            'restart_median': float(np.median([s for s in starts if s is not None]))
            if found else None,
            'final_error_median': float(np.median(errs)),
            'final_error_p90': float(np.percentile(errs, 90)),
            'post_change_crb_rms': bound.rms,
            'efficient_post_median': float(bound.efficient_error()[0]),
            'efficient_post_p90': float(bound.efficient_error()[1])}


def highdim(seeds: int, n: int = 20, pairs: int = 240) -> list[dict[str, Any]]:
    """Long streams of LQR episodes (40 pairs, new x0 each) on ``random_system(1000 + n + s)``."""
    out = []
    for sigma in SIGMAS:
        errs, alarms, certified, wrong = [], 0, 0, 0
        for s in range(seeds):
            model, q, _x0 = random_system(1000 + n + s, n=n, m=2)
            X, U, steps, sx, su = episodes(model, q, pairs, 7, sigma)
            est = Counting(model, Normalization(index=q.shape[0] - 1), state_std=sx,
                           control_std=su)
            rec, last = None, None
            for x, u, k in zip(X, U, steps, strict=True):
                if last is not None and k != last + 1:
                    est.break_sequence()
                rec, last = est.update(x, u, step=k), k
            alarms += est.alarms
            err = (np.inf if rec is None or rec.weights is None else
                   float(np.linalg.norm(rec.weights - q) / np.linalg.norm(q)))
            errs.append(err)
            certified += int(rec is not None and rec.certified)
            wrong += int(rec is not None and rec.certified and err > 0.1)
        e = np.array(errs)
        out.append({'n': n, 'sigma': sigma, 'seeds': seeds, 'pairs': pairs,
                    'median': float(np.median(e)), 'within_0.1': int((e < 0.1).sum()),
                    'alarms': alarms, 'certified': certified, 'certified_wrong': wrong})
    return out


def g(v: Any, digits: int = 3) -> str:
    if v is None:
        return '—'
    if isinstance(v, float):
        return f'{v:.{digits}g}'
    return str(v)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seeds', type=int, default=96)
    parser.add_argument('--quick', action='store_true', help='12 seeds, 10⁴ pairs of rss')
    parser.add_argument('--only', default='accuracy,timing,rss,change,highdim')
    parser.add_argument('--json', type=Path)
    args = parser.parse_args(argv)
    seeds = 12 if args.quick else args.seeds
    parts = set(args.only.split(','))
    commit = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], capture_output=True,
                            text=True, check=False).stdout.strip()
    out: dict[str, Any] = {'commit': commit, 'python': platform.python_version(),
                           'numpy': np.__version__, 'scipy': scipy.__version__,
                           'seeds': seeds, 'date': time.strftime('%Y-%m-%d'),
                           'loadavg_start': list(os.getloadavg())}
    print(f"noisy_quick: {seeds} seeds, commit {commit}, {out['date']}, python "
          f"{out['python']}, numpy {out['numpy']}, scipy {out['scipy']}, load average "
          f"{out['loadavg_start'][0]:.1f} (2 cores)")
    if 'accuracy' in parts:
        rows = []
        print('\n| case | σ | median (×eff) | p90 (×eff) | coverage | certified (wrong) | '
              'µs/pair med / mean | refilters/pair |')
        print('|---|---|---|---|---|---|---|---|')
        for name in (*TARGET_CASES, 'sim2', 'pendulum'):
            for sigma in SIGMAS:
                r = accuracy(name, sigma, seeds)
                rows.append(r)
                print(f"| {name} | {sigma:g} | {g(r['median'])} ({r['ratio_median']:.2f}) | "
                      f"{g(r['p90'])} ({r['ratio_p90']:.2f}) | {g(r['coverage'])} | "
                      f"{r['certified']} ({r['certified_wrong']}) | "
                      f"{r['us_median']:.0f} / {r['us_mean']:.0f} | "
                      f"{r['refilters_per_pair']:.2f} |", flush=True)
        out['accuracy'] = rows
    if 'highdim' in parts:
        rows = highdim(min(seeds, 16))
        print('\n| n | σ | streams × pairs | final error median | within 0.1 | change alarms | '
              'certified (wrong) |')
        print('|---|---|---|---|---|---|---|')
        for r in rows:
            print(f"| {r['n']} | {r['sigma']:g} | {r['seeds']} × {r['pairs']} | "
                  f"{g(r['median'])} | {r['within_0.1']} | {r['alarms']} | "
                  f"{r['certified']} ({r['certified_wrong']}) |", flush=True)
        out['highdim'] = rows
    if 'timing' in parts:
        rows = timing()
        print('\n| system | n_f | pairs | µs/update median | mean | p90 | CPU µs median / mean | '
              'refilters/pair |')
        print('|---|---|---|---|---|---|---|---|')
        for r in rows:
            print(f"| {r['system']} | {r['n_f']} | {r['pairs']} | {r['us_median']:.0f} | "
                  f"{r['us_mean']:.0f} | {r['us_p90']:.0f} | {r['cpu_us_median']:.0f} / "
                  f"{r['cpu_us_mean']:.0f} | {r['refilters_per_pair']:.3f} |")
        out['timing'] = rows
    if 'rss' in parts:
        r = rss(10_000 if args.quick else 100_000)
        print(f"\nRSS (KiB) after pairs: {r['rss_kib']}; {r['seconds']:.0f} s; "
              f"change alarms {r['change_alarms']}")
        out['rss'] = r
    if 'change' in parts:
        r = change(seeds)
        print(f"\nchange q_a→q_b at pair 50: detected {r['detected']}/{r['seeds']}, alarm at "
              f"pair {g(r['alarm_pair_median'])} (max {g(r['alarm_pair_max'])}), restart "
              f"from {g(r['restart_median'])}; final error median {g(r['final_error_median'])}"
              f" p90 {g(r['final_error_p90'])} (efficient on the post-change pairs: "
              f"{g(r['efficient_post_median'])} / {g(r['efficient_post_p90'])})")
        out['change'] = r
    out['loadavg_end'] = list(os.getloadavg())
    print(f"\nload average at the end {out['loadavg_end'][0]:.1f}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1), encoding='utf-8')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
