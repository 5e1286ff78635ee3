"""A record's fields mean one thing for every method (sioc_core.records.Estimate).

Every method's records have the same top-level keys; what a method decides by is under
``stats``, by the names of the table in docs/comparison.md, which is parsed here so that
the docs and the code cannot drift.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from helpers_core import rel_err, sim_data

from sioc_core import crb
from sioc_core.noisy import NoisyPMP
from sioc_core.records import Estimate
from sioc_core.registry import METHODS

ROOT = Path(__file__).resolve().parents[2]
HEADING = "## The record's `stats`, per method"


def documented() -> dict[str, list[str]]:
    """``{method: [stats keys, in the table's order]}`` from docs/comparison.md."""
    text = (ROOT / 'docs' / 'comparison.md').read_text(encoding='utf-8')
    assert HEADING in text
    section = text.split(HEADING, 1)[1].split('\n## ', 1)[0]
    rows = [line for line in section.splitlines() if line.startswith('|')]
    assert rows[0].split('|')[2].strip() == '`stats` key' and set(rows[1]) <= set('|-')
    out: dict[str, list[str]] = {}
    for row in rows[2:]:
        methods, key = row.split('|')[1:3]
        for method in re.findall(r'`([^`]+)`', methods):
            out.setdefault(method, []).append(key.strip().strip('`'))
    return out


DOCUMENTED = documented()


def records(method: str) -> list[Estimate]:
    """Every method on the same 50 exact pairs of the paper's simulation 1."""
    problem, xs, us = sim_data('sim1', steps=51)
    xs, us = xs[:50], us[:50]
    if method == 'noisy':  # its noise declared: 1e-3 of the coordinates' spread
        sx, su = crb.relative_noise(xs, us, 1e-3)
        est = NoisyPMP(problem.model, problem.normalization, problem.box,
                       state_std=sx, control_std=su)
    else:
        est = problem.estimator(method)
    assert type(est).stats_keys == tuple(DOCUMENTED[method])
    return est.batch(xs, us)


def test_every_method_is_documented_once() -> None:
    assert set(DOCUMENTED) == set(METHODS)
    for method, keys in DOCUMENTED.items():
        assert len(set(keys)) == len(keys), (method, keys)


@pytest.mark.parametrize('method', sorted(METHODS))
def test_records_have_the_same_fields_and_the_documented_stats(method: str) -> None:
    recs = records(method)
    keys = DOCUMENTED[method]
    seen: set[str] = set()
    for rec in recs:
        d = json.loads(json.dumps(rec.to_dict()))  # the jsonl record
        assert list(d) == list(Estimate._fields)  # the same keys, whatever the method
        stats = rec.stats or {}
        assert list(stats) == [k for k in keys if k in stats], (rec.step, stats)
        assert all(isinstance(v, float) and not math.isnan(v) for v in stats.values())
        assert d['stats'] == (None if rec.stats is None else
                              {k: v if math.isfinite(v) else 1e308 for k, v in stats.items()})
        seen |= set(stats)
    assert seen == set(keys), f'{method}: documented {keys}, produced {sorted(seen)}'
    ids = [r for r in recs if r.identified]
    assert ids, method
    assert all(set(r.stats or {}) == set(keys) for r in ids)  # an identification: all of them
    for r in ids:  # the estimate is of the truth: the statistics were of real decisions
        assert rel_err(r.weights, np.array([1.0, 4.0, 2.0, 3.0, 1.0])) <= 1e-3, method


@pytest.mark.parametrize('method', sorted(METHODS))
def test_the_statistics_are_what_the_table_says(method: str) -> None:
    ids = [r for r in records(method) if r.identified]
    est = METHODS[method]
    first = ids[0].stats or {}
    if method in ('rows', 'paper'):
        assert first['sigma_ratio'] >= 1e3  # estimator.gap_min
        assert all(r.error_bound is not None for r in ids)
    else:  # only the row form computes the bound: the field is not another number
        assert all(r.error_bound is None for r in ids)
    if method == 'jin2021':
        assert first['kappa'] >= 45.0  # estimator.gamma
    if method == 'molloy2020':
        assert first['margin'] > 1.0
    if method == 'noisy':
        for r in ids:  # rel_std = sqrt(tr C)/‖q̂‖
            assert r.std is not None and r.weights is not None and r.covariance is not None
            want = math.sqrt(float(np.trace(r.covariance))) / float(np.linalg.norm(r.weights))
            assert (r.stats or {})['rel_std'] == pytest.approx(want, rel=1e-12)
    assert est.stats_keys[-1] in first
