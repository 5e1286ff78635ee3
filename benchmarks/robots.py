"""µs per pair for URDF arms: model blocks (stage_rows) and the whole SIOC update.

Usage::

    .venv/bin/python benchmarks/robots.py [--pairs 2000] [--blocks 5] [--json OUT]

Arms from example-robot-data: the UR5 (6 joints, end-effector frame ``tool0``) and the
xArm7 (7 joints, ``link7``), dt = 0.01, ``joint_quadratic`` features with the
end-effector term. The pairs are Crocoddyl FDDP optima (60-step episodes from random
starts, a hole between episodes). Per pair, timed on its own with ``perf_counter_ns``:

- ``aba_d``: Pinocchio's ``computeABADerivatives`` alone (the floor of the model);
- ``rows``: ``URDFModel.stage_rows`` (ABA derivatives, frame Jacobian, both blocks);
- ``update``: ``SIOC.update`` (method rows), which calls ``stage_rows`` itself;
- ``upd_svd``: the same update with the certificate's Theorem 1 monitor blind to the
  URDF structure, so that it ranks ``fxᵀ`` and ``fuᵀ`` by SVD on every pair (what the
  update cost before ``URDFModel.condition_bounds`` let it skip them); the verdicts
  are the same (test/core/robots/test_urdf_model.py);
- ``mon`` / ``mon_svd``: the Theorem 1 monitor's ``observe`` alone (one step of a
  cycle, stage rows computed beforehand), with the URDF shortcut / blind (SVD ranks).

Medians and 90th percentiles over every pair; the cases alternate in blocks in the same
run so the machine's drifting load skews no ratio.

Then FDDP itself (``--fddp K``): ``plan_episode`` of 100 steps from ``K`` random starts
per arm, with Crocoddyl's shooting problem on 1 thread (``plan_episode``'s default) and
on 2 (Crocoddyl's own default on this machine), alternating: ms per episode and per
iteration; and how often a main thread sleeping 1 ms at a time wakes while one such
solve runs in another thread (the GIL).
"""

from __future__ import annotations

import os

# One BLAS thread, as the other benchmarks: a multi-threaded BLAS on a shared 2-core
# machine makes small products slower and erratic.
for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from types import SimpleNamespace  # noqa: E402

import numpy as np  # noqa: E402

from sioc_core import SIOC, Normalization  # noqa: E402
from sioc_core.certificate import Theorem1Monitor  # noqa: E402
from sioc_core.robots import URDFModel, example_urdf, pinocchio, plan_episode  # noqa: E402

ARMS = {'ur5': ('ur5', 'tool0', [0.4, 0.2, 0.5]), 'xarm7': ('xarm7', 'link7', [0.3, -0.2, 0.4])}


def episodes(model: URDFModel, q: np.ndarray, pairs: int, seed: int,
             length: int = 60) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """FDDP pairs of ``length``-step episodes from random starts; step labels with holes."""
    rng = np.random.default_rng(seed)
    xs, us, steps = [], [], []
    k = 0
    while k < pairs:
        x0 = np.concatenate((rng.uniform(-1, 1, model.nv), rng.uniform(-1, 1, model.nv)))
        ep = plan_episode(model, q, x0, length)
        xs.append(ep.xs)
        us.append(ep.us)
        steps.append(np.arange(k, k + length) + len(steps))
        k += length
    return (np.concatenate(xs)[:pairs], np.concatenate(us)[:pairs],
            np.concatenate(steps)[:pairs])


def time_case(case: str, model: URDFModel, est: SIOC, xs: np.ndarray, us: np.ndarray,
              steps: np.ndarray) -> tuple[np.ndarray, int]:
    """µs of each call of ``case`` over the pairs, and the identifications (update only)."""
    pin = pinocchio()
    data = model.pin_model.createData()
    out = np.empty(xs.shape[0])
    clock = time.perf_counter_ns
    ids = 0
    last = None
    nv = model.nv
    for i in range(xs.shape[0]):
        x, u = xs[i], us[i]
        if case == 'aba_d':
            q, v = x[:nv], x[nv:]
            t0 = clock()
            pin.computeABADerivatives(model.pin_model, data, q, v, u)
        elif case == 'rows':
            t0 = clock()
            model.stage_rows(x, u)
        elif case in ('mon', 'mon_svd'):
            Mt, S = model.stage_rows(x, u)
            monitor = est.theorem1
            monitor.start()
            monitor.observe(model.n + model.n_f, x, u, Mt, S)  # the cycle's first step
            t0 = clock()
            monitor.observe(model.n + model.n_f - model.m, x, u, Mt, S)
        else:
            if last is not None and steps[i] != last + 1:
                est.break_sequence()
            t0 = clock()
            rec = est.update(x, u)
            ids += rec.identified
            last = steps[i]
        out[i] = (clock() - t0) * 1e-3
    return out, ids


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--pairs', type=int, default=2000)
    parser.add_argument('--blocks', type=int, default=5, help='alternating timing blocks')
    parser.add_argument('--fddp', type=int, default=6, metavar='K',
                        help='FDDP episodes per arm and thread count (0: skip)')
    parser.add_argument('--json', metavar='OUT')
    args = parser.parse_args()

    setups = {}
    for key, (name, frame, target) in ARMS.items():
        model = URDFModel(example_urdf(name), 0.01, frame=frame, target=target)
        rng = np.random.default_rng(1)
        nv = model.nv
        q = np.concatenate((rng.uniform(1, 2, nv), rng.uniform(0.1, 0.5, nv),
                            rng.uniform(0.01, 0.1, nv), [5.0]))
        xs, us, steps = episodes(model, q, args.pairs, seed=2)
        setups[key] = (model, q, xs, us, steps)
    cases = ('aba_d', 'rows', 'mon', 'mon_svd', 'update', 'upd_svd')
    times: dict[tuple[str, str], list[np.ndarray]] = {}
    ids: dict[str, int] = {}
    for _ in range(args.blocks):
        for key, (model, q, xs, us, steps) in setups.items():
            for case in cases:
                est = SIOC(model, Normalization(index=2 * model.nv, value=float(q[2 * model.nv])))
                if case in ('upd_svd', 'mon_svd'):  # a monitor knowing only n, m: SVDs
                    blind = SimpleNamespace(n=model.n, m=model.m)
                    est.theorem1 = Theorem1Monitor(blind, est.certificate_rule.rank_tol)
                t, n_id = time_case(case, model, est, xs, us, steps)
                times.setdefault((key, case), []).append(t)
                if case in ('update', 'upd_svd'):
                    ids[case, key] = ids.get((case, key), 0) + n_id
    print(f"{'arm':<7} {'joints':>6} {'N':>4} {'case':<7} {'median µs':>10} {'p90 µs':>8} "
          f"{'pairs':>6}")
    result: dict[str, dict[str, float]] = {}
    for key, (model, _q, _xs, _us, _steps) in setups.items():
        assert ids['update', key] == ids['upd_svd', key]  # the same identifications
        result[key] = {'joints': model.nv, 'N': model.n + model.n_f,
                       'identifications_per_block': ids['update', key] / args.blocks}
        for case in cases:
            allt = np.concatenate(times[(key, case)])
            med, p90 = float(np.median(allt)), float(np.percentile(allt, 90))
            result[key][f'{case}_us'] = med
            print(f'{key:<7} {model.nv:>6} {model.n + model.n_f:>4} {case:<7} {med:>10.1f} '
                  f'{p90:>8.1f} {allt.size:>6}')
        share = result[key]['rows_us'] / result[key]['update_us']
        result[key]['rows_share_of_update'] = share
        saved = 1.0 - result[key]['update_us'] / result[key]['upd_svd_us']
        result[key]['update_saving_vs_svd'] = saved
        mon_saved = result[key]['mon_svd_us'] - result[key]['mon_us']
        print(f'{key:<7} stage_rows = {100 * share:.0f} % of the update; the rank shortcut '
              f'saves {mon_saved:.1f} µs of the monitor, {100 * saved:.0f} % of the '
              f'SVD-ranked update; '
              f'{result[key]["identifications_per_block"]:.0f} identifications per '
              f'{args.pairs} pairs')
    if args.fddp:
        result['fddp'] = fddp_times(setups, args.fddp)
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as fh:
            json.dump(result, fh, indent=2)


def fddp_times(setups: dict, episodes_per_case: int) -> dict[str, dict[str, float]]:
    """ms per 100-step FDDP episode and per iteration, 1 vs 2 Crocoddyl threads."""
    print(f"{'arm':<7} {'threads':>7} {'ms/episode':>11} {'ms/iteration':>13} {'iterations':>10}")
    out: dict[str, dict[str, float]] = {}
    for key, (model, q, _xs, _us, _steps) in setups.items():
        rng = np.random.default_rng(3)
        starts = [np.concatenate((rng.uniform(-1, 1, model.nv), rng.uniform(-1, 1, model.nv)))
                  for _ in range(episodes_per_case)]
        times: dict[int, list[tuple[float, int]]] = {1: [], 2: []}
        for x0 in starts:
            for threads in (1, 2):
                t0 = time.perf_counter()
                ep = plan_episode(model, q, x0, 100, nthreads=threads)
                times[threads].append((time.perf_counter() - t0, ep.iterations))
        for threads, runs in times.items():
            sec = np.array([t for t, _ in runs])
            its = np.array([i for _, i in runs])
            out[f'{key}_threads{threads}'] = {'ms_per_episode': 1e3 * float(np.median(sec)),
                                              'ms_per_iteration': 1e3 * float(np.median(sec / its)),
                                              'iterations': float(np.median(its))}
            row = out[f'{key}_threads{threads}']
            print(f"{key:<7} {threads:>7} {row['ms_per_episode']:>11.0f} "
                  f"{row['ms_per_iteration']:>13.2f} {row['iterations']:>10.0f}")
        out[f'{key}_gil'] = gil_held(model, q, starts[0])
        print(f"{key:<7} a solve in a thread: {out[f'{key}_gil']['wakeups']:.0f} wakeups of a "
              f"1 ms sleep loop in the main thread during {out[f'{key}_gil']['solve_ms']:.0f} "
              'ms (the GIL is held while Crocoddyl solves)')
    return out


def gil_held(model: URDFModel, q: np.ndarray, x0: np.ndarray) -> dict[str, float]:
    """Main-thread wakeups (1 ms sleeps) while FDDP solves in another thread."""
    import threading

    done = threading.Event()
    elapsed: list[float] = []

    def solve() -> None:
        t0 = time.perf_counter()
        plan_episode(model, q, x0, 100)
        elapsed.append(time.perf_counter() - t0)
        done.set()

    worker = threading.Thread(target=solve)
    wakeups = 0
    worker.start()
    while not done.is_set():
        time.sleep(0.001)
        wakeups += 1
    worker.join()
    return {'wakeups': float(wakeups), 'solve_ms': 1e3 * elapsed[0]}


if __name__ == '__main__':
    main()
