"""The noisy-data estimator (sioc_core.noisy.NoisyPMP): real numbers on real data.

Noise convention of benchmarks/noise.py: std σ × the per-coordinate std of the
clean trajectory (K + 1 states, K controls), the states' noise drawn first.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers_core import rel_err, sim_data, sim_problem

from sioc_core import crb
from sioc_core.constraints import Box, Normalization
from sioc_core.errors import ConfigError
from sioc_core.examples import pendulum
from sioc_core.noisy import NoisyPMP, Tuning
from sioc_core.simulate import dlqr_gain, optimal_trajectory, random_system, simulate_lqr
from sioc_core.sioc import SIOC

Q_SIM = np.array([1.0, 4.0, 2.0, 3.0, 1.0])
#: The noisy estimator's relative floors (a noiseless row whitened as if its noise were
#: 1e-10 of its size; the rank fix of its solve): the perturbation exact data still get.
FLOOR = 1e-10


def clean(name: str, x0: list[float] | None = None, steps: int = 50,
          ) -> tuple[object, np.ndarray, np.ndarray]:
    """Problem, ``steps + 1`` clean states and ``steps`` controls of a paper simulation."""
    problem, xs, us = sim_data(name, x0, steps + 1)
    return problem, xs, us[:steps]


def noisy(xs: np.ndarray, us: np.ndarray, sigma: float, seed: int
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    sx, su = crb.relative_noise(xs, us, sigma)
    rng = np.random.default_rng(seed)
    xn = xs + rng.normal(size=xs.shape) * sx
    un = us + rng.normal(size=us.shape) * su
    return xn[:us.shape[0]], un, sx, su


def run(model, normalization, xs, us, sx, su, box=None, **kw):
    est = NoisyPMP(model, normalization, box, state_std=sx, control_std=su, **kw)
    return est, est.batch(xs, us)


# --------------------------------------------------------------------------- exactness
@pytest.mark.parametrize(('name', 'x0'), [('sim1', None), ('sim1', [-2.0, 0.5, 1.5]),
                                          ('sim2', None)])
@pytest.mark.parametrize('norm', [False, True])
def test_noise_free_data_give_the_exact_weights(name, x0, norm) -> None:
    problem, xs, us = clean(name, x0)
    sx, su = crb.relative_noise(xs, us, 1e-3)  # a declared noise level, data exact
    normalization = Normalization(norm=float(np.linalg.norm(Q_SIM))) if norm \
        else problem.normalization
    _est, recs = run(problem.model, normalization, xs[:50], us, sx, su, problem.box)
    assert recs[-1].identified
    # exact data: only the estimator's own relative floors (1e-10 of a row's size, in
    # the whitening and the regularised solve) perturb it. q̂ moves by κ per unit of
    # relative perturbation, κ = rel. std / rel. sigma (the std is linear in sigma):
    # measured 1e-12 (sim 1) and 3.8e-8 (sim 2) against 1e-10 κ = 6.6e-9 and 2.9e-5
    kappa = float(np.linalg.norm(recs[-1].std) / np.linalg.norm(recs[-1].weights)) / 1e-3
    assert rel_err(recs[-1].weights, Q_SIM) <= FLOOR * kappa


def test_noise_free_pendulum_is_exact() -> None:
    model = pendulum()
    q = np.array([2.0, 0.5, 1.0])
    xs, us = optimal_trajectory(model, q, np.array([1.5, 0.0]), 40)
    _est, recs = run(model, Normalization(index=2), xs, us, 1e-3, 1e-3)
    assert recs[-1].identified
    assert rel_err(recs[-1].weights, q) <= 1e-8


def test_dims_fall_like_sioc_on_noise_free_sim1() -> None:
    problem, xs, us = clean('sim1')
    sx, su = crb.relative_noise(xs, us, 1e-3)
    _est, recs = run(problem.model, problem.normalization, xs[:50], us, sx, su)
    exact = SIOC(problem.model, problem.normalization).batch(xs[:50], us)
    first = next(r.step for r in exact if r.identified)
    assert first == 5
    assert [r.dim for r in recs[1:first + 1]] == [r.dim for r in exact[1:first + 1]]
    assert [r.dim for r in exact[1:first + 1]] == [5, 4, 3, 2, 1]
    assert next(r.step for r in recs if r.identified) == first
    assert all(r.dim == 1 and r.identified for r in recs[first:])
    assert recs[0].dim == 6  # the first pair's stationarity: 2 of the 8 directions


# --------------------------------------------------------------------------- accuracy
def test_accuracy_near_the_efficient_error_on_sim1() -> None:
    problem, xs, us = clean('sim1')
    sx, su = crb.relative_noise(xs, us, 1e-3)
    bound = crb.crb_pmp(problem.model, Q_SIM, xs[:50], us, sx, su, problem.normalization)
    eff_median, eff_p90 = bound.efficient_error()
    errs = []
    for seed in range(16):
        xn, un, _, _ = noisy(xs, us, 1e-3, seed)
        _est, recs = run(problem.model, problem.normalization, xn, un, sx, su)
        errs.append(rel_err(recs[-1].weights, Q_SIM))
    assert np.median(errs) <= 1.5 * eff_median
    assert np.percentile(errs, 90) <= 1.5 * eff_p90
    # the covariance is the floor's: same rms within 25 %
    assert recs[-1].stats['rel_std'] == pytest.approx(bound.rms, rel=0.25)


def test_coverage_of_the_95_intervals_over_many_seeds() -> None:
    covered = []
    for seed in range(120):
        model, q, x0 = random_system(seed, n=2, m=1)
        xs, us = simulate_lqr(model, dlqr_gain(model, q), x0, 31)
        xn, un, sx, su = noisy(xs, us[:30], 1e-3, seed)
        _est, recs = run(model, Normalization(index=2), xn, un, sx, su)
        rec = recs[-1]
        covered += [bool(abs(rec.weights[i] - q[i]) <= 1.96 * rec.std[i]) for i in (0, 1)]
    assert 0.90 <= np.mean(covered) <= 0.98


def test_uncertainty_is_carried_on_every_record() -> None:
    problem, xs, us = clean('sim1')
    xn, un, sx, su = noisy(xs, us, 1e-4, 3)
    _est, recs = run(problem.model, problem.normalization, xn, un, sx, su)
    before = [r for r in recs if r.weights is None]
    after = [r for r in recs if r.weights is not None]
    assert before and after
    assert all(r.std is None and r.covariance is None for r in before)
    for r in after:
        assert r.std.shape == (5,) and r.covariance.shape == (5, 5)
        assert r.std[4] == 0.0 and np.all(r.covariance[4] == 0.0)  # the known element
        assert np.allclose(r.std, np.sqrt(np.diag(r.covariance)))
    d = json.loads(json.dumps(after[-1].to_dict()))
    assert len(d['std']) == 5 and len(d['covariance']) == 5
    assert after[-1].certified  # σ = 1e-4: rel rms std 0.0066 ≤ 0.025


# --------------------------------------------------------------------------- constraints
def test_singular_A_with_the_constraint_active() -> None:
    problem, xs, us = clean('sim2')
    active = np.flatnonzero(np.any(us <= -0.2 + 1e-9, axis=1))
    assert active.size >= 15  # sim 2's constraint is active on steps 16-34
    xn, un, sx, su = noisy(xs, us, 1e-5, 0)
    _est, recs = run(problem.model, problem.normalization, xn, un, sx, su, problem.box)
    assert all(recs[k].action == 'skip' for k in active)
    assert all('constraint' in recs[k].reason for k in active)
    rec = recs[-1]
    assert rec.identified and np.all(np.isfinite(rec.weights))
    # consistent with its own uncertainty (4 stds), and no certified-and-wrong estimate
    assert np.all(np.abs(rec.weights - Q_SIM) <= 4.0 * rec.std + 1e-12)
    assert not any(r.certified and rel_err(r.weights, Q_SIM) > 0.1 for r in recs)


def test_clipped_controller_noise_free_exact_and_noisy_consistent() -> None:
    problem = sim_problem('sim1')
    model = problem.linear
    bound = np.array([5.0, 8.0])  # the controls start at about (-11.5, -17.3)
    box = Box(u_min=-bound, u_max=bound)
    xs, us = simulate_lqr(model, dlqr_gain(model, Q_SIM), np.array([3.0, 1.0, -2.0]), 51, box)
    us = us[:50]
    clipped = np.any(np.abs(us) >= bound - 1e-12, axis=1)
    assert 3 <= clipped.sum() < 10
    sx, su = crb.relative_noise(xs, us, 1e-3)
    _est, recs = run(model, problem.normalization, xs[:50], us, sx, su, box)
    assert rel_err(recs[-1].weights, Q_SIM) <= 1e-8
    assert recs[0].action == 'reinit'  # the first pair (clipped too)
    assert [r.action == 'skip' for r in recs[1:]] == list(clipped[1:])
    inside = 0
    for seed in range(8):
        xn, un, _, _ = noisy(xs, us, 1e-3, seed)
        _est, recs = run(model, problem.normalization, xn, un, sx, su, box)
        rec = recs[-1]
        inside += bool(np.all(np.abs(rec.weights - Q_SIM) <= 4.0 * rec.std + 1e-12))
    assert inside >= 7


# --------------------------------------------------------------------------- nonlinear
def test_pendulum_noisy_within_its_uncertainty() -> None:
    model = pendulum()
    q = np.array([2.0, 0.5, 1.0])
    xs, us = optimal_trajectory(model, q, np.array([1.5, 0.0]), 40)
    xs_all = np.vstack((xs, model.f(xs[-1], us[-1])))
    z2 = []
    for seed in range(6):
        xn, un, sx, su = noisy(xs_all, us, 1e-3, seed)
        _est, recs = run(model, Normalization(index=2), xn, un, sx, su)
        rec = recs[-1]
        d = (rec.weights - q)[:2]
        z2.append(float(d @ np.linalg.solve(rec.covariance[:2, :2], d)))
        assert rel_err(rec.weights, q) < 0.05
    assert np.median(z2) < 6.0  # χ²₂: median 1.39, p99 9.2


# --------------------------------------------------------------------------- scale, norm
def test_estimated_scale_recovers_the_noise_factor() -> None:
    problem, xs, us = clean('sim1')
    scales, covered = [], []
    for seed in range(12):
        xn, un, sx, su = noisy(xs, us, 1e-3, seed)
        est, recs = run(problem.model, problem.normalization, xn, un, sx / 4.0, su / 4.0,
                        scale='estimate')
        scales.append(est.s)
        rec = recs[-1]
        assert est.dof == 5 * 50 - (4 + 3 + 3)  # (n+m)K − (free weights, x0, last costate)
        covered += [bool(abs(rec.weights[i] - Q_SIM[i]) <= 1.96 * rec.std[i]) for i in range(4)]
    assert np.median(scales) == pytest.approx(4.0, rel=0.05)
    assert min(scales) > 3.0 and max(scales) < 5.0
    assert np.mean(covered) >= 0.85
    # the given scale keeps s = 1 and reports a misfit instead
    est, recs = run(problem.model, problem.normalization, xn, un, sx / 4.0, su / 4.0)
    assert est.s == 1.0 and recs[-1].stats['rss_per_dof'] > 10.0 and not recs[-1].certified


def test_known_norm_gives_the_projected_covariance() -> None:
    problem, xs, us = clean('sim1', [-2.0, 0.5, 1.5])
    norm = float(np.linalg.norm(Q_SIM))
    z2 = []
    for seed in range(12):
        xn, un, sx, su = noisy(xs, us, 1e-3, seed)
        _est, recs = run(problem.model, Normalization(norm=norm), xn, un, sx, su)
        rec = recs[-1]
        assert np.linalg.norm(rec.weights) == pytest.approx(norm)
        assert np.abs(rec.covariance @ rec.weights).max() <= 1e-10 * norm  # tangent only
        T = crb.tangent_basis(Normalization(norm=norm), rec.weights)
        d = T.T @ (rec.weights - Q_SIM)
        z2.append(float(d @ np.linalg.solve(T.T @ rec.covariance @ T, d)))
    assert 1.5 < np.median(z2) < 6.0  # χ²₄: median 3.36


# --------------------------------------------------------------------------- changes
def test_change_of_weights_is_detected_and_the_new_ones_reached() -> None:
    problem = sim_problem('sim1')
    model = problem.linear
    q_b = np.array([3.0, 1.0, 1.0, 1.0, 1.0])
    xa, ua = simulate_lqr(model, dlqr_gain(model, Q_SIM), np.ones(3), 50)
    xb, ub = simulate_lqr(model, dlqr_gain(model, q_b), np.array([1.0, -1.0, 1.0]), 51)
    xs = np.vstack((xa, xb))  # q changes with a new motion at pair 50
    us = np.vstack((ua, ub[:50]))
    for seed in range(3):
        xn, un, sx, su = noisy(xs, us, 1e-3, seed)
        _est, recs = run(model, problem.normalization, xn, un, sx, su)
        changes = [(r.step, r.reason) for r in recs if r.reason.startswith('change detected')]
        assert len(changes) == 1
        step, reason = changes[0]
        assert 50 <= step <= 56 and reason.endswith('from step 50')
        assert recs[step].weights is None  # the stale estimate is withdrawn
        rec = recs[-1]
        assert np.all(np.abs(rec.weights - q_b) <= 4.0 * rec.std + 1e-12)
        assert rel_err(rec.weights, q_b) < 0.5  # q_x2's floor on these 50 pairs: 0.28


def test_no_false_alarm_on_constant_weights() -> None:
    problem, xs, us = clean('sim1')
    alarms = tested = 0
    for seed in range(96):
        xn, un, sx, su = noisy(xs, us, 1e-3, 1000 + seed)
        _est, recs = run(problem.model, problem.normalization, xn, un, sx, su)
        alarms += sum(r.reason.startswith('change detected') for r in recs)
        tested += sum(r.identified for r in recs)
    # Tuning.alpha = 1e-4 per pair: at most 0.5 expected here; 0 observed on these seeds
    assert tested > 96 * 30
    assert alarms == 0


def test_a_state_jump_starts_a_new_sequence_not_a_change() -> None:
    problem, xs, us = clean('sim1')
    xs2, us2 = simulate_lqr(problem.model, dlqr_gain(problem.model, Q_SIM),
                            np.array([-1.0, 0.5, 2.0]), 30)
    X = np.vstack((xs[:50], xs2))
    U = np.vstack((us, us2))
    xn, un, sx, su = noisy(np.vstack((X, X[-1])), U, 1e-3, 0)
    _est, recs = run(problem.model, problem.normalization, xn, un, sx, su)
    assert recs[50].action == 'reinit' and 'new sequence' in recs[50].reason
    assert not any(r.reason.startswith('change detected') for r in recs)
    assert recs[-1].identified


# --------------------------------------------------------------------------- interface
def test_break_sequence_reset_and_batch_steps() -> None:
    problem, xs, us = clean('sim1')
    xn, un, sx, su = noisy(xs, us, 1e-4, 0)
    est = NoisyPMP(problem.model, problem.normalization, state_std=sx, control_std=su)
    steps = list(range(25)) + list(range(30, 55))  # a hole between 24 and 30
    recs = est.batch(xn, un, steps)
    assert recs[25].action == 'reinit' and recs[25].step == 30
    assert recs[-1].identified and rel_err(recs[-1].weights, Q_SIM) < 0.02
    est.reset()
    assert est.q is None and est.k == 0 and est.R.shape[0] == 0
    again = est.batch(xn, un, steps)
    assert np.array_equal(again[-1].weights, recs[-1].weights)


def test_bounded_memory_and_state_unchanged_by_a_bad_pair() -> None:
    problem, xs, us = clean('sim1')
    xn, un, sx, su = noisy(xs, us, 1e-3, 0)
    est = NoisyPMP(problem.model, problem.normalization, state_std=sx, control_std=su)
    for _ in range(3):
        est.batch(xn, un)
        est.break_sequence()
    tun = Tuning()  # settled: pairs leave the window tun.lag at a time
    assert tun.window <= est.kept < tun.window + tun.lag
    k, R = est.k, est.R.copy()
    with pytest.raises(ValueError, match='len'):
        est.update(np.ones(2), np.ones(2))
    with pytest.raises(ValueError, match='NaN'):
        est.update(np.array([np.nan, 0.0, 0.0]), np.ones(2))
    assert est.k == k and np.array_equal(est.R, R)


@pytest.mark.parametrize(('kw', 'name'), [
    ({'state_std': [1e-3, 1e-3]}, 'state_std'),
    ({'state_std': -1.0}, 'state_std'),
    ({'state_std': 'abc'}, 'state_std'),
    ({'control_std': [0.0, 1.0]}, 'control_std'),
    ({'control_std': np.inf}, 'control_std'),
    ({'scale': 'free'}, 'scale'),
])
def test_bad_constructor_values_name_the_argument(kw, name) -> None:
    problem = sim_problem('sim1')
    args = {'state_std': 1e-3, 'control_std': 1e-3, **kw}
    with pytest.raises(ValueError, match=name):
        NoisyPMP(problem.model, problem.normalization, **args)
    with pytest.raises(ValueError, match='index'):
        NoisyPMP(problem.model, Normalization(index=7), state_std=1.0, control_std=1.0)


def test_from_params_reads_the_noise_section() -> None:
    problem = sim_problem('sim1')
    params = dict(problem.params)
    params.update({'noise.state_std': np.array([1e-3]),
                   'noise.control_std': np.array([1e-4, 2e-4]), 'noise.scale': 'estimate'})
    est = NoisyPMP.from_params(problem.model, problem.normalization, None, params)
    assert np.allclose(est.sigma_x, 1e-3) and np.allclose(est.sigma_u, [1e-4, 2e-4])
    assert est.scale == 'estimate'
    for key, value in (('noise.state_std', None), ('noise.control_std', np.array([1.0] * 3)),
                       ('noise.state_std', np.array([-1.0])), ('noise.scale', 'x')):
        bad = {**params, key: value}
        with pytest.raises(ConfigError, match=key.replace('.', r'\.')):
            NoisyPMP.from_params(problem.model, problem.normalization, None, bad)


# --------------------------------------------------------------------------- hard cases
def test_never_certified_and_wrong_where_the_data_barely_determine_q() -> None:
    """σ = 1e-2 on the random family: where the data pin q down to no better than ±10 %
    the likelihood can have a second mode with a small local std (seed 63: error 0.98,
    relative std 0.02). Older pairs then sit in the prior linearised far from it: no
    certificate."""
    certified, wrong = 0, []
    for seed in range(96):
        model, q, x0 = random_system(seed)
        xs, us = simulate_lqr(model, dlqr_gain(model, q), x0, 61)
        xn, un, sx, su = noisy(xs, us[:60], 1e-2, seed)
        _, records = run(model, Normalization(index=5), xn, un, sx, su)
        for rec in records:
            if rec.certified:
                certified += 1
                if rel_err(rec.weights, q) > 0.1:
                    wrong.append((seed, rec.step, rel_err(rec.weights, q)))
    assert not wrong, wrong[:5]
    assert certified > 1000  # the well-determined runs are still certified (1554 of 5760)


@pytest.mark.parametrize('seed', range(1020, 1024))
def test_twenty_states_from_lqr_episodes(seed: int) -> None:
    """n = 20, m = 2: one 40-pair episode determines q only to ±150 % (its CRB), six
    reach 0.1 % at σ = 1e-4. The window grows while the estimate is not settled, so no
    pair enters the prior linearised at an undetermined q."""
    model, q, _ = random_system(seed, n=20, m=2)
    gain = dlqr_gain(model, q)
    rng = np.random.default_rng(seed)
    runs = [simulate_lqr(model, gain, rng.normal(size=20), 40) for _ in range(6)]
    X, U = np.concatenate([r[0] for r in runs]), np.concatenate([r[1] for r in runs])
    sx, su = 1e-4 * X.std(axis=0), 1e-4 * U.std(axis=0)
    est = NoisyPMP(model, Normalization(index=21), state_std=sx, control_std=su)
    for xs, us in runs:
        est.break_sequence()
        for x, u in zip(xs + rng.normal(size=xs.shape) * sx,
                        us + rng.normal(size=us.shape) * su, strict=True):
            rec = est.update(x, u)
    assert rec.weights is not None and rel_err(rec.weights, q) < 0.01
    assert est.kept <= Tuning().window_max


def test_urdf_robot_noise_through_the_dynamics_is_not_a_jump() -> None:
    """Double pendulum (URDF, dt = 0.01): the control noise reaches the next state through
    ``∂f/∂u`` (≈ 10⁻³ here against σ_x = 10⁻⁵). The jump rule weighs it in, so one episode
    is one sequence, and the estimate lands within its std of the truth."""
    from sioc_core.robots import URDFModel, example_urdf, plan_episode

    model = URDFModel(example_urdf('double_pendulum'), 0.01)
    q = np.array([1.5, 1.2, 0.3, 0.2, 0.05, 0.02])
    ep = plan_episode(model, q, np.array([0.6, -0.4, 0.0, 0.0]), 60)
    assert ep.converged
    sx, su = np.full(4, 1e-5), np.full(2, 1e-4)
    z2 = []
    for seed in range(4):
        rng = np.random.default_rng(seed)
        xn = ep.xs + rng.normal(size=ep.xs.shape) * sx
        un = ep.us + rng.normal(size=ep.us.shape) * su
        _, records = run(model, Normalization(index=4, value=0.05), xn, un, sx, su)
        assert [r.step for r in records if r.action == 'reinit'] == [0]
        last = records[-1]
        assert last.identified and last.weights is not None
        free = [0, 1, 2, 3, 5]
        d = (last.weights - q)[free]
        z2.append(float(d @ np.linalg.solve(last.covariance[np.ix_(free, free)], d)))
    assert np.median(z2) < 15.1  # χ²_5 at 0.99: the errors are those the covariance says
