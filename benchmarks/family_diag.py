"""``noisy`` against the batch ML on single streams of the issue-18 family.

Usage::

    .venv/bin/python benchmarks/family_diag.py CASE SEEDS   # e.g. b15_gap 6,7

For each seed of the case (``benchmarks/family_bench.py``): ``noisy``'s final error and
reason, then the PMP-model likelihood of all the stream's pairs (``½‖r‖²`` of the whitened
residuals, the nuisance — each episode's first state and last costate — fitted for the
given ``q``; :func:`sioc_core.crb.fit_pmp`'s objective) at the truth and at ``noisy``'s
final estimate, and the batch ML fit (``fit_pmp`` over all pairs, from the truth and from
``noisy``'s estimate: the lower cost) with its error and relative rms std. A final
estimate whose cost is far above the truth's is a point the batch likelihood rejects.
"""

from __future__ import annotations

import os

for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from typing import Any  # noqa: E402

import family_bench as fb  # noqa: E402
import numpy as np  # noqa: E402

from sioc_core import crb  # noqa: E402
from sioc_core.crb import fits, pmp  # noqa: E402


def profile_cost(data: dict[str, Any], q: np.ndarray) -> float:
    """``½‖r‖²`` of all the stream's pairs at ``q`` (nuisance fitted; ``fit_pmp``'s cost)."""
    system, s = data['system'], data['stream']
    segs = pmp.segments(data['xn'], data['un'], data['sx'], data['su'], None, s.segments,
                        None)
    vp = fits._VarPro(system.model, system.normalization,
                     crb.normalise(system.normalization, q), segs)
    r = vp.residuals(np.zeros(vp.T.shape[1]))
    return float('nan') if vp.failed else 0.5 * float(r @ r)


def diagnose(case: str, seed: int) -> dict[str, Any]:
    data = fb.case_data(case, seed)
    system, s = data['system'], data['stream']
    q = s.q_true[-1]
    run, est = fb.run_stream(data)
    out: dict[str, Any] = {'case': case, 'seed': seed, 'n': system.n, 'm': system.m,
                           'noisy_error': run.error, 'alarms': run.alarms,
                           'cost_truth': profile_cost(data, q)}
    starts = [q]
    if est.q is not None:
        q_hat = np.asarray(est.q, dtype=float)
        out['cost_noisy'] = profile_cost(data, q_hat)
        starts.append(np.abs(q_hat))
    fits = []
    for start in starts:
        try:
            fits.append(crb.fit_pmp(system.model, data['xn'], data['un'], data['sx'],
                                    data['su'], system.normalization, start, None,
                                    steps=s.segments))
        except (crb.NotApplicableError, np.linalg.LinAlgError):
            continue
    if fits:
        ml = min(fits, key=lambda f: f.cost)
        out.update(ml_error=float(np.linalg.norm(ml.q - q) / np.linalg.norm(q)),
                   cost_ml=ml.cost, ml_rel_rms=float(ml.bound.rms))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('case', choices=sorted(fb.CASES))
    parser.add_argument('seeds', help='comma-separated seeds')
    args = parser.parse_args(argv)
    for seed in (int(v) for v in args.seeds.split(',')):
        print(json.dumps(diagnose(args.case, seed)), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
