"""``URDFModel.jacobian_slopes``: the Hamiltonian's second derivatives from the structure.

Checked against the general central differences of :func:`sioc_core.hamiltonian.slopes`
(``differenced_slopes``) on the UR5 (with its end-effector term) and the double pendulum.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pytest

from sioc_core.hamiltonian import differenced_slopes, hessian, slopes

if TYPE_CHECKING:
    from sioc_core.robots import URDFModel

EPS = float(np.finfo(float).eps)


def _models() -> list[tuple[str, URDFModel]]:
    from sioc_core.robots import URDFModel, example_urdf

    ur5 = URDFModel('example-robot-data:ur5', 0.01, frame='tool0', target=[0.4, 0.2, 0.5])
    return [('ur5', ur5), ('double_pendulum', URDFModel(example_urdf('double_pendulum'), 0.01))]


def _bound(model: URDFModel, z: np.ndarray, J: np.ndarray, D: np.ndarray) -> float:
    """Twice the central-difference error ``h²/6·|∂³| + eps·|J|/h`` (both sides differ).

    ``|∂³|`` is taken as 10 × max(1, max|∂²|): the dynamics are trigonometric in ``q``
    over link lengths of order 1, so each derivative in ``q`` costs at most that factor.
    """
    h = model.fd_step * np.maximum(1.0, np.abs(z))
    third = 10.0 * max(1.0, float(np.abs(D).max()))
    return 2.0 * (float(h.max()) ** 2 / 6.0 * third
                  + 4.0 * EPS * max(1.0, float(np.abs(J).max())) / float(h.min()))


@pytest.mark.parametrize('case', range(2))
def test_structured_slopes_match_the_central_differences(case: int) -> None:
    name, model = _models()[case]
    rng = np.random.default_rng(21 + case)
    nv, n = model.nv, model.n
    for _ in range(4):
        x = np.concatenate((rng.uniform(-2.0, 2.0, nv), rng.uniform(-1.5, 1.5, nv)))
        u = rng.uniform(-5.0, 5.0, nv)
        z = np.concatenate((x, u))
        Jf, JF, DJf, DJF = model.jacobian_slopes(x, u)
        rJf, rJF, rDJf, rDJF = differenced_slopes(model, x, u)
        assert np.array_equal(Jf, rJf) and np.array_equal(JF, rJF)
        assert DJf.shape == rDJf.shape == (n + nv, n, n + nv)
        assert DJF.shape == rDJF.shape == (n + nv, model.n_f, n + nv)
        tol_f = _bound(model, z, Jf, rDJf)
        tol_F = _bound(model, z, JF, rDJF)
        assert np.abs(DJf - rDJf).max() <= tol_f, name
        assert np.abs(DJF - rDJF).max() <= tol_F, name
        # f is affine in τ: the τ-τ block is exactly zero, and so is ∂(∂a/∂v)/∂τ
        assert not DJf[n:, :, n:].any() and not DJf[n:, :, nv:n].any()
        # second derivatives commute: DJf[j][:, k] = DJf[k][:, j]
        assert np.abs(DJf - DJf.transpose(2, 1, 0)).max() <= tol_f
        # the Hessian of H = qᵀF + λᵀf through slopes() is the hook's
        q = rng.uniform(0.5, 2.0, model.n_f)
        lam = rng.normal(0.0, 1.0, n)
        s = slopes(model, x, u)
        assert np.array_equal(s.DJf, DJf)
        rHc = np.einsum('jic,i->jc', rDJF, q) + np.einsum('jic,i->jc', rDJf, lam)
        H, rH = hessian(s, q, lam), 0.5 * (rHc + rHc.T)
        scale = float(np.abs(q).sum() * tol_F + np.abs(lam).sum() * tol_f)
        assert np.abs(H - rH).max() <= scale, name
        assert np.abs(H[n:, n:] - np.diag(q[2 * nv:3 * nv])).max() <= 16 * EPS * q.max()
