"""SIOC estimator on the paper's simulations and on the cases that must not identify."""

from __future__ import annotations

import numpy as np
import pytest
from helpers_core import cycles, rel_err, sim_data

from sioc_core import SIOC, Box, LinearModel, Normalization, batch
from sioc_core.certificate import CertificateRule
from sioc_core.models import quadratic_weights
from sioc_core.simulate import dlqr_gain, finite_horizon_lqr, simulate_lqr

X0S = [[1.0, 1.0, 1.0], [2.0, -1.0, 0.5], [-1.0, 2.0, 1.0], [0.5, 0.5, -2.0],
       [0.0, 0.0, 1.0], [3.0, 2.0, 1.0]]


def test_sim1_dimensions_per_cycle() -> None:
    problem, xs, us = sim_data('sim1')
    records = problem.estimator().batch(xs, us)
    assert records[0].dim is None and records[0].action == 'reinit'
    dims = cycles(records)
    assert dims[0] == [5, 4, 3, 2, 1]
    # every later cycle restarts from the identifying step: 4 more steps
    for later in dims[1:-1]:
        assert later == [4, 3, 2, 1]
    assert len(dims) >= 10
    assert all(r.steps_in_cycle == 4 for r in records if r.identified)


def test_sim2_dimensions_per_cycle() -> None:
    problem, xs, us = sim_data('sim2', x0=[1.0, 1.0, 1.0], clip=False)
    unconstrained = SIOC(problem.model, problem.normalization)
    dims = cycles(unconstrained.batch(xs, us))
    assert dims[0] == [4, 2, 1]
    for later in dims[1:-1]:
        assert later == [2, 1]


@pytest.mark.parametrize('x0', X0S)
def test_sim1_accuracy_rows(x0: list[float]) -> None:
    problem, xs, us = sim_data('sim1', x0)
    q = problem.demo().q_true
    records = problem.estimator('rows').batch(xs, us)
    errors = [rel_err(r.weights, q) for r in records
              if r.identified and np.linalg.norm(xs[r.step]) > 1e-3]
    assert len(errors) >= 5  # ill-conditioned cycles are not published (error_bound)
    assert max(errors) <= 1e-7


@pytest.mark.parametrize('x0', X0S)
def test_sim2_accuracy_rows(x0: list[float]) -> None:
    problem, xs, us = sim_data('sim2', x0, clip=False)
    q = problem.demo().q_true
    est = SIOC(problem.model, problem.normalization)  # unconstrained data
    errors = [rel_err(r.weights, q) for r in est.batch(xs, us)
              if r.identified and np.linalg.norm(xs[r.step]) > 1e-3]
    assert len(errors) >= 10
    assert max(errors) <= 1e-6


def _condition(H: np.ndarray) -> float:
    """``σ_1 / σ_r`` of ``H`` over its numerical rank r (MATLAB's tolerance)."""
    s = np.linalg.svd(H, compute_uv=False)
    s = s[s > max(H.shape) * np.finfo(float).eps * s[0]]
    return float(s[0] / s[-1])


@pytest.mark.parametrize('name', ['sim1', 'sim2'])
def test_paper_method_within_its_accuracy(name: str) -> None:
    """The literal eqs. (10)-(16) numerics, within a bound from the cycle's conditioning.

    The certificate's bound (``error_bound``) sees only an eps-perturbation of the final
    ``Y`` (eq. 16); the paper's chain also computes, at every step i of the cycle,
    ``Θ_i = I − H_i⁺H_i`` (eq. 11) and the N-column bases of its complements, each to
    within ``eps · cond(H_i)``. To first order the error is then at most
    ``bound · N · Σ_i cond(H_i)``, times the certificate's safety factor (measured: at
    most 2.7 / N, sim 2, and 7.2 / N, sim 1, of it with OpenBLAS's Haswell and
    Sandybridge kernels; as a plain number, up to 2e-4 on sim 2).
    """
    safety = CertificateRule().safety
    for x0 in X0S[:3]:
        problem, xs, us = sim_data(name, x0, clip=False)
        q = problem.demo().q_true
        est = SIOC(problem.model, problem.normalization, method='paper', max_error=np.inf)
        conds: list[float] = []
        start, intersect = est.omega.start, est.omega.intersect

        def on_start(H, start=start, conds=conds):
            conds[:] = [_condition(H)]
            start(H)

        def on_intersect(M, S, H, intersect=intersect, conds=conds):
            conds.append(_condition(H))
            intersect(M, S, H)

        est.omega.start, est.omega.intersect = on_start, on_intersect
        checked, size = 0, problem.model.n + problem.model.n_f
        records = []
        for k, (x, u) in enumerate(zip(xs, us, strict=True)):
            r = est.update(x, u, step=k)
            records.append(r)
            if r.identified and np.linalg.norm(x) > 1e-3:
                limit = safety * r.error_bound * size * sum(conds)
                assert rel_err(r.weights, q) <= limit, (x0, k, rel_err(r.weights, q), limit)
                checked += 1
        assert checked
        rows = SIOC(problem.model, problem.normalization, max_error=np.inf).batch(xs, us)
        # same dimension sequence as the row form on these systems
        assert [r.dim for r in records][:12] == [r.dim for r in rows][:12]


def test_constraint_skip_and_reinit() -> None:
    problem, xs, us = sim_data('sim2')  # x0 of config/sim2.yaml: active on steps 16-34
    assert problem.box is not None
    active = [not problem.box.interior(u) for u in us]
    assert any(active) and not active[0] and not active[-1]
    records = problem.estimator().batch(xs, us)
    for k, rec in enumerate(records):
        if active[k]:
            assert rec.action == 'skip' and rec.dim is None and not rec.identified
        elif k > 0 and active[k - 1]:
            assert rec.action == 'reinit' and rec.dim is None
        elif k > 0:
            assert rec.action == 'intersect'
    first_after = next(k for k in range(1, len(us)) if active[k - 1] and not active[k])
    dims_after = [r.dim for r in records[first_after + 1:first_after + 4]]
    assert dims_after == [4, 2, 1]  # a fresh cycle, as at the start
    q = problem.demo().q_true
    after = [r for r in records[first_after:] if r.identified]
    assert after and max(rel_err(r.weights, q) for r in after) <= 1e-6


def test_constraint_tolerance_treats_clipped_as_active() -> None:
    box = Box(u_min=np.array([-0.2, -0.2]), tolerance=1e-9)
    assert not box.interior(np.array([-0.2 + 1e-12, 0.0]))
    assert box.interior(np.array([-0.19, 0.0]))
    upper = Box(u_max=np.array([np.inf, 1.0]))
    assert upper.interior(np.array([1e9, 0.5])) and not upper.interior(np.array([0.0, 1.0]))


def test_norm_normalisation_and_sign() -> None:
    problem, xs, us = sim_data('sim1')
    q = problem.demo().q_true
    est = SIOC(problem.model, Normalization(norm=float(np.linalg.norm(q))))
    ids = [r for r in est.batch(xs, us) if r.identified]
    assert len(ids) >= 8
    for r in ids:
        assert rel_err(r.weights, q) <= 1e-7  # never −q: the cost stays non-negative
    feats = problem.model.F(xs[3], us[3])
    v = -q / np.linalg.norm(q)  # a null vector of the wrong sign
    flipped = Normalization(norm=2.0).apply(v, feats)
    assert flipped is not None
    assert flipped @ feats > 0 and np.isclose(np.linalg.norm(flipped), 2.0)


def test_index_normalisation_value() -> None:
    problem, xs, us = sim_data('sim1')
    q = problem.demo().q_true
    est = SIOC(problem.model, Normalization(index=0, value=2.0))
    ids = [r for r in est.batch(xs, us) if r.identified]
    assert ids and all(rel_err(r.weights, 2.0 * q) <= 1e-7 for r in ids)


def test_batch_equals_online_and_records_are_o1_state() -> None:
    problem, xs, us = sim_data('sim1')
    est = problem.estimator()
    online = [est.update(x, u) for x, u in zip(xs, us, strict=True)]
    offline = batch(problem.estimator(), xs, us)
    for a, b in zip(online, offline, strict=True):
        assert (a.step, a.action, a.dim, a.identified) == (b.step, b.action, b.dim, b.identified)
        if a.weights is not None:
            np.testing.assert_allclose(a.weights, b.weights, rtol=0, atol=1e-14)
    assert est.R.shape[0] <= est.N and est.R.shape[1] == est.N


def test_missing_step_starts_a_new_sequence() -> None:
    problem, xs, us = sim_data('sim1')
    steps = np.r_[0:10, 12:50]  # steps 10, 11 missing
    keep = np.r_[0:10, 12:50]
    records = problem.estimator().batch(xs[keep], us[keep], steps)
    after_hole = records[10]
    assert after_hole.step == 12 and after_hole.action == 'reinit' and after_hole.dim is None
    assert records[11].dim == 5  # fresh cycle from the first H after the hole


def test_bad_pairs_raise_and_leave_state_unchanged() -> None:
    problem, xs, us = sim_data('sim1')
    clean = problem.estimator().batch(xs, us)
    est = problem.estimator()
    out = []
    for k, (x, u) in enumerate(zip(xs, us, strict=True)):
        if k == 3:
            for bad in ((x[:2], u), (x, np.array([np.nan, 0.0])), (np.full(3, np.inf), u),
                        (np.full(3, 1e300), u)):
                with pytest.raises(ValueError, match='pair'):
                    est.update(*bad)
        out.append(est.update(x, u))
    assert [r.dim for r in out] == [r.dim for r in clean]
    np.testing.assert_allclose(out[-1].weights, clean[-1].weights, rtol=0, atol=0)


def _random_system(n: int, m: int, seed: int, kind: str = 'diagonal') -> LinearModel:
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    A *= 0.9 / max(abs(np.linalg.eigvals(A)))
    return LinearModel(A, rng.normal(size=(n, m)), kind)  # type: ignore[arg-type]


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_full_features_lti_lqr_cannot_identify(seed: int) -> None:
    # the data are generated by K alone (n·m numbers): dim settles at 3, nothing published
    model = _random_system(3, 2, seed, 'full')
    q = np.array([2.0, 0.3, -0.2, 1.5, 0.1, 1.0, 1.2, 0.2, 1.0])  # Q, R positive definite
    Q, R = quadratic_weights(q, 3, 2, 'full')
    assert min(np.linalg.eigvalsh(Q)) > 0 and min(np.linalg.eigvalsh(R)) > 0
    xs, us = simulate_lqr(model, dlqr_gain(model, q), np.array([1.0, -2.0, 0.5]), 60)
    est = SIOC(model, Normalization(index=model.n_f - 1))
    records = est.batch(xs, us)
    dims = [r.dim for r in records if r.dim is not None]
    assert dims[-20:] == [3] * 20
    assert not any(r.identified for r in records)
    assert all(r.weights is None for r in records)


def test_full_features_lti_finite_horizon_stays_honest() -> None:
    # time-varying gains, yet the cycle equations keep a 2-D invariant family here
    model = _random_system(3, 2, 7, 'full')
    q = np.array([2.0, 0.3, -0.2, 1.5, 0.1, 1.0, 1.2, 0.2, 1.0])
    xs, us = finite_horizon_lqr(model, q, np.array([1.0, -2.0, 0.5]), 20)
    records = SIOC(model, Normalization(index=model.n_f - 1)).batch(xs, us)
    assert min(r.dim for r in records if r.dim is not None) >= 2
    assert not any(r.identified for r in records)


def test_max_cycle_steps_bounds_a_cycle_that_never_identifies() -> None:
    model = _random_system(3, 2, 0, 'full')
    q = np.array([2.0, 0.3, -0.2, 1.5, 0.1, 1.0, 1.2, 0.2, 1.0])
    gain = dlqr_gain(model, q)
    rng = np.random.default_rng(0)
    est = SIOC(model, Normalization(index=8), max_cycle_steps=15)
    longest = 0
    for _ in range(6):  # re-excited episodes, one long stream without holes
        xs, us = simulate_lqr(model, gain, rng.normal(size=3), 40)
        for x, u in zip(xs, us, strict=True):
            rec = est.update(x, u)
            longest = max(longest, rec.steps_in_cycle)
            assert est.R.shape[0] <= est.N
    assert longest == 15
