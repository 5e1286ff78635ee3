r"""The infinite-horizon LQR gain of quadratic weights, and its derivatives in the weights.

For ``x⁺ = A x + B u`` and the stage cost ``qᵀF = ½(xᵀQx + uᵀRu)``
(:func:`~sioc_core.models.quadratic_weights`) the optimal control is ``u = −K x`` with
``P`` the stabilising solution of the discrete algebraic Riccati equation and
``K = (BᵀPB + R)⁻¹ BᵀPA`` (the ``½`` does not change the minimiser).

:func:`lqr_gain` is the one definition: ``sioc simulate``'s data (``simulate.dlqr_gain``),
the demo publisher, the LQR Cramér–Rao bound and the output-error fit all use it. It does
exactly what ``control.dlqr`` (python-control 0.10, without slycot) does — scipy's
``solve_discrete_are`` then ``scipy.linalg.solve`` — so the data of every earlier run are
reproduced bit for bit (``test/core/test_lqr.py`` compares the two). It is ``eps · cond``
accurate, not exact: for data optimal to the last bit see
:func:`sioc_core.simulate.reference_lqr`.

:func:`gain_derivatives` differentiates the Riccati equation (a discrete Lyapunov equation
per weight).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.linalg import solve, solve_discrete_are, solve_discrete_lyapunov

from sioc_core.errors import NotApplicableError
from sioc_core.models import quadratic_weights

if TYPE_CHECKING:
    from numpy.typing import ArrayLike, NDArray

    from sioc_core.models import LinearModel

    Array = NDArray[np.float64]

__all__ = ['gain_derivatives', 'lqr_gain']

#: Up to this many states the Lyapunov equations are solved as one Kronecker system.
KRON_MAX_N = 12


def lqr_gain(model: LinearModel, q: ArrayLike) -> tuple[Array, Array]:
    """``(K, P)``: the infinite-horizon gain (``u = −K x``) and the DARE solution.

    Parameters
    ----------
    model : LinearModel
    q : array_like (n_f,)
        Weights in the model's feature order.

    Returns
    -------
    K : ndarray (m, n)
    P : ndarray (n, n)

    Raises
    ------
    NotApplicableError
        When the Riccati equation has no stabilising (finite) solution for these weights.
    """
    Q, R = quadratic_weights(q, model.n, model.m, model.kind)
    A, B = model.A, model.B
    try:
        P = solve_discrete_are(A, B, Q, R)
        K = solve(B.T @ P @ B + R, B.T @ P @ A)
    except (ValueError, np.linalg.LinAlgError) as exc:
        msg = f'the Riccati equation has no stabilising solution for these weights ({exc})'
        raise NotApplicableError(msg) from None
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(K))):
        msg = 'the Riccati equation has no finite solution for these weights'
        raise NotApplicableError(msg)
    return np.asarray(K, dtype=float), np.asarray(P, dtype=float)


def gain_derivatives(model: LinearModel, q: ArrayLike, K: Array, P: Array) -> Array:
    """``∂K/∂q_j`` (n_f, m, n) from the differentiated Riccati equation.

    ``dP = A_cᵀ dP A_c + dQ + Kᵀ dR K`` (a discrete Lyapunov equation, ``A_c = A − BK``)
    and ``dK = S⁻¹(Bᵀ dP A − (dR + Bᵀ dP B) K)``, ``S = R + BᵀPB``; ``(K, P)`` of
    :func:`lqr_gain` at ``q``.
    """
    A, B = model.A, model.B
    n, m, n_f = model.n, model.m, model.n_f
    _Q, R = quadratic_weights(q, n, m, model.kind)
    S = R + B.T @ P @ B
    Ac = A - B @ K
    dRs, rhs = [], []
    for j in range(n_f):
        e = np.zeros(n_f)
        e[j] = 1.0
        dQ, dR = quadratic_weights(e, n, m, model.kind)
        dRs.append(dR)
        rhs.append(dQ + K.T @ dR @ K)
    if n <= KRON_MAX_N:  # one Kronecker system for every weight: vec(dP) = (I − Acᵀ⊗Acᵀ)⁻¹ vec(W)
        lhs = np.eye(n * n) - np.kron(Ac.T, Ac.T)
        cols = np.linalg.solve(lhs, np.stack([w.reshape(-1) for w in rhs], axis=1))
        dPs: list[Array] = [np.asarray(cols[:, j].reshape(n, n), dtype=float)
                            for j in range(n_f)]
    else:
        dPs = [np.asarray(solve_discrete_lyapunov(Ac.T, w), dtype=float) for w in rhs]
    out = np.empty((n_f, m, n))
    for j in range(n_f):
        dP = 0.5 * (dPs[j] + dPs[j].T)
        out[j] = np.linalg.solve(S, B.T @ dP @ A - (dRs[j] + B.T @ dP @ B) @ K)
    return out
