"""Property tests of the SIOC core (hypothesis): no exception escapes, certified is right.

Profiles: the default runs a few hundred examples (seconds); CI selects
``HYPOTHESIS_PROFILE=ci`` (``.ci/run``): 10⁴ examples of the main property, derandomised
so a CI run is reproducible. Run it by hand with::

    HYPOTHESIS_PROFILE=ci .venv/bin/python -m pytest test/core/test_sioc_properties.py -q
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from sioc_core import SIOC, Box, LinearModel, Normalization
from sioc_core.certificate import CertificateRule, Theorem1Monitor
from sioc_core.simulate import reference_lqr

_COMMON = {'deadline': None, 'suppress_health_check': [HealthCheck.too_slow]}
settings.register_profile('default', max_examples=150, **_COMMON)
settings.register_profile('ci', max_examples=10_000, derandomize=True, database=None,
                          print_blob=True, **_COMMON)
PROFILE = os.environ.get('HYPOTHESIS_PROFILE', 'default')
settings.load_profile(PROFILE)
CI = PROFILE == 'ci'
#: the main property runs the profile's count; the cheaper-to-state ones a fifth of it
SECONDARY = max(settings().max_examples // 5, 30)

WRONG = CertificateRule().tolerance
STEPS = 40


@dataclass
class Case:
    """A random problem and its noiseless closed-loop data."""

    model: LinearModel
    q: np.ndarray
    box: Box | None
    xs: np.ndarray
    us: np.ndarray
    method: str
    max_error: float


@st.composite
def cases(draw: st.DrawFn, kinds: tuple[str, ...] = ('diagonal',)) -> Case:
    """Random stable ``(A, B)``, weights, x0 and control box; noiseless LQR data."""
    n = draw(st.integers(1, 5), label='n')
    m = draw(st.integers(1, 3), label='m')
    kind = draw(st.sampled_from(kinds), label='kind')
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1), label='seed'))
    A = rng.normal(size=(n, n))
    A *= draw(st.floats(0.05, 0.999), label='spectral radius') / max(abs(np.linalg.eigvals(A)))
    B = rng.normal(size=(n, m)) * 10.0 ** draw(st.floats(-2, 2), label='log10 |B|')
    if m > 1 and draw(st.booleans(), label='rank-deficient B'):
        B[:, -1] = B[:, 0] * rng.normal()  # as in the paper's sim 1
    model = LinearModel(A, B, kind)
    spread = draw(st.floats(0, 2), label='log10 spread of q')
    q = 10.0 ** rng.uniform(-spread, spread, model.n_f)
    q /= q[-1]
    x0 = rng.normal(size=n) * 10.0 ** draw(st.floats(-3, 3), label='log10 |x0|')
    box = None
    sides = draw(st.sampled_from(['none', 'none', 'lower', 'upper', 'both']), label='box')
    if sides != 'none':
        scale = float(np.linalg.norm(x0)) * 10.0 ** draw(st.floats(-2, 1), label='log10 box')
        lo = -rng.uniform(0.1, 1.0, m) * scale if sides in ('lower', 'both') else None
        hi = rng.uniform(0.1, 1.0, m) * scale if sides in ('upper', 'both') else None
        box = Box(lo, hi)
    try:  # noiseless: optimal for q up to the final rounding (control.dlqr is not)
        xs, us = reference_lqr(model, q, x0, STEPS, box)
    except (ValueError, np.linalg.LinAlgError):
        assume(False)  # no stabilising Riccati solution
    method = draw(st.sampled_from(['rows'] * 4 + ['paper']), label='method')
    max_error = draw(st.sampled_from([1e-6, float('inf')]), label='max_error')
    return Case(model, q, box, xs, us, method, max_error)


def _estimator(case: Case) -> SIOC:
    return SIOC(case.model, Normalization(index=case.model.n_f - 1), case.box,
                method=case.method, max_error=case.max_error)  # type: ignore[arg-type]


def _rel(w: np.ndarray, q: np.ndarray) -> float:
    return float(np.linalg.norm(w - q) / np.linalg.norm(q))


@given(cases())
def test_update_never_raises_and_certified_estimates_are_right(case: Case) -> None:
    est = _estimator(case)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)  # huge/tiny scales may warn
        for k, (x, u) in enumerate(zip(case.xs, case.us, strict=True)):
            rec = est.update(x, u)  # any exception fails the property
            assert rec.step == k
            if rec.identified:
                assert rec.weights is not None
                assert rec.weights.shape == (case.model.n_f,)
                assert rec.error_bound <= case.max_error
            if rec.certified:
                assert rec.identified
                err = _rel(rec.weights, case.q)
                assert err <= WRONG, (f'certified estimate {err:.2e} from the truth at step '
                                      f'{k}: {rec}')
            rec.to_dict()  # the jsonl record must always be buildable


@settings(max_examples=SECONDARY)
@given(cases(kinds=('full',)))
def test_unidentifiable_features_are_never_certified(case: Case) -> None:
    """Full Q and R from one time-invariant gain: more unknowns than facts (n·m)."""
    n, m = case.model.n, case.model.m
    assume(n * (n + 1) // 2 + m * (m + 1) // 2 - 1 > n * m)
    est = _estimator(case)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)
        for x, u in zip(case.xs, case.us, strict=True):
            rec = est.update(x, u)
            if rec.certified:
                assert _rel(rec.weights, case.q) <= WRONG


_BAD = st.sampled_from(['nan_x', 'inf_u', 'huge', 'short_x', 'long_u', 'empty', 'nan_both'])


def _bad_pair(kind: str, n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    x, u = np.ones(n), np.ones(m)
    if kind == 'nan_x':
        x[0] = np.nan
    elif kind == 'inf_u':
        u[-1] = -np.inf
    elif kind == 'huge':
        x[-1] = 1e300
    elif kind == 'short_x':
        x = np.ones(n - 1)
    elif kind == 'long_u':
        u = np.ones(m + 1)
    elif kind == 'empty':
        x, u = np.zeros(0), np.zeros(0)
    else:
        x[:], u[:] = np.nan, np.nan
    return x, u


@settings(max_examples=SECONDARY)
@given(cases(), st.lists(st.tuples(st.integers(0, STEPS - 1), _BAD), max_size=8))
def test_bad_pairs_raise_valueerror_and_leave_the_state_unchanged(case: Case,
                                                                  bad: list) -> None:
    clean = [r.to_dict() for r in _estimator(case).batch(case.xs, case.us)]
    est = _estimator(case)
    n, m = case.model.n, case.model.m
    dirty = []
    for k, (x, u) in enumerate(zip(case.xs, case.us, strict=True)):
        for _ in [b for b in bad if b[0] == k]:
            bx, bu = _bad_pair(_[1], n, m)
            with pytest.raises(ValueError, match=r'pair|NaN'):
                est.update(bx, bu)
        dirty.append(est.update(x, u, step=k).to_dict())
    assert dirty == clean


@settings(max_examples=SECONDARY)
@given(cases(), st.integers(1, STEPS - 2))
def test_break_sequence_never_intersects_across_the_hole(case: Case, hole: int) -> None:
    est = _estimator(case)
    recs = est.batch(case.xs[:hole], case.us[:hole])
    est.break_sequence()
    rec = est.update(case.xs[hole + 1], case.us[hole + 1], step=hole + 1)
    assert rec.dim is None  # first pair of a new sequence (or a skip): no constraint yet
    assert rec.action in ('reinit', 'skip')
    assert len(recs) == hole


def test_theorem1_monitor_flags_a_promised_step_that_did_not_shrink() -> None:
    """Full-rank fu and Fu (Theorem 1 (a)): a step that keeps dim > 1 is a violation."""
    model = LinearModel(np.diag([0.5, 0.7]), np.eye(2))
    mon = Theorem1Monitor(model)
    Mt, S = model.stage_rows(np.ones(2), np.array([1.0, 2.0]))
    mon.observe(3, np.ones(2), np.array([1.0, 2.0]), Mt, S)
    mon.observe(2, np.ones(2), np.array([1.0, 2.0]), Mt, S)
    assert mon.violations == 0
    mon.observe(2, np.ones(2), np.array([1.0, 2.0]), Mt, S)
    assert mon.violations == 1
    mon.observe(2, np.ones(2), np.array([1.0, 0.0]), Mt, S)  # Fu(i)ᵀ rank deficient: no promise
    assert mon.violations == 1
    mon.start()
    assert mon.violations == 0


def test_theorem1_condition_b_is_claimed_only_while_the_deficit_is_below_m() -> None:
    """Rank-1 B with m = 2 (the paper's sim 1): only the first step is promised."""
    model = LinearModel(np.diag([0.5, 0.7, 0.9]), np.array([[1.0, 2.0], [0.5, 1.0],
                                                            [0.2, 0.4]]))
    mon = Theorem1Monitor(model)
    u = np.array([1.0, -1.0])
    Mt, S = model.stage_rows(np.ones(3), u)
    mon.observe(5, np.ones(3), u, Mt, S)  # start: deficit 1
    mon.observe(5, np.ones(3), u, Mt, S)  # deficit 1 < m = 2: promised, not kept
    assert mon.violations == 1
    mon.observe(5, np.ones(3), u, Mt, S)  # deficit 2: no promise any more
    assert mon.violations == 1


def test_certificate_rule_checks_in_order() -> None:
    from sioc_core.certificate import CHECKS, Evidence

    rule = CertificateRule()
    floor = 1e-13
    good = Evidence(spare=2, compared=True)
    ok = rule.verdict(1e6, 1e-16, 1e-9, 1e3, floor, 0, evidence=good)
    assert ok.certified and ok.reason == 'certified'
    assert tuple(ok.checks) == CHECKS and all(ok.checks.values())

    def first(*args: object, **kw: object) -> str:
        verdict = rule.verdict(*args, **kw)  # type: ignore[arg-type]
        failed = [name for name, passed in verdict.checks.items() if not passed]
        assert not verdict.certified and verdict.reason.startswith(failed[0])
        return failed[0]

    assert first(1e6, 1e-16, 1e-9, 1e3, floor, 0, 'paper', evidence=good) == 'numerics'
    assert first(10.0, 1e-16, 1e-9, 1e3, floor, 0, evidence=good) == 'rank'
    assert first(1e6, 1e-6, 1e-9, 1e3, floor, 0, evidence=good) == 'consistency'
    assert first(1e6, 1e-16, 1e-9, 1e3, floor, 2, evidence=good) == 'Theorem 1'
    assert first(1e6, 1e-16, 6e-7, 1e3, floor, 0, evidence=good) == 'conditioning'
    assert first(1e6, 1e-16, 1e-9, 1e3, floor, 0, in_range=False, evidence=good) == 'range'
    assert first(1e6, 1e-16, 1e-9, 1e3, floor, 0) == 'redundancy'  # no spare rows counted
    assert first(1e6, 1e-16, 1e-9, 1e3, floor, 0,
                 evidence=good._replace(compared=False)) == 'agreement'
    assert first(1e6, 1e-16, 1e-9, 1e3, floor, 0,
                 evidence=good._replace(off_dynamics=5, pairs=10)) == 'dynamics'
    assert first(1e6, 1e-16, 1e-9, 1e3, floor, 0,
                 evidence=good._replace(infeasible='negative weight')) == 'feasibility'
    # a relative precision scales the eps-level bound (first order)
    noisy = CertificateRule(data_precision=1e-9)
    assert noisy.scaled_bound(1e-9, noisy.precision(None, None)) > 1e-6
    assert noisy.scaled_bound(1e-14, noisy.precision(None, None)) < 1e-7


def test_paper_simulations_are_certified_and_right() -> None:
    from sioc_core.paper import run_simulation

    for name, at_least in (('sim1', 8), ('sim2', 6)):
        run = run_simulation(name)
        certified = [r for r in run.records if r.certified]
        assert len(certified) >= at_least
        for rec in certified:
            assert _rel(rec.weights, run.q_true) <= WRONG
        assert all(r.identified for r in certified)


def test_data_precision_key_reaches_the_certificate() -> None:
    from sioc_core.errors import ConfigError
    from sioc_core.paper import config_path
    from sioc_core.problem import problem_from_params
    from sioc_core.schema import load_params, validate

    flat = load_params(config_path('sim1'))
    assert problem_from_params(flat).estimator().precision is None
    flat['estimator.data_precision'] = 1e-9  # absolute, every coordinate of [x; u]
    est = problem_from_params(flat).estimator()
    assert est.precision is not None and est.precision.tolist() == [1e-9] * 5
    flat['estimator.data_precision'] = [1e-9, 1e-9, 1e-9, 1e-8, 1e-8]  # n + m values
    assert problem_from_params(flat).estimator().precision.tolist()[3] == 1e-8
    flat['estimator.data_precision'] = [1e-9, 1e-9]
    with pytest.raises(ConfigError, match='estimator.data_precision'):
        problem_from_params(flat).estimator()
    with pytest.raises(ConfigError, match='estimator.data_precision'):
        validate({**flat, 'estimator.data_precision': -1.0})
    from sioc_core.simulate import dlqr_gain, simulate_lqr

    flat['estimator.data_precision'] = 1e-9
    problem = problem_from_params(flat)
    est = problem.estimator()
    xs, us = simulate_lqr(problem.linear, dlqr_gain(problem.linear, problem.demo().q_true),
                          np.ones(3), 50)
    records = est.batch(xs, us)
    assert not any(r.certified for r in records)  # 1e-9 data: sim 1's bounds are too big
