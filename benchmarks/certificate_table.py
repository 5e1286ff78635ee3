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
paper's own numerics, dlqr data (with a relative ``CertificateRule.data_precision``), and
uniform noise of at most ``noise`` × the run's largest entry on the observations, with and
without declaring that bound (``estimator.data_precision``; the box tolerance is then twice
the bound, else a clipped control looks interior and its stationarity row is false).
The last column counts the first check each uncertified identification failed (the
record's reason), and "share of good" is the share of the good estimates (error <= 1e-6)
left uncertified.

Third-party rows (``test/helpers_third_party.py``): python-control's ``solve_ocp``,
receding-horizon laws with and without a terminal cost, saturated controls with and without
their box, and UR5 episodes written with Crocoddyl's own API, matched and with a user's
modelling mistake (3 runs each; the ``paper`` numerics are run too and never certified).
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
        precision: float | str | None) -> dict[str, object]:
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
        delta = None
        if noise > 0.0:  # uniform, at most noise x the run's largest entry: a bound
            delta = noise * max(float(np.abs(xs).max()), float(np.abs(us).max()))
            xs = xs + rng.uniform(-delta, delta, xs.shape)
            us = us + rng.uniform(-delta, delta, us.shape)
            if box is not None:  # a clipped control must stay "on the bound" under noise
                box = Box(box.u_min, box.u_max, tolerance=2.0 * delta)
        est = SIOC(model, Normalization(index=model.n_f - 1), box, method=method,
                   max_error=max_error)
        if precision == 'declared' and delta is not None:
            est.set_precision(delta)  # estimator.data_precision: the noise's bound
        elif isinstance(precision, float):
            est.certificate_rule = CertificateRule(data_precision=precision)
        counts['systems'] += 1
        counts['updates'] += xs.shape[0]
        worst_certified = max(worst_certified, count(counts, failed, est.batch(xs, us), q, est))
    return {'counts': dict(counts), 'failed': dict(failed), 'worst_certified': worst_certified}


def count(counts: Counter[str], failed: Counter[str], records: list, q: np.ndarray,
          est: object) -> float:
    """Add one run's identifications to the counts; returns its worst certified error."""
    worst = 0.0
    for rec in records:
        if not rec.identified:
            continue
        err = float(np.linalg.norm(rec.weights - q) / np.linalg.norm(q))
        wrong = not err <= WRONG
        counts['identified'] += 1
        if rec.certified:
            counts['certified'] += 1
            counts['certified_wrong'] += wrong
            worst = max(worst, err)
        else:
            counts['uncertified_good'] += not wrong
            counts['uncertified_wrong'] += wrong
            failed[rec.reason.split(': ')[1] if ': ' in rec.reason else rec.reason] += 1
    del est
    return worst


def third_party() -> list[tuple[str, dict[str, object]]]:
    """Data from python-control and Crocoddyl, and users' modelling mistakes."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / 'test'))
    import helpers_third_party as tp

    from sioc_core.robots import URDFModel

    sim1 = LinearModel(tp.SIM1_A, tp.SIM1_B)
    norm1 = Normalization(index=4)
    ur5_q = np.array([1.5, 1.2, 1.0, 1.8, 1.4, 1.6, 0.3, 0.2, 0.25, 0.4, 0.15, 0.35,
                      0.05, 0.02, 0.04, 0.08, 0.06, 0.03, 5.0])
    target = [0.4, 0.2, 0.5]
    q_ref = np.array([0.1, -0.5, 0.3, 0.0, 0.2, -0.1])
    rng = np.random.default_rng(0)
    x0s = [np.array([1.0, 1.0, 1.0])] + [rng.normal(size=3) for _ in range(2)]
    arm0 = [np.concatenate((rng.uniform(-0.8, 0.8, 6), np.zeros(6))) for _ in range(3)]
    gain = dlqr_gain(sim1, tp.SIM1_Q)
    P = tp.lqr_cost_to_go(tp.SIM1_A, tp.SIM1_B, tp.SIM1_Q)

    def linear(make, box=None):
        return [(sim1, norm1, box, *make(x0), tp.SIM1_Q) for x0 in x0s]

    def ur5(data_kw, model_kw):
        model = URDFModel(model_kw.pop('urdf', 'example-robot-data:ur5'),
                          model_kw.pop('dt', 0.01), frame='tool0', target=target, **model_kw)
        return [(model, Normalization(index=12, value=0.05), None,
                 *tp.crocoddyl_episode('ur5', ur5_q, x0, 60, frame='tool0', target=target,
                                       **data_kw), ur5_q) for x0 in arm0]

    u_box = Box(-6.0 * np.ones(2), 6.0 * np.ones(2))
    cases = {
        'python-control solve_ocp (SLSQP), sim 1, N = 15': lambda: linear(
            lambda x0: tp.solve_ocp(tp.SIM1_A, tp.SIM1_B, tp.SIM1_Q, x0, 15)),
        'MPC horizon 3, no terminal cost, sim 1': lambda: linear(
            lambda x0: tp.closed_loop(tp.SIM1_A, tp.SIM1_B,
                                      tp.mpc_gain(tp.SIM1_A, tp.SIM1_B, tp.SIM1_Q, 3), x0, 60)),
        'MPC horizon 5, no terminal cost, sim 1': lambda: linear(
            lambda x0: tp.closed_loop(tp.SIM1_A, tp.SIM1_B,
                                      tp.mpc_gain(tp.SIM1_A, tp.SIM1_B, tp.SIM1_Q, 5), x0, 60)),
        'MPC horizon 3, LQR terminal cost (matched)': lambda: linear(
            lambda x0: tp.closed_loop(tp.SIM1_A, tp.SIM1_B,
                                      tp.mpc_gain(tp.SIM1_A, tp.SIM1_B, tp.SIM1_Q, 3, P), x0,
                                      60)),
        'sim 1 saturated at |u| <= 2, box not declared': lambda: linear(
            lambda x0: tp.closed_loop(tp.SIM1_A, tp.SIM1_B, gain, 5 * x0, 60, u_max=2.0)),
        'sim 1 saturated at |u| <= 6, box declared (matched)': lambda: linear(
            lambda x0: tp.closed_loop(tp.SIM1_A, tp.SIM1_B, gain, 5 * x0, 60, u_max=6.0),
            u_box),
        'UR5 + ee, Crocoddyl FDDP th_stop 1e-20 (matched)': lambda: ur5({}, {}),
        'UR5 + ee, FDDP th_stop 1e-9 (default)': lambda: ur5({'th_stop': 1e-9}, {}),
        'UR5 + ee, dt +10 %': lambda: ur5({}, {'dt': 0.011}),
        "UR5 + ee, the UR10's URDF": lambda: ur5({}, {'urdf': 'example-robot-data:ur10'}),
        'UR5 + ee, q_ref forgotten': lambda: ur5({'q_ref': q_ref}, {}),
        'UR5 + ee, RK4 data, Euler model': lambda: ur5({'integrator': 'rk4'}, {}),
    }
    out = []
    for label, make in cases.items():
        counts: Counter[str] = Counter()
        failed: Counter[str] = Counter()
        worst = 0.0
        for model, norm, box, xs, us, q in make():
            for method in ('rows', 'paper'):
                est = SIOC(model, norm, box, method=method)
                worst = max(worst, count(counts, failed, est.batch(xs, us), q, est)
                            if method == 'rows' else 0.0)
                if method == 'paper':
                    counts['paper_certified_wrong'] += sum(
                        r.certified and np.linalg.norm(r.weights - q) > WRONG * np.linalg.norm(q)
                        for r in est.batch(xs, us))
            counts['systems'] += 1
        out.append((label, {'counts': dict(counts), 'failed': dict(failed),
                            'worst_certified': worst}))
    return out


SETTINGS: list[tuple[str, str, str, float, float, float | str | None]] = [
    # label, data, method, max_error, noise (of the run's scale), precision
    ('noiseless, rows, max_error 1e-6 (shipped)', 'reference', 'rows', 1e-6, 0.0, None),
    ("noiseless, rows, max_error inf (paper's rule)", 'reference', 'rows', INF, 0.0, None),
    ('noiseless, paper numerics, max_error inf', 'reference', 'paper', INF, 0.0, None),
    ('float64 dlqr sim, rows, max_error 1e-6', 'dlqr', 'rows', 1e-6, 0.0, None),
    ('float64 dlqr sim, rows, max_error inf', 'dlqr', 'rows', INF, 0.0, None),
    ('float64 dlqr sim, relative precision 1e-13, inf', 'dlqr', 'rows', INF, 0.0, 1e-13),
    ('noise 1e-9, precision not declared, inf', 'reference', 'rows', INF, 1e-9, None),
    ('noise 1e-9, data_precision declared, inf', 'reference', 'rows', INF, 1e-9, 'declared'),
    ('noise 1e-6, data_precision declared, inf', 'reference', 'rows', INF, 1e-6, 'declared'),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--systems', type=int, default=400)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--json', metavar='OUT')
    parser.add_argument('--no-third-party', action='store_true',
                        help='only the random systems (no python-control / Crocoddyl rows)')
    args = parser.parse_args()
    warnings.simplefilter('ignore', RuntimeWarning)  # overflow warnings of huge x0 scales

    results = {}
    t0 = time.perf_counter()
    print('| setting | identified | certified | certified & wrong | worst certified error '
          '| good, uncertified (share of good) | wrong, uncertified | first failed check |')
    print('|---|---:|---:|---:|---:|---:|---:|---|')
    rows = [(label, run(args.systems, args.seed, data, method, max_error, noise, precision))
            for label, data, method, max_error, noise, precision in SETTINGS]
    if not args.no_third_party:
        rows += third_party()
    for label, res in rows:
        results[label] = res
        c = res['counts']
        failed = ', '.join(f'{k} {v}' for k, v in sorted(res['failed'].items(),
                                                        key=lambda kv: -kv[1]))
        good = c.get('uncertified_good', 0) + c.get('certified', 0) - c.get('certified_wrong', 0)
        share = f"{c.get('uncertified_good', 0) / good:.0%}" if good else '-'
        print(f"| {label} | {c.get('identified', 0)} | {c.get('certified', 0)} "
              f"| {c.get('certified_wrong', 0)} | {res['worst_certified']:.1e} "
              f"| {c.get('uncertified_good', 0)} ({share}) | {c.get('uncertified_wrong', 0)} "
              f'| {failed or "-"} |', flush=True)
    print(f'{args.systems} random systems per random row (seed {args.seed}), 100 steps each; '
          f'third-party rows: 3 runs each; wrong: relative error > {WRONG:g}; '
          f'{time.perf_counter() - t0:.0f} s')
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as fh:
            json.dump({'systems': args.systems, 'seed': args.seed, 'results': results}, fh,
                      indent=2)


if __name__ == '__main__':
    main()
