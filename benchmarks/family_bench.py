"""The noisy-data estimator on the issue-18 family (:mod:`families`): cases and tables.

Run through ``benchmarks/noise.py --family`` (see there). Cases (200 pairs = 5 LQR
episodes of 40 unless said otherwise; one system of the family per seed):

- ``b1_gap``, ``b3_gap``, ``b15_gap``: Gaussian noise set per seed so that the PMP bound's
  relative rms is 1 %, 3 %, 15 %; one step label missing between episodes;
- ``b1_cont``, ``b3_cont``, ``b15_cont``: the same pairs with continuous labels (as the
  demo publisher numbers them: only the state's jump marks a new episode);
- ``t3``, ``t3_est``: bound 3 %, gapped, Student-t noise (3 dof) of the same std; with
  ``noise.scale`` ``given`` and ``estimate``;
- ``x3``: bound 3 % at the true noise, the estimator told a third of it (gapped);
- ``switch``: bound 3 %, 6 episodes (gapped), the weights switch to a new draw
  (:func:`families.switched_weights`) at episode 3 (pair 120);
- ``long4k``, ``long10k``: 100 and 250 episodes (4,000 and 10,000 pairs, gapped),
  relative noise σ = 1e-2 (not set by the bound); run on fewer seeds (``--long-seeds``).

Per case: median and p90 of the final error ``‖q̂ − q‖/‖q‖`` and their ratios to an
efficient estimator's (``e ~ N(0, C_q)``, the draws of every seed's bound pooled;
``switch``: against the new weights, no ratio), 95 % coverage of the final estimate, the
fraction of seeds with a final estimate published, change alarms per 24 streams (every
alarm on a constant-weight stream is false; ``switch``: alarms after the first one past
the switch are counted), records certified with an error above 0.1 against the weights
that generated that pair (and the seeds with any), and, for ``switch``, the pairs from
the switch to the first alarm. Long streams: the efficient values are those of the
first 5 episodes' bound scaled by ``sqrt(5 / episodes)`` (the information of independent
episodes adds; the exact bound of 10⁴ pairs takes minutes), stated as approximate.
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import families as fam
import numpy as np

from sioc_core.noisy import NoisyPMP

EPISODES = 5
CASES: dict[str, dict[str, Any]] = {
    'b1_gap': {'bound': 0.01, 'gapped': True},
    'b1_cont': {'bound': 0.01, 'gapped': False},
    'b3_gap': {'bound': 0.03, 'gapped': True},
    'b3_cont': {'bound': 0.03, 'gapped': False},
    'b15_gap': {'bound': 0.15, 'gapped': True},
    'b15_cont': {'bound': 0.15, 'gapped': False},
    't3': {'bound': 0.03, 'gapped': True, 'dist': 't3'},
    't3_est': {'bound': 0.03, 'gapped': True, 'dist': 't3', 'scale': 'estimate'},
    'x3': {'bound': 0.03, 'gapped': True, 'declared': 1.0 / 3.0},
    'switch': {'bound': 0.03, 'gapped': True, 'episodes': 6, 'switch': 3},
    'long4k': {'sigma': 1e-2, 'gapped': True, 'episodes': 100, 'long': True},
    'long10k': {'sigma': 1e-2, 'gapped': True, 'episodes': 250, 'long': True},
}
DEFAULT_CASES = ('b1_gap', 'b1_cont', 'b3_gap', 'b3_cont', 'b15_gap', 'b15_cont', 't3',
                 't3_est', 'x3', 'switch', 'long4k')
WRONG = 0.1
DRAWS = 200_000
#: the estimator under test (a hook for prototypes: any NoisyPMP-like class)
ESTIMATOR: Any = NoisyPMP


@dataclass
class FamilyRun:
    """One stream of a case."""

    seed: int
    error: float | None
    covered: list[bool]
    z: list[float]
    alarms: int
    cert_wrong: int
    delay: int | None = None
    reasons: dict[str, int] = field(default_factory=dict)
    ms_per_pair: float = 0.0
    current: bool = False  # the last pair identified (not a stale estimate)


# ----------------------------------------------------------------------------- bounds
_CACHE: dict[int, np.ndarray] = {}


def _cache_file() -> Path:
    return Path(tempfile.gettempdir()) / 'sioc-family-crb-v1.npz'


def reference_covariance(seed: int) -> np.ndarray:
    """``C_q`` of seed's 5-episode stream at unit relative noise (cached on disk).

    The bound is quadratic in σ: ``C(σ) = σ² C(1)``.
    """
    if not _CACHE and _cache_file().exists():
        with np.load(_cache_file()) as data:
            _CACHE.update({int(k): data[k] for k in data.files})
    if seed not in _CACHE:
        system = fam.family_system(seed)
        s = fam.stream(system, EPISODES, gapped=True)
        sx, su = fam.relative_stds(s, 1e-3)
        _CACHE[seed] = fam.bound(system, s, sx, su).covariance / 1e-6
        np.savez(_cache_file(), **{str(k): v for k, v in _CACHE.items()})
    return _CACHE[seed]


def rms(C: np.ndarray, q: np.ndarray) -> float:
    return float(math.sqrt(max(float(np.trace(C)), 0.0)) / np.linalg.norm(q))


def pooled_efficient(covs: list[np.ndarray], qs: list[np.ndarray]) -> tuple[float, float]:
    """Median and p90 of ``‖e‖/‖q‖``, ``e ~ N(0, C)``, pooled over the seeds."""
    rng = np.random.default_rng(0)
    each = max(DRAWS // max(len(covs), 1), 1)
    pooled = []
    for C, q in zip(covs, qs, strict=True):
        w, V = np.linalg.eigh(0.5 * (C + C.T))
        root = V * np.sqrt(np.clip(w, 0.0, None))
        pooled.append(np.linalg.norm(rng.standard_normal((each, w.shape[0])) @ root.T, axis=1)
                      / float(np.linalg.norm(q)))
    med, p90 = np.quantile(np.concatenate(pooled), [0.5, 0.9])
    return float(med), float(p90)


# ----------------------------------------------------------------------------- one run
def case_data(name: str, seed: int) -> dict[str, Any]:
    """The system, clean stream, stds (true and declared) and noisy pairs of one run."""
    spec = CASES[name]
    system = fam.family_system(seed)
    episodes = spec.get('episodes', EPISODES)
    s = fam.stream(system, episodes, gapped=spec['gapped'], switch_episode=spec.get('switch'))
    C1 = reference_covariance(seed)
    if 'bound' in spec:
        sigma = spec['bound'] / rms(C1, system.q)
    else:
        sigma = spec['sigma']
    sx, su = fam.relative_stds(s, sigma)
    if 'bound' not in spec:  # σ relative to this stream's std, the bound to the first 5
        sx0, _ = fam.relative_stds(fam.stream(system, EPISODES, gapped=True), 1.0)
        sigma = float(np.median(sx / sx0))
    xn, un = fam.noisy_pairs(system, s, sx, su, noise_seed=seed, dist=spec.get('dist', 'gauss'))
    d = spec.get('declared', 1.0)
    C = C1 * sigma * sigma * EPISODES / episodes
    return {'system': system, 'stream': s, 'sx': sx * d, 'su': su * d, 'xn': xn, 'un': un,
            'C': C, 'scale': spec.get('scale', 'given'), 'switch': spec.get('switch')}


def run_stream(data: dict[str, Any], estimator: Any = None) -> tuple[FamilyRun, Any]:
    """Feed one stream to a fresh estimator (breaks at missing labels, as the CLI does)."""
    system, s = data['system'], data['stream']
    cls = ESTIMATOR if estimator is None else estimator
    est = cls(system.model, system.normalization, None, state_std=data['sx'],
              control_std=data['su'], scale=data['scale'])
    alarms, wrong, delay, first_after = 0, 0, None, False
    reasons: dict[str, int] = {}
    switch_at = None if data['switch'] is None else data['switch'] * fam.EPISODE
    rec, last = None, None
    t0 = time.perf_counter()
    for k in range(s.K):
        label = int(s.labels[k])
        if last is not None and label != last + 1:
            est.break_sequence()
        last = label
        rec = est.update(data['xn'][k], data['un'][k], step=label)
        key = rec.reason.split(':')[0] if rec.reason else ''
        reasons[key] = reasons.get(key, 0) + 1
        if rec.change is not None:
            if switch_at is not None and k >= switch_at and not first_after:
                first_after, delay = True, k - switch_at
            else:
                alarms += 1
        if rec.certified and rec.weights is not None:
            q = s.q_true[k]
            if np.linalg.norm(np.asarray(rec.weights) - q) / np.linalg.norm(q) > WRONG:
                wrong += 1
    ms = 1e3 * (time.perf_counter() - t0) / s.K
    q = s.q_true[-1]
    known = system.normalization.index
    if rec is None or rec.weights is None:
        return FamilyRun(system.seed, None, [], [], alarms, wrong, delay, reasons, ms), est
    current = bool(rec.identified)
    w = np.asarray(rec.weights, dtype=float)
    std = np.asarray(rec.std, dtype=float) if rec.std is not None else None
    z = [] if std is None else [float((w[i] - q[i]) / std[i]) for i in range(q.shape[0])
                                if i != known and std[i] > 0]
    return FamilyRun(system.seed, float(np.linalg.norm(w - q) / np.linalg.norm(q)),
                     [abs(v) <= 1.96 for v in z], z, alarms, wrong, delay, reasons, ms,
                     current), est


def run_case(name: str, seeds: int) -> dict[str, Any]:
    """Every seed of one case, summarised."""
    runs, covs, qs = [], [], []
    for seed in range(seeds):
        data = case_data(name, seed)
        runs.append(run_stream(data)[0])
        covs.append(data['C'])
        qs.append(data['stream'].q_true[-1])
    return summarise(name, runs, covs, qs)


def summarise(name: str, runs: list[FamilyRun], covs: list[np.ndarray],
              qs: list[np.ndarray]) -> dict[str, Any]:
    spec = CASES[name]
    errs = [r.error for r in runs if r.error is not None]
    cover = [c for r in runs for c in r.covered]
    eff = None if spec.get('switch') else pooled_efficient(covs, qs)
    med = float(np.median(errs)) if errs else None
    p90 = float(np.percentile(errs, 90)) if errs else None
    delays = [r.delay for r in runs if r.delay is not None]
    return {
        'case': name, 'seeds': len(runs), 'published': len(errs) / len(runs),
        'current': sum(r.current for r in runs) / len(runs),
        'median': med, 'p90': p90, 'efficient': eff,
        'ratio_median': None if eff is None or med is None else med / eff[0],
        'ratio_p90': None if eff is None or p90 is None else p90 / eff[1],
        'coverage': float(np.mean(cover)) if cover else None,
        'alarms_per_24': 24.0 * sum(r.alarms for r in runs) / len(runs),
        'cert_wrong': sum(r.cert_wrong for r in runs),
        'cert_wrong_seeds': sum(1 for r in runs if r.cert_wrong),
        'detected': len(delays), 'delay_median': float(np.median(delays)) if delays else None,
        'ms_per_pair': float(np.median([r.ms_per_pair for r in runs])),
        'runs': [r.__dict__ for r in runs],
    }


# ----------------------------------------------------------------------------- output
def _g(v: float | None, digits: int = 2) -> str:
    if v is None:
        return '–'
    if not math.isfinite(v):
        return 'inf'
    return f'{v:.{digits}g}'


def print_family(results: list[dict[str, Any]]) -> None:
    print('\n### The issue-18 family (`benchmarks/families.py`): `noisy`\n')
    print('| case | seeds | published (last pair identified) | median (×eff) | p90 (×eff) | '
          'coverage 95 % | alarms / 24 streams | certified & wrong (seeds) | '
          'switch found (median delay) | ms/pair |')
    print('|---|---|---|---|---|---|---|---|---|---|')
    for r in results:
        approx = '≈' if CASES[r['case']].get('long') else ''
        sw = (f"{r['detected']}/{r['seeds']} ({_g(r['delay_median'])})"
              if CASES[r['case']].get('switch') else '')
        print(f"| {r['case']} | {r['seeds']} | {_g(r['published'], 3)} "
              f"({_g(r.get('current'), 3)}) | "
              f"{_g(r['median'])} ({approx}{_g(r['ratio_median'], 3)}) | "
              f"{_g(r['p90'])} ({approx}{_g(r['ratio_p90'], 3)}) | {_g(r['coverage'], 3)} | "
              f"{_g(r['alarms_per_24'], 3)} | {r['cert_wrong']} ({r['cert_wrong_seeds']}) | "
              f"{sw} | {_g(r['ms_per_pair'], 3)} |")


def run_family(cases: tuple[str, ...], seeds: int, long_seeds: int) -> list[dict[str, Any]]:
    out = []
    for name in cases:
        if name not in CASES:
            msg = f'unknown family case {name!r}; expected some of {", ".join(CASES)}'
            raise SystemExit(msg)
        t0 = time.perf_counter()
        out.append(run_case(name, long_seeds if CASES[name].get('long') else seeds))
        print(f'  family {name}: {time.perf_counter() - t0:.1f} s', file=sys.stderr,
              flush=True)
    return out
