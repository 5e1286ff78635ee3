"""How often are certified SIOC estimates wrong, and good ones left uncertified?

Usage::

    .venv/bin/python benchmarks/certificate_table.py [--systems 400] [--seed 0] [--json OUT]

Random stable systems ``x⁺ = A x + B u`` (n = 1..6, m = 1..3, spectral radius
0.1..0.999, column scales of B over e^±3, one B in five rank deficient), diagonal
weights log-uniform in [1e-2, 1e2] (the last one known, = 1), x0 of scale e^±5, and one
system in three with a random control box (the controller is clipped to it), 100 steps
of closed-loop LQR each. *Noiseless* data come from
:func:`sioc_core.certificate.reference_lqr` (optimal to the last bit); *float64 dlqr sim*
is what ``sioc simulate`` does (``control.dlqr`` gain, float64 closed loop), which carries
the Riccati solver's error and the loop's cancellations (~1e-13 relative at worst).
Every identification is compared with the true weights:
*wrong* means ``‖q̂ − q‖/‖q‖ > 1e-6``, the certificate's promise
(:mod:`sioc_core.certificate`). Rows: the shipped setting (``max_error`` 1e-6), the
paper's rule (``max_error`` inf: every dimension-1 intersection is published), the
paper's own numerics, dlqr data, and relative noise on the observations with and
without declaring it (``CertificateRule.data_precision``; the box tolerance is then
100 × noise × the bounds' size, else a clipped control looks interior and its
stationarity row is simply false). The last column counts the first check each
uncertified identification failed.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from collections import Counter

import numpy as np

from sioc_core import SIOC, Box, LinearModel, Normalization
from sioc_core.certificate import CertificateRule
from sioc_core.errors import NotApplicableError
from sioc_core.simulate import dlqr_gain, reference_lqr, simulate_lqr

WRONG = 1e-6
INF = float('inf')


def random_case(rng: np.random.Generator) -> tuple[LinearModel, np.ndarray, np.ndarray,
                                                   Box | None]:
    """One random problem: model, true q (last element 1), x0, box or None."""
    n = int(rng.integers(1, 7))
    m = int(rng.integers(1, 4))
    A = rng.normal(size=(n, n))
    A *= rng.uniform(0.1, 0.999) / max(abs(np.linalg.eigvals(A)))
    B = rng.normal(size=(n, m)) * np.exp(rng.uniform(-3, 3, m))
    if m > 1 and rng.random() < 0.2:
        B[:, -1] = B[:, 0] * rng.normal()  # rank-deficient B, as in the paper's sim 1
    model = LinearModel(A, B)
    q = np.exp(rng.uniform(np.log(1e-2), np.log(1e2), model.n_f))
    q /= q[-1]
    x0 = rng.normal(size=n) * np.exp(rng.uniform(-5, 5))
    box = None
    if rng.random() < 1 / 3:
        scale = float(np.linalg.norm(x0))
        box = Box(u_min=-rng.uniform(0.05, 1, m) * scale, u_max=rng.uniform(0.05, 1, m) * scale)
    return model, q, x0, box


def run(systems: int, seed: int, data: str, method: str, max_error: float, noise: float,
        precision: float | None) -> dict[str, object]:
    """Counts over ``systems`` random problems for one estimator setting."""
    rng = np.random.default_rng(seed)
    counts: Counter[str] = Counter()
    failed: Counter[str] = Counter()
    worst_certified = 0.0
    for _ in range(systems):
        model, q, x0, box = random_case(rng)
        try:
            gain = dlqr_gain(model, q)
        except NotApplicableError:
            counts['no_dlqr'] += 1
            continue
        if data == 'reference':
            xs, us = reference_lqr(model, q, x0, 100, box)
        else:
            xs, us = simulate_lqr(model, gain, x0, 100, box)
        if noise > 0.0:
            xs = xs * (1.0 + noise * rng.normal(size=xs.shape))
            us = us * (1.0 + noise * rng.normal(size=us.shape))
            if box is not None:  # a clipped control must stay "on the bound" under noise
                bounds = [b for b in (box.u_min, box.u_max) if b is not None]
                scale = max(float(np.max(np.abs(b))) for b in bounds)
                box = Box(box.u_min, box.u_max, tolerance=100.0 * noise * scale)
        est = SIOC(model, Normalization(index=model.n_f - 1), box, method=method,
                   max_error=max_error)
        if precision:
            est.certificate_rule = CertificateRule(data_precision=precision)
        counts['systems'] += 1
        for _k, (x, u) in enumerate(zip(xs, us, strict=True)):
            rec = est.update(x, u)
            counts['updates'] += 1
            if not rec.identified:
                continue
            err = float(np.linalg.norm(rec.weights - q) / np.linalg.norm(q))
            wrong = not err <= WRONG
            counts['identified'] += 1
            if rec.certified:
                counts['certified'] += 1
                counts['certified_wrong'] += wrong
                worst_certified = max(worst_certified, err)
            else:
                counts['uncertified_good'] += not wrong
                counts['uncertified_wrong'] += wrong
                failed[est.certificate.reason.split(':')[0]] += 1
    return {'counts': dict(counts), 'failed': dict(failed), 'worst_certified': worst_certified}


SETTINGS = [  # label, data, method, max_error, relative noise, declared data_precision
    ('noiseless, rows, max_error 1e-6 (shipped)', 'reference', 'rows', 1e-6, 0.0, None),
    ("noiseless, rows, max_error inf (paper's rule)", 'reference', 'rows', INF, 0.0, None),
    ('noiseless, paper numerics, max_error inf', 'reference', 'paper', INF, 0.0, None),
    ('float64 dlqr sim, rows, max_error 1e-6', 'dlqr', 'rows', 1e-6, 0.0, None),
    ('float64 dlqr sim, rows, max_error inf', 'dlqr', 'rows', INF, 0.0, None),
    ('float64 dlqr sim, data_precision 1e-13, inf', 'dlqr', 'rows', INF, 0.0, 1e-13),
    ('noise 1e-9, precision not declared, inf', 'reference', 'rows', INF, 1e-9, None),
    ('noise 1e-9, data_precision 1e-9, inf', 'reference', 'rows', INF, 1e-9, 1e-9),
    ('noise 1e-6, data_precision 1e-6, inf', 'reference', 'rows', INF, 1e-6, 1e-6),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--systems', type=int, default=400)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--json', metavar='OUT')
    args = parser.parse_args()
    warnings.simplefilter('ignore', RuntimeWarning)  # overflow warnings of huge x0 scales

    results = {}
    t0 = time.perf_counter()
    print('| setting | identified | certified | certified & wrong | worst certified error '
          '| good, uncertified | wrong, uncertified | first failed check |')
    print('|---|---:|---:|---:|---:|---:|---:|---|')
    for label, data, method, max_error, noise, precision in SETTINGS:
        res = run(args.systems, args.seed, data, method, max_error, noise, precision)
        results[label] = res
        c = res['counts']
        failed = ', '.join(f'{k} {v}' for k, v in sorted(res['failed'].items(),
                                                        key=lambda kv: -kv[1]))
        print(f"| {label} | {c.get('identified', 0)} | {c.get('certified', 0)} "
              f"| {c.get('certified_wrong', 0)} | {res['worst_certified']:.1e} "
              f"| {c.get('uncertified_good', 0)} | {c.get('uncertified_wrong', 0)} "
              f'| {failed or "-"} |', flush=True)
    print(f'{args.systems} random systems per row (seed {args.seed}), 100 steps each; wrong: '
          f'relative error > {WRONG:g}; {time.perf_counter() - t0:.0f} s')
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as fh:
            json.dump({'systems': args.systems, 'seed': args.seed, 'results': results}, fh,
                      indent=2)


if __name__ == '__main__':
    main()
