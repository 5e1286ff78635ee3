"""sioc_ros.pipeline.pool on Gaussian draws: calibrated tests, both normalisations.

Each fleet is K estimates drawn exactly from N(q0, C_i) in the free coordinates, with a
random, ill-conditioned C_i per recording (condition number up to 1e6, as the noisy
estimator's are), so the tests' sizes are known: the homogeneity test rejects a fleet
that shares q0 with probability `level`, and the Bonferroni flags list any recording with
probability at most `level`. Rates are checked over many fleets within 4 binomial std.
"""

from __future__ import annotations

import io
import sys

import numpy as np
import pytest

from sioc_core.constraints import Normalization
from sioc_core.paper import config_path
from sioc_ros.fleet.run import FleetError, FleetOptions, run_fleet
from sioc_ros.pipeline.pool import free_basis, pool

N_F = 5
Q0 = np.array([1.0, 4.0, 2.0, 3.0, 1.0])


def _covariance(rng: np.random.Generator, r: int) -> np.ndarray:
    basis, _ = np.linalg.qr(rng.normal(size=(r, r)))
    scales = 10.0 ** rng.uniform(-6, 0, r) * 1e-2
    return (basis * scales) @ basis.T


def _fleet_index(rng: np.random.Generator, k: int, offset: dict[int, np.ndarray]):
    """Estimates with q[4] = 1 known: covariance 0 in row and column 4."""
    qs, cs = [], []
    for i in range(k):
        c = np.zeros((N_F, N_F))
        c[:4, :4] = _covariance(rng, 4)
        q = Q0.copy()
        q[:4] += rng.multivariate_normal(np.zeros(4), c[:4, :4]) + offset.get(i, 0.0)
        qs.append(q)
        cs.append(c)
    return qs, cs


def _fleet_norm(rng: np.random.Generator, k: int, offset: dict[int, np.ndarray]):
    """Estimates with ‖q‖ = 1 known: covariance in the tangent plane at q0."""
    u0 = Q0 / np.linalg.norm(Q0)
    basis, _ = free_basis(Normalization(norm=1.0), u0[None, :])
    qs, cs = [], []
    for i in range(k):
        s = _covariance(rng, N_F - 1)
        z = rng.multivariate_normal(np.zeros(N_F - 1), s) + offset.get(i, 0.0)
        q = u0 + basis @ z
        qs.append(q / np.linalg.norm(q))
        cs.append(basis @ s @ basis.T)
    return qs, cs


def test_free_basis_of_both_normalisations() -> None:
    u, c = free_basis(Normalization(index=4, value=2.0), Q0[None, :])
    assert u.shape == (5, 4) and np.array_equal(c, [0, 0, 0, 0, 2.0])
    assert np.allclose(u.T @ u, np.eye(4)) and not u[4].any()
    u, c = free_basis(Normalization(norm=3.0), np.array([Q0, 2 * Q0]))
    assert u.shape == (5, 4) and np.allclose(u.T @ u, np.eye(4), atol=1e-12)
    assert np.allclose(u.T @ Q0, 0.0, atol=1e-12)
    assert np.isclose(np.linalg.norm(c), 3.0) and np.allclose(c / 3.0, Q0 / np.linalg.norm(Q0))


@pytest.mark.slow
@pytest.mark.parametrize(('make', 'normalization'), [
    (_fleet_index, Normalization(index=4, value=1.0)),
    (_fleet_norm, Normalization(norm=1.0)),
])
def test_the_tests_have_their_stated_size(make, normalization) -> None:
    rng = np.random.default_rng(7)
    fleets, k, level = 200, 40, 0.05
    rejected = flagged = 0
    for _ in range(fleets):
        qs, cs = make(rng, k, {})
        p = pool(qs, cs, normalization, level)
        rejected += not p.homogeneous
        flagged += bool(p.differs.any())
        assert p.dof == (k - 1) * 4 and p.free == 4
    expected, sd = fleets * level, np.sqrt(fleets * level * (1 - level))
    assert abs(rejected - expected) < 4 * sd, rejected
    assert flagged < expected + 4 * sd, flagged  # Bonferroni: at most `level`


@pytest.mark.parametrize(('make', 'normalization'), [
    (_fleet_index, Normalization(index=4, value=1.0)),
    (_fleet_norm, Normalization(norm=1.0)),
])
def test_the_pool_finds_q0_and_flags_only_the_offset_ones(make, normalization) -> None:
    rng = np.random.default_rng(11)
    k = 60
    qs, cs = make(rng, k, {})
    odd = {5: None, 17: None, 42: None}
    for i in odd:  # 30 std along the recording's best-determined direction
        w, v = np.linalg.eigh(free_basis(normalization, np.array(qs))[0].T @ cs[i]
                              @ free_basis(normalization, np.array(qs))[0])
        odd[i] = 30 * np.sqrt(w[0]) * v[:, 0]
    rng = np.random.default_rng(11)
    qs, cs = make(rng, k, odd)
    p = pool(qs, cs, normalization, 0.01)
    assert set(np.flatnonzero(p.differs)) == set(odd)
    assert set(np.flatnonzero(~p.used)) == set(odd)  # left out of the pooled estimate
    assert not p.homogeneous
    assert all(p.distance[i] > 25 for i in odd)
    truth = Q0 if normalization.index is not None else Q0 / np.linalg.norm(Q0)
    err = p.weights - truth
    sd = np.sqrt(np.diag(p.covariance))
    free = sd > 0
    assert np.all(np.abs(err[free]) < 4.5 * sd[free]), (err, sd)
    if normalization.norm is not None:
        assert np.isclose(np.linalg.norm(p.weights), 1.0)
    else:
        assert p.weights[4] == 1.0 and p.std[4] == 0.0


def test_what_cannot_be_pooled_is_said() -> None:
    norm = Normalization(index=4, value=1.0)
    with pytest.raises(ValueError, match='no covariance'):
        pool([Q0, Q0, Q0], [None, None, None], norm)
    with pytest.raises(ValueError, match='1 of 2 recordings'):
        pool([Q0, None], [np.eye(5), None], norm)
    singular = np.zeros((5, 5))
    p = pool([Q0, Q0, Q0 + 0.01], [np.eye(5) * 1e-4, np.eye(5) * 1e-4, singular], norm)
    assert list(p.used) == [True, True, False]
    assert p.notes[2] == 'covariance singular in the free coordinates'
    with pytest.raises(ValueError, match='level'):
        pool([Q0, Q0], [np.eye(5), np.eye(5)], norm, level=1.5)


def test_without_dask_fleet_says_what_to_install(tmp_path, monkeypatch) -> None:
    data = tmp_path / 'run.csv'
    data.write_text('step,x1,x2,x3,u1,u2\n0,1,1,1,0,0\n')
    monkeypatch.setitem(sys.modules, 'distributed', None)
    opts = FleetOptions(str(config_path('sim1')), [str(data)], str(tmp_path / 'r.parquet'),
                        workers=1, dashboard=None, progress=False)
    with pytest.raises(FleetError, match=r"pip install -e '\.\[fleet\]'"):
        run_fleet(opts, io.StringIO())
