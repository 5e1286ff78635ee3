"""Per-pair cost of ``noisy`` in other trees against this one, in one run (issue 20's guard).

Usage::

    .venv/bin/python benchmarks/split_guard.py [--trees ed390e3,4615a96,.]
                                               [--equal ed390e3=4615a96] [--rounds 5]
                                               [--pairs 400] [--cases sim1,ur5,n6]

Each tree is a git revision whose ``sioc_core`` is extracted (``git archive REV sioc_core``)
into a temporary directory, or ``.``: this working tree. ``ed390e3`` is the last commit with
``sioc_core/noisy.py`` in one module (where issues 20 and 21 measured), ``4615a96`` the
commit that split it into the package ``sioc_core/noisy/`` and nothing else.

Cases (the data made once, by this tree, and given to every tree alike):

- ``sim1``: config/sim1.yaml with the noise section of docs/noise.md, ``--pairs`` noisy
  pairs from ``demo.x0`` (as ``benchmarks/profile_noisy.py``);
- ``ur5``: config/ur5.yaml with ``noise: {state_std: 1e-4, control_std: 1e-3}``, the same
  way (one Crocoddyl FDDP episode);
- ``n6``: a random stable n = 6, m = 2 system (``sioc_core.simulate.random_system(1006,
  n=6)``), LQR episodes of 40 pairs from random x0 (a sequence break between them), noise
  1e-3 times the clean data's std per coordinate.

Every round runs each tree once over every case (a fresh estimator, one process per tree
and round, the trees' order rotated each round), so load on the machine hits them alike.
Per update: wall time (``perf_counter_ns``) and CPU time of the thread (``thread_time_ns``,
which a busy machine's waits do not inflate); medians pool the rounds. Ratios are to the
first tree.

``--equal A=B``: trees whose estimates must agree. Every record of every case: the same
``dim``, identified and certified flags, and published weights within ``tol`` relative,
``tol = 1e3 · eps · cond(R)`` (``R`` the final square-root information of the separator, a
bound on how far round-off can move its solution). Fails (exit 1) otherwise. The
largest differences are printed for every pair of trees.
"""

from __future__ import annotations

import os

for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')

import argparse  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
NOISE = {'ur5': '{state_std: 1.0e-4, control_std: 1.0e-3}',
         'sim1': '{state_std: [2.2e-3, 1.7e-4, 2.0e-3], control_std: [2.4e-3, 3.6e-3]}'}
CONFIG = {'ur5': 'config/ur5.yaml', 'sim1': 'config/sim1.yaml'}
EPS = float(np.finfo(float).eps)


# ---------------------------------------------------------------- data (this tree)
def make_data(case: str, pairs: int, out: Path) -> None:
    """The case's pairs, steps and what a worker needs to build the estimator."""
    if case in CONFIG:
        sys.path.insert(0, str(ROOT / 'benchmarks'))
        import profile_noisy

        text = (ROOT / CONFIG[case]).read_text(encoding='utf-8')
        yaml = out / f'{case}.yaml'
        yaml.write_text(text.rstrip('\n') + f'\n    noise: {NOISE[case]}\n', encoding='utf-8')
        problem = profile_noisy.problem_with_noise(case)
        xs, us = profile_noisy.data(problem, pairs)
        np.savez(out / f'{case}.npz', xs=xs, us=us, steps=np.arange(pairs), config=str(yaml))
        return
    from sioc_core.simulate import dlqr_gain, random_system, simulate_lqr

    n = int(case[1:])
    model, q, _x0 = random_system(1000 + n, n=n, m=2)
    rng = np.random.default_rng(7)
    gain = dlqr_gain(model, q)
    xs_l, us_l, steps_l, k = [], [], [], 0
    while k < pairs:
        x, u = simulate_lqr(model, gain, rng.normal(size=n), 40)
        xs_l.append(x)
        us_l.append(u)
        steps_l.append(np.arange(k, k + 40) + len(steps_l))  # a hole between episodes
        k += 40
    X, U = np.concatenate(xs_l)[:pairs], np.concatenate(us_l)[:pairs]
    steps = np.concatenate(steps_l)[:pairs]
    sx, su = 1e-3 * X.std(axis=0), 1e-3 * U.std(axis=0)
    X = X + rng.normal(size=X.shape) * sx
    U = U + rng.normal(size=U.shape) * su
    np.savez(out / f'{case}.npz', xs=X, us=U, steps=steps, A=model.A, B=model.B, sx=sx, su=su,
             config='')


# ---------------------------------------------------------------- worker (any tree)
def estimator(data: Any) -> Any:
    """``noisy`` for the case, built with the tree on ``sys.path``."""
    config = str(data['config'])
    if config:
        from sioc_core.problem import load_problem

        return load_problem(config).estimator('noisy')
    from sioc_core.constraints import Normalization
    from sioc_core.models import LinearModel
    from sioc_core.noisy import NoisyPMP

    model = LinearModel(data['A'], data['B'])
    return NoisyPMP(model, Normalization(index=model.n_f - 1), state_std=data['sx'],
                    control_std=data['su'])


def work(data_dir: Path, cases: list[str], out: Path) -> None:
    """Time every case once; save times and records to ``out``."""
    import sioc_core

    here = Path(sioc_core.__file__).resolve().parent.parent
    if here != Path(os.environ['PYTHONPATH']).resolve():  # not the tree asked for
        msg = f'sioc_core imported from {here}'
        raise RuntimeError(msg)
    saved: dict[str, np.ndarray] = {}
    for case in cases:
        data = np.load(data_dir / f'{case}.npz')
        xs, us, steps = data['xs'], data['us'], data['steps']
        est = estimator(data)
        k = xs.shape[0]
        wall, cpu = np.empty(k), np.empty(k)
        q = np.full((k, est.model.n_f), np.nan)
        flags = np.zeros((k, 3), dtype=np.int64)  # dim, identified, certified
        clock, thread = time.perf_counter_ns, time.thread_time_ns
        for i in range(k):
            if i and steps[i] != steps[i - 1] + 1:
                est.break_sequence()
            c0, t0 = thread(), clock()
            rec = est.update(xs[i], us[i])
            wall[i], cpu[i] = (clock() - t0) * 1e-3, (thread() - c0) * 1e-3
            flags[i] = rec.dim, bool(rec.identified), bool(rec.certified)
            if rec.weights is not None:
                q[i] = rec.weights
        R = np.asarray(est.R)
        sv = np.linalg.svd(R, compute_uv=False) if R.shape[0] else np.ones(1)
        saved.update({f'{case}/wall': wall, f'{case}/cpu': cpu, f'{case}/q': q,
                      f'{case}/flags': flags,
                      f'{case}/cond': np.array(sv[0] / max(sv[-1], 1e-300))})
    np.savez(out, **saved)  # type: ignore[arg-type]


# ---------------------------------------------------------------- driver
def extract(rev: str, tmp: Path) -> Path:
    """``sioc_core`` of ``rev`` in a directory of its own (``.``: this tree)."""
    if rev == '.':
        return ROOT
    subprocess.run(['git', 'cat-file', '-e', f'{rev}^{{commit}}'], cwd=ROOT, check=True)
    dest = tmp / f'tree_{rev}'
    dest.mkdir()
    archive = subprocess.run(['git', 'archive', rev, 'sioc_core'], cwd=ROOT, check=True,
                             capture_output=True).stdout
    subprocess.run(['tar', '-x', '-C', str(dest)], input=archive, check=True)
    return dest


def compare(a: Any, b: Any, case: str) -> tuple[float, int, float]:
    """(largest relative weight difference, records whose flags differ, tolerance)."""
    qa, qb = a[f'{case}/q'], b[f'{case}/q']
    flags = int(np.count_nonzero((a[f'{case}/flags'] != b[f'{case}/flags']).any(axis=1)))
    both = np.isfinite(qa).all(axis=1) & np.isfinite(qb).all(axis=1)
    flags += int(np.count_nonzero(np.isfinite(qa).all(axis=1) != np.isfinite(qb).all(axis=1)))
    rel = 0.0
    if both.any():
        d = np.abs(qa[both] - qb[both]).max(axis=1) / np.abs(qa[both]).max(axis=1)
        rel = float(d.max())
    tol = 1e3 * EPS * float(max(a[f'{case}/cond'], b[f'{case}/cond']))
    return rel, flags, tol


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--trees', default='ed390e3,4615a96,.')
    parser.add_argument('--equal', default='ed390e3=4615a96')
    parser.add_argument('--rounds', type=int, default=5)
    parser.add_argument('--pairs', type=int, default=400)
    parser.add_argument('--cases', default='sim1,ur5,n6')
    parser.add_argument('--worker', nargs=2, metavar=('DATA', 'OUT'), help=argparse.SUPPRESS)
    args = parser.parse_args()
    cases = args.cases.split(',')
    if args.worker:
        work(Path(args.worker[0]), cases, Path(args.worker[1]))
        return 0
    trees = args.trees.split(',')
    equal = [tuple(p.split('=')) for p in args.equal.split(',') if p]
    with tempfile.TemporaryDirectory() as name:
        tmp = Path(name)
        for case in cases:
            make_data(case, args.pairs, tmp)
        paths = {t: extract(t, tmp) for t in trees}
        runs: dict[str, list[Any]] = {t: [] for t in trees}
        for r in range(args.rounds):
            order = trees[r % len(trees):] + trees[:r % len(trees)]
            for t in order:
                out = tmp / f'out_{len(runs[t])}_{t.strip(".") or "work"}.npz'
                env = dict(os.environ, PYTHONPATH=str(paths[t]))
                subprocess.run([sys.executable, __file__, '--cases', args.cases,
                                '--worker', str(tmp), str(out)], env=env, check=True,
                               cwd=tmp)
                runs[t].append(dict(np.load(out)))
        return report(trees, equal, cases, runs)


def report(trees: list[str], equal: list[tuple[str, ...]], cases: list[str],
           runs: dict[str, list[Any]]) -> int:
    """Print the table; 1 if a pair of trees in ``equal`` disagrees."""
    print(f'{"case":5} {"tree":9} {"wall median µs":>14} {"CPU median µs":>13} '
          f'{"CPU mean µs":>11} {"wall ratio":>10} {"CPU ratio":>9}')
    for case in cases:
        base: dict[str, float] = {}
        for t in trees:
            wall = np.concatenate([r[f'{case}/wall'] for r in runs[t]])
            cpu = np.concatenate([r[f'{case}/cpu'] for r in runs[t]])
            med = {'wall': float(np.median(wall)), 'cpu': float(np.median(cpu))}
            base = base or med
            print(f'{case:5} {t:9} {med["wall"]:14.1f} {med["cpu"]:13.1f} {cpu.mean():11.1f} '
                  f'{med["wall"] / base["wall"]:10.2f} {med["cpu"] / base["cpu"]:9.2f}')
    failed = 0
    for i, a in enumerate(trees):
        for b in trees[i + 1:]:
            must = (a, b) in equal or (b, a) in equal
            for case in cases:
                rel, flags, tol = compare(runs[a][0], runs[b][0], case)
                ok = flags == 0 and rel <= tol
                print(f'{case}: {a} vs {b}: weights max rel. difference {rel:.1e} '
                      f'(tol {tol:.1e}), records with other flags {flags}'
                      + (' [must agree: ' + ('ok' if ok else 'FAILED') + ']' if must else ''))
                failed += int(must and not ok)
    return 1 if failed else 0


if __name__ == '__main__':
    raise SystemExit(main())
