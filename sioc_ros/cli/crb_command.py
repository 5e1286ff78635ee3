"""``sioc crb``: the Cramér–Rao bound on the weights, for the demo trajectory or for data.

The bound (:mod:`sioc_core.crb`) says how well any unbiased estimator can know each
weight from these pairs at this noise level, under two models: PMP (no horizon assumed:
the first state and the terminal costate are free) and LQR (infinite horizon known,
linear systems only). Per weight it prints the value, the std, the relative std and how
many times more data of the same kind would bring the relative std to ``--target``; then
the relative rms ``sqrt(tr C_q)/‖q‖``, an efficient estimator's median and p90 of
``‖e‖/‖q‖``, and the weakest directions (largest std first, with the weights that
dominate them).

Noise: absolute stds from the problem file's ``noise.state_std`` / ``noise.control_std``
(a number or one per coordinate), or ``--sigma S``: ``S`` times the per-coordinate std of
the trajectory (of the clean demo trajectory, ``K + 1`` states; of the data otherwise).

Trajectory: the demo (``demo.q_true``, ``demo.x0``, ``demo.steps``; the clipped LQR closed
loop for a linear system, the finite-horizon optimum for a user model), or ``--data``
(CSV or bag). With data the bound is evaluated at a fit: PMP, Gauss–Newton on the PMP
prediction (:func:`sioc_core.crb.fit_pmp`) from the robust estimator's estimate (no
forgetting) or the LQR fit; LQR, the output-error ML fit
(:func:`sioc_core.output_error.fit_output_error`). A control within 5 σ_u of a bound
counts as active, as for the noisy estimator (:mod:`sioc_core.active`).
``noise.scale: estimate`` multiplies the stds by the fit's residual scale.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from sioc_core.errors import ConfigError, NotApplicableError, SiocError
from sioc_ros.cli.args import add_allow_code, positive

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from sioc_core.crb import CramerRaoBound
    from sioc_core.problem import Problem
    from sioc_ros.cli.args import Subparsers

    Array = NDArray[np.float64]

__all__ = ['add_crb_parser', 'crb']

MODELS = ('pmp', 'lqr')
#: Directions printed per model.
WEAKEST = 3


# ------------------------------------------------------------------------ inputs
@dataclass
class Trajectory:
    """The pairs the bound is evaluated on."""

    xs: Array  # (K, n)
    us: Array  # (K, m)
    steps: NDArray[np.int64] | None
    spread_xs: Array  # states whose per-coordinate std defines relative noise
    source: str
    q: Array | None  # the truth (demo) or None (data)


def demo_trajectory(problem: Problem) -> Trajectory:
    """The problem's demo: clipped LQR closed loop (linear) or the finite-horizon optimum."""
    from sioc_core.simulate import optimal_trajectory, simulate_lqr  # noqa: PLC0415
    from sioc_ros.pipeline.demo_data import demo_gain  # noqa: PLC0415

    demo = problem.demo()
    model = problem.model
    if problem.linear is not None:
        gain = demo_gain(problem.linear, demo.q_true)
        xs, us = simulate_lqr(problem.linear, gain, demo.x0, demo.steps + 1, problem.box)
        xs_all, us = xs, us[:demo.steps]
    else:
        try:
            xs, us = optimal_trajectory(model, demo.q_true, demo.x0, demo.steps)
        except ValueError as exc:
            raise ConfigError('demo.q_true', str(exc)) from None
        xs_all = np.vstack((xs, model.f(xs[-1], us[-1])))
    where = (f'demo trajectory (q_true = {demo.q_true.tolist()}, x0 = {demo.x0.tolist()}, '
             f'{demo.steps} pairs)')
    return Trajectory(xs_all[:demo.steps], us, None, xs_all, where, demo.q_true)


def data_trajectory(problem: Problem, data: str) -> Trajectory:
    """Pairs from a CSV or a bag (paired as the live node does; holes split the runs)."""
    from sioc_ros.cli.main import is_bag  # noqa: PLC0415

    n, m = problem.model.n, problem.model.m
    if is_bag(data):
        from sioc_ros.pipeline import bag  # noqa: PLC0415

        pairs: list[tuple[Array, Array]] = []
        inner = problem.estimator('rows')

        class Recorder:
            """Pass-through estimator that keeps the pairs the pipeline delivers."""

            def __getattr__(self, name: str) -> Any:
                return getattr(inner, name)

            def update(self, x: Any, u: Any, step: int | None = None) -> Any:
                pairs.append((np.array(x, dtype=float), np.array(u, dtype=float)))
                return inner.update(x, u, step)

        records = bag.estimate_bag(problem, Recorder(), data)
        xs = np.array([p[0] for p in pairs]).reshape(-1, n)
        us = np.array([p[1] for p in pairs]).reshape(-1, m)
        steps = np.array([r.step for r in records], dtype=np.int64)
    else:
        from sioc_core.data import read_csv  # noqa: PLC0415

        steps, xs, us = read_csv(data, n, m)
    if xs.shape[0] < 2:
        msg = f'{data}: {xs.shape[0]} pair(s); the bound needs at least 2'
        raise SiocError(msg)
    return Trajectory(xs, us, steps, xs, f'{data} ({xs.shape[0]} pairs)', None)


# ------------------------------------------------------------------------ evaluation
@dataclass
class Result:
    """One model's bound, with the fit it was evaluated at (data) and the noise used."""

    model: str
    bound: CramerRaoBound | None
    reason: str = ''
    fit_scale: float | None = None
    fit_cost: float | None = None
    fit_success: bool | None = None


def _start_estimate(problem: Problem, traj: Trajectory) -> Array | None:
    """The robust estimator's last estimate over the data, without forgetting."""
    from sioc_core.robust import RobustSIOC  # noqa: PLC0415

    est = RobustSIOC(problem.model, problem.normalization, problem.box, forgetting=1.0)
    try:
        records = est.batch(traj.xs, traj.us, None if traj.steps is None else list(traj.steps))
    except (SiocError, ValueError):
        return None
    last = next((r.weights for r in reversed(records) if r.weights is not None), None)
    return None if last is None else np.asarray(last, dtype=float)


def evaluate(problem: Problem, traj: Trajectory, sigma_x: Array, sigma_u: Array,
             models: tuple[str, ...], estimate_scale: bool) -> list[Result]:
    """The bound under each model (at the truth for the demo, at a fit for data)."""
    from sioc_core.output_error import fit_output_error  # noqa: PLC0415

    out: list[Result] = []
    model = problem.model
    lqr_fit = None
    starts: list[Array] = []
    if traj.q is None:  # data: the fits' starts
        robust = _start_estimate(problem, traj)
        if robust is not None:
            starts.append(robust)
        if problem.linear is not None:  # the LQR model's fit, and a start for the PMP fit
            lqr_fit = fit_output_error(model, traj.xs, traj.us, sigma_x, sigma_u,
                                       problem.normalization, problem.box, traj.steps,
                                       q0=robust)
            starts.append(lqr_fit.q)
        if not starts:
            starts.append(np.full(model.n_f, problem.normalization.value)
                          if problem.normalization.index is not None else np.ones(model.n_f))
    for name in models:
        if name == 'lqr' and problem.linear is None:
            out.append(Result('lqr', None, 'not applicable: the LQR model needs a linear system'))
            continue
        try:
            out.append(_one(problem, traj, sigma_x, sigma_u, name, starts, lqr_fit,
                            estimate_scale))
        except NotApplicableError as exc:
            out.append(Result(name, None, f'not applicable: {exc}'))
    return out


def _one(problem: Problem, traj: Trajectory, sigma_x: Array, sigma_u: Array, name: str,
         starts: list[Array], lqr_fit: Any, estimate_scale: bool) -> Result:
    from sioc_core import crb as bound_of  # noqa: PLC0415
    from sioc_core.active import active_steps  # noqa: PLC0415

    model = problem.model
    if traj.q is not None:  # the demo: at the truth
        if name == 'pmp':
            bound = bound_of.crb_pmp(model, traj.q, traj.xs, traj.us, sigma_x, sigma_u,
                                     problem.normalization, problem.box)
        else:
            bound = bound_of.crb_lqr(model, traj.q, traj.xs[0], traj.xs.shape[0], sigma_x,
                                     sigma_u, problem.normalization, problem.box)
        return Result(name, bound)
    if name == 'lqr':
        fit = lqr_fit
        scale = fit.scale
        bound = fit.bound
        if estimate_scale:
            bound = bound_of.crb_lqr(model, fit.q, fit.x0, [len(r) for r in _runs(traj)],
                              scale * sigma_x, scale * sigma_u, problem.normalization,
                              problem.box)
        return Result(name, bound, fit_scale=scale, fit_cost=fit.cost, fit_success=fit.success)
    active = active_steps(traj.us, problem.box, sigma_u)
    best = None
    for q0 in starts:
        try:
            fit = bound_of.fit_pmp(model, traj.xs, traj.us, sigma_x, sigma_u, problem.normalization,
                            q0, problem.box, traj.steps, active)
        except NotApplicableError:
            continue
        if best is None or fit.cost < best.cost:
            best = fit
    if best is None:
        msg = 'the PMP fit failed from every start'
        raise NotApplicableError(msg)
    bound = best.bound
    if estimate_scale:
        bound = bound_of.crb_pmp(model, best.q, traj.xs, traj.us, best.scale * sigma_x,
                          best.scale * sigma_u, problem.normalization, problem.box,
                          traj.steps, active)
    return Result(name, bound, fit_scale=best.scale, fit_cost=best.cost,
                  fit_success=best.success)


def _runs(traj: Trajectory) -> list[range]:
    from sioc_core.active import interior_runs  # noqa: PLC0415

    return [range(a, b) for a, b in interior_runs(traj.xs.shape[0], None, traj.steps)]


# ------------------------------------------------------------------------ output
def _g(v: float) -> str:
    if not math.isfinite(v):
        return 'inf'
    return f'{v:.3g}'


def _title(name: str) -> str:
    return ('PMP model (first state and terminal costate free: no horizon assumed)'
            if name == 'pmp' else 'LQR model (infinite horizon known; x0 free)')


def as_dict(res: Result, target: float, known: int | None) -> dict[str, Any]:
    """JSON-ready summary of one model's result."""
    if res.bound is None:
        return {'model': res.model, 'applicable': False, 'reason': res.reason}
    b = res.bound
    med, p90 = (float(v) for v in b.efficient_error())
    factor = b.data_factor(target)
    weights = [{'label': lab, 'value': float(b.q[i]), 'std': float(b.std[i]),
                'rel_std': float(b.rel_std[i]), 'known': i == known,
                'data_factor': float(factor[i])} for i, lab in enumerate(b.labels)]
    dirs = [{'std': float(b.direction_std[j]), 'vector': [float(v) for v in b.directions[:, j]],
             'dominant': [[lab, share] for lab, share in b.dominant(j)]}
            for j in range(b.directions.shape[1])]

    def finite(v: object) -> object:
        return v if not isinstance(v, float) or math.isfinite(v) else None

    out: dict[str, Any] = {
        'model': res.model, 'applicable': True, 'rms': finite(b.rms),
        'efficient_median': finite(med), 'efficient_p90': finite(p90),
        'weights': [{k: finite(v) for k, v in w.items()} for w in weights],
        'covariance': [[float(v) for v in row] for row in b.covariance],
        'directions': [{**d, 'std': finite(d['std'])} for d in dirs],
        'unidentified': b.unidentified.shape[1], 'segments': [list(s) for s in b.segments],
        'measurements': b.measurements,
    }
    if res.fit_scale is not None:
        out['fit'] = {'cost': res.fit_cost, 'scale': res.fit_scale, 'success': res.fit_success}
    return out


def print_table(res: Result, target: float, known: int | None) -> None:
    """Human-readable table of one model's bound."""
    w = sys.stdout.write
    w(f'\n{_title(res.model)}\n')
    if res.bound is None:
        w(f'  {res.reason}\n')
        return
    b = res.bound
    med, p90 = b.efficient_error()
    if res.fit_scale is not None:
        w(f'  evaluated at the fit: residual scale {res.fit_scale:.3g} (about 1 when the '
          f'noise stds are right), converged {"yes" if res.fit_success else "no"}\n')
    if len(b.segments) > 1:
        w(f'  {len(b.segments)} runs: ' + ', '.join(f'{a}-{c - 1}' for a, c in b.segments) + '\n')
    wide = max(10, *(len(lab) + 1 for lab in b.labels))
    w(f"  {'weight':<{wide}}{'value':>11}{'std':>11}{'rel.std':>10}"
      f"   data x for rel.std {target:g}\n")
    factor = b.data_factor(target)
    for i, lab in enumerate(b.labels):
        if i == known:
            w(f'  {lab:<{wide}}{b.q[i]:>11.4g}{0:>11}{0:>10}   (known)\n')
            continue
        f = factor[i]
        need = _g(f) + (' (has enough)' if f <= 1.0 else '')
        w(f'  {lab:<{wide}}{b.q[i]:>11.4g}{_g(b.std[i]):>11}{_g(b.rel_std[i]):>10}   {need}\n')
    w(f'  relative rms sqrt(tr C_q)/|q| = {_g(b.rms)}; an efficient estimator: median '
      f'|e|/|q| {_g(med)}, p90 {_g(p90)}\n')
    if b.unidentified.shape[1]:
        w(f'  {b.unidentified.shape[1]} direction(s) of q carry no information at all\n')
    w('  weakest directions (std along it: dominant weights):\n')
    for j in range(min(WEAKEST, b.directions.shape[1])):
        dom = ', '.join(f'{lab} {share:+.2f}' for lab, share in b.dominant(j, 3))
        w(f'    {j + 1}. std {_g(b.direction_std[j])}: {dom}\n')


# ------------------------------------------------------------------------ command
def crb(config: str, data: str | None = None, sigma: float | None = None,
        model: str = 'both', fmt: str = 'table', target: float = 0.1, *,
        allow_code: bool = False) -> int:
    """Print the Cramér–Rao bound of the problem's demo trajectory or of ``data``."""
    from sioc_core.crb import relative_noise  # noqa: PLC0415
    from sioc_ros.pipeline.params import load_problem  # noqa: PLC0415

    problem = load_problem(config, allow_code=allow_code)
    traj = demo_trajectory(problem) if data is None else data_trajectory(problem, data)
    noise = problem.noise
    if sigma is not None:
        sx, su = relative_noise(traj.spread_xs, traj.us, sigma)
        noise_text = f'relative sigma = {sigma:g} (times the per-coordinate std of the pairs)'
    elif noise is None:
        raise ConfigError('noise.state_std', 'missing: give noise.state_std and '
                                             'noise.control_std in the problem file, or --sigma')
    else:
        sx, su = noise.state_std, noise.control_std
        noise_text = 'absolute stds from the noise section'
    estimate_scale = noise is not None and noise.scale == 'estimate'
    models = MODELS if model == 'both' else (model,)
    if model == 'lqr' and problem.linear is None:
        raise ConfigError('system.model', 'the LQR model (--model lqr) needs a linear '
                                          'system (system.A, system.B)')
    results = evaluate(problem, traj, sx, su, models, estimate_scale and data is not None)
    known = problem.normalization.index
    if fmt == 'json':
        doc = {'config': config, 'trajectory': traj.source, 'noise': noise_text,
               'sigma_x': sx.tolist(), 'sigma_u': su.tolist(), 'target': target,
               'models': {r.model: as_dict(r, target, known) for r in results}}
        sys.stdout.write(json.dumps(doc, indent=1) + '\n')
        return 0
    w = sys.stdout.write
    w(f'Cramer-Rao bound on q: {config}, {traj.source}\n')
    w(f'noise: {noise_text}\n  sigma_x = {_vec(sx)}\n  sigma_u = {_vec(su)}\n')
    if estimate_scale and data is None:
        w('  (noise.scale: estimate applies to data; the demo uses the stds as given)\n')
    for res in results:
        print_table(res, target, known)
    return 0


def _vec(v: Array) -> str:
    return '[' + ', '.join(f'{x:.3g}' for x in v) + ']'


def _run(args: argparse.Namespace) -> int:
    return crb(args.config, args.data, args.sigma, args.model, args.format, args.target,
               allow_code=args.allow_code)


def add_crb_parser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """Add ``sioc crb`` to the ``sioc`` parser."""
    p = subparsers.add_parser(
        'crb', help='Cramer-Rao bound on the weights (demo trajectory or data)',
        description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument('config')
    p.add_argument('--data', help='trajectory CSV or bag (default: the demo trajectory)')
    p.add_argument('--sigma', type=positive, metavar='S',
                   help='relative noise: S times the per-coordinate std of the pairs '
                        '(default: the noise section)')
    p.add_argument('--model', choices=('pmp', 'lqr', 'both'), default='both')
    p.add_argument('--format', choices=('table', 'json'), default='table')
    p.add_argument('--target', type=positive, default=0.1, metavar='R',
                   help='relative std the "data x" column aims at (default 0.1)')
    add_allow_code(p)
    p.set_defaults(run=_run)
    return p
