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
from sioc_core.models import LinearModel, quadratic_weights
from sioc_core.robots import URDFModel

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from sioc_core.models import Model

    Array = NDArray[np.float64]

__all__ = ['Slopes', 'control_hessian', 'differenced_slopes', 'hessian', 'linear_control_hessian',
           'linear_hessian', 'pair_control_hessian', 'slopes', 'stacked_jacobians']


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


def differenced_slopes(model: Model, x: Array, u: Array) -> tuple[Array, Array, Array, Array]:
    """``(Jf, JF, DJf, DJF)`` of :class:`Slopes` by central differences of the Jacobians."""
    n = model.n
    z = np.concatenate((x, u))
    Jf, JF = stacked_jacobians(model, z)

    def both(zz: Array) -> Array:
        a, b = stacked_jacobians(model, zz)
        return np.vstack((a, b))

    d = partials(both, z, relative_steps(z, model.fd_step))
    return Jf, JF, d[:, :n, :], d[:, n:, :]


def slopes(model: Model, x: Array, u: Array) -> Slopes:
    """:class:`Slopes` at ``(x, u)``: ``2(n + m)`` Jacobian evaluations besides the centre.

    Steps ``model.fd_step · max(1, |z_j|)`` (:func:`~sioc_core.differences.relative_steps`).
    A model with a ``jacobian_slopes(x, u) -> (Jf, JF, DJf, DJF)`` method gives them from
    its structure instead (:meth:`~sioc_core.robots.URDFModel.jacobian_slopes`).
    """
    n, n_f = model.n, model.n_f
    size = n + model.m
    own = getattr(model, 'jacobian_slopes', None)
    Jf, JF, DJf, DJF = own(x, u) if own is not None else differenced_slopes(model, x, u)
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


def pair_control_hessian(model: Model, q: Array, s: Array | None, x: Array,
                         u: Array) -> Array:
    """``∂²H/∂u²`` (m, m) at one pair, the cheapest way the model allows; ``s = [λ_{k+1}; q]``.

    Linear models (:func:`linear_control_hessian`) and URDF models (``f`` linear in ``u``,
    quadratic ``u``-features: the torque weights): closed form. Other models: central
    differences in ``u`` only of the stationarity rows ``S(x, u) s`` (``m`` pairs of
    evaluations, against the ``n + m`` of :func:`slopes`), symmetrised.
    """
    if isinstance(model, LinearModel):
        return linear_control_hessian(model, q)
    if isinstance(model, URDFModel):
        return np.diag(q[2 * model.nv:3 * model.nv])
    if s is None:
        msg = 'the costate is needed for a general model'
        raise ValueError(msg)
    d = partials(lambda uu: model.stage_rows(x, uu)[1] @ s, u, relative_steps(u, model.fd_step))
    return np.asarray(0.5 * (d + d.T), dtype=float)
