"""The general linearisation's shortcuts give what the full computation gives (issue 21).

``Taylor.at`` at the measurement skips the Taylor terms (exactly zero there),
``General.convex`` keeps its last answer and ``General.f_meas`` reuses the prepared
``f(y, w)``: each is compared, to the bit, with the computation it replaces.
"""

from __future__ import annotations

import numpy as np

from sioc_core import hamiltonian
from sioc_core.constraints import Normalization
from sioc_core.examples import pendulum
from sioc_core.noisy.general import General
from sioc_core.noisy.layout import Layout
from sioc_core.noisy.linearisation import Taylor, positive_definite
from sioc_core.noisy.pair import Pair


def _setup() -> tuple[General, Pair]:
    model = pendulum()
    lay = Layout.build(model, Normalization(index=2), np.full(2, 1e-3), np.full(1, 1e-3))
    lin = General(Taylor(model), lay, 1e4)
    y, w = np.array([0.7, -0.3]), np.array([0.4])
    return lin, Pair(y, w, True, False, 0, lin.prepare(y, w))


def test_the_point_at_the_measurement_is_the_taylor_expansion_at_zero() -> None:
    lin, e = _setup()
    q, lam = np.array([2.0, 0.5, 1.0]), np.array([0.3, -0.2])
    pt = lin.points.at(e.prep, e.y, e.w, np.zeros(3), q, lam)
    sl = e.prep.slopes
    zero = np.zeros((1, 3))  # the terms the shortcut skips, computed
    Jf = sl.Jf + np.dot(zero, sl.DJf.reshape(3, -1)).reshape(2, 3)
    JF = sl.JF + np.dot(zero, sl.DJF.reshape(3, -1)).reshape(3, 3)
    f = e.prep.f0 + sl.Jf @ np.zeros(3)
    H = hamiltonian.hessian(sl, q, lam)
    assert np.array_equal(pt.fx, Jf[:, :2]) and np.array_equal(pt.fu, Jf[:, 2:])
    assert np.array_equal(pt.FxT, JF[:, :2].T) and np.array_equal(pt.FuT, JF[:, 2:].T)
    assert np.array_equal(pt.f, f) and np.array_equal(pt.f, lin.model.f(e.y, e.w))
    assert np.array_equal(pt.Huu, H[2:, 2:])
    off = lin.points.at(e.prep, e.y, e.w, np.array([1e-3, 0.0, 0.0]), q, lam)
    assert not np.array_equal(off.fx, pt.fx)  # away from it the terms are there


def test_convex_keeps_its_last_answer_only_for_the_same_question() -> None:
    lin, e = _setup()
    lam = np.array([0.3, -0.2])
    good, bad = np.array([2.0, 0.5, 1.0]), np.array([2.0, 0.5, -1.0])  # q_u < 0: not convex
    for q in (good, good, bad, bad, good, bad.copy()):
        fresh = positive_definite(lin.points.huu(e.prep, q, lam), 1e-3)
        assert lin.convex(e, q, lam, 1e-3) is fresh
    assert lin.convex(e, good, lam, 1e-3) and not lin.convex(e, bad, lam, 1e-3)
    other = Pair(e.y, np.array([-0.4]), True, False, 1, lin.prepare(e.y, np.array([-0.4])))
    assert lin.convex(other, good, lam, 1e-3) is positive_definite(
        lin.points.huu(other.prep, good, lam), 1e-3)


def test_f_meas_is_the_model_at_the_measurement() -> None:
    lin, e = _setup()
    assert np.array_equal(lin.f_meas(e), lin.model.f(e.y, e.w))
