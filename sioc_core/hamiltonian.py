r"""The Hessian of the Hamiltonian ``H = qᵀF(x, u) + λᵀf(x, u)`` in ``z = (x, u)``.

Its gradient is ``J_Fᵀq + J_fᵀλ`` with ``J_f = [fx fu]`` and ``J_F = [Fx Fu]`` (the terms
of eqs. 6-7), so the Hessian is ``Σ_i q_i ∇²F_i + Σ_i λ_i ∇²f_i``. A general model gives
it from the central differences (:mod:`sioc_core.differences`) of its Jacobians, taken
once per point (:func:`slopes`, independent of ``q`` and ``λ``), then contracted with any
``q`` and ``λ`` (:func:`hessian`). A :class:`~sioc_core.models.LinearModel` with quadratic
features has it in closed form, ``blockdiag(Q, R)`` of :func:`~sioc_core.models.quadratic_weights`
(:func:`linear_hessian`); ``∂²H/∂u² = R`` (:func:`linear_control_hessian`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from sioc_core.differences import partials, relative_steps
from sioc_core.models import quadratic_weights

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from sioc_core.models import LinearModel, Model

    Array = NDArray[np.float64]

__all__ = ['Slopes', 'control_hessian', 'hessian', 'linear_control_hessian',
           'linear_hessian', 'slopes', 'stacked_jacobians']


class Slopes(NamedTuple):
    """The model's Jacobians at one point ``z = (x, u)`` and their derivatives.

    Attributes
    ----------
    Jf : ndarray (n, n + m)
        ``[fx fu]``.
    JF : ndarray (n_f, n + m)
        ``[Fx Fu]``.
    DJf : ndarray (n + m, n, n + m)
        ``DJf[j] = ∂J_f/∂z_j`` (central differences).
    DJF : ndarray (n + m, n_f, n + m)
        ``DJF[j] = ∂J_F/∂z_j``.
    DJf_t, DJF_t : ndarray ((n + m)², n), ((n + m)², n_f)
        The same with the contracted axis last, for :func:`hessian`'s products.
    """

    Jf: Array
    JF: Array
    DJf: Array
    DJF: Array
    DJf_t: Array
    DJF_t: Array


def stacked_jacobians(model: Model, z: Array) -> tuple[Array, Array]:
    """``([fx fu], [Fx Fu])`` at ``z = (x, u)``."""
    n = model.n
    fx, fu, Fx, Fu = model.jacobians(z[:n], z[n:])
    return (np.hstack((np.asarray(fx, dtype=float), np.asarray(fu, dtype=float))),
            np.hstack((np.asarray(Fx, dtype=float), np.asarray(Fu, dtype=float))))


def slopes(model: Model, x: Array, u: Array) -> Slopes:
    """:class:`Slopes` at ``(x, u)``: ``2(n + m)`` Jacobian evaluations besides the centre.

    Steps ``model.fd_step · max(1, |z_j|)`` (:func:`~sioc_core.differences.relative_steps`).
    """
    n, n_f = model.n, model.n_f
    z = np.concatenate((x, u))
    size = z.shape[0]
    Jf, JF = stacked_jacobians(model, z)

    def both(zz: Array) -> Array:
        a, b = stacked_jacobians(model, zz)
        return np.vstack((a, b))

    d = partials(both, z, relative_steps(z, model.fd_step))
    DJf, DJF = d[:, :n, :], d[:, n:, :]
    DJf_t = DJf.transpose(0, 2, 1).reshape(size * size, n)
    DJF_t = DJF.transpose(0, 2, 1).reshape(size * size, n_f)
    return Slopes(Jf, JF, np.ascontiguousarray(DJf), np.ascontiguousarray(DJF), DJf_t, DJF_t)


def hessian(s: Slopes, q: Array, lam: Array) -> Array:
    """``∇²_{(x,u)}(qᵀF + λᵀf)`` (n + m, n + m), symmetrised: ``∂/∂z_j`` of ``J_Fᵀq + J_fᵀλ``."""
    size = s.Jf.shape[1]
    Hc = (np.dot(s.DJF_t, q.reshape(-1, 1)).reshape(size, size)
          + np.dot(s.DJf_t, lam.reshape(-1, 1)).reshape(size, size))
    return np.asarray(0.5 * (Hc + Hc.T), dtype=float)


def control_hessian(s: Slopes, q: Array, lam: Array, n: int) -> Array:
    """``∂²H/∂u²`` (m, m): the control block of :func:`hessian` (``n`` states)."""
    return hessian(s, q, lam)[n:, n:]


def linear_hessian(model: LinearModel, q: Array) -> Array:
    """``blockdiag(Q, R)``: the Hessian of a linear model with quadratic features (any ``λ``)."""
    Q, R = quadratic_weights(q, model.n, model.m, model.kind)
    out = np.zeros((model.n + model.m,) * 2)
    out[:model.n, :model.n] = Q
    out[model.n:, model.n:] = R
    return out


def linear_control_hessian(model: LinearModel, q: Array) -> Array:
    """``R`` of ``q``: ``∂²H/∂u²`` of a linear model with quadratic features."""
    return quadratic_weights(q, model.n, model.m, model.kind)[1]
