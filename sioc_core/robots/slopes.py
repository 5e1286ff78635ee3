r"""Second derivatives of a :class:`~sioc_core.robots.URDFModel` from its structure.

The semi-implicit Euler step is ``f = [q + dt v⁺; v⁺]``, ``v⁺ = v + dt a``, with Pinocchio's
forward dynamics ``a = M(q)⁻¹(τ − b(q, v))`` and ``b`` quadratic in ``v``. Hence
``∂²f = [dt²; dt] ⊗ ∂²a`` and, in ``z = (q, v, τ)``:

- ``∂²a/∂τ² = 0`` and ``∂²a/∂v∂τ = 0`` (``a`` affine in ``τ``, ``M`` independent of ``v``);
- ``∂²a/∂v∂v_k = −M⁻¹ D_k`` exactly, ``D_k = ∂τ/∂v`` of RNEA at ``(q, v = e_k)``
  (``∂τ/∂v = ∂(C(q, v)v)/∂v`` is linear in ``v`` and does not depend on ``a``);
- the ``q`` derivatives of ``(∂a/∂q, ∂a/∂v, ∂a/∂τ = M⁻¹)``: central differences
  (:func:`~sioc_core.differences.partials`, steps ``fd_step · max(1, |q_k|)``), ``2 nv``
  ABA-derivative calls against the ``6 nv`` Jacobian evaluations of the general
  differences; the mixed ``v``-``q`` and ``τ``-``q`` blocks follow by symmetry.

The joint features ``½ z_j²`` (shifted) have unit Hessians; the end-effector term's
``∂(Jᵀ(p − t))/∂q`` is central differences of the frame Jacobian, symmetrised.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from sioc_core.differences import partials, relative_steps

if TYPE_CHECKING:
    from numpy.typing import NDArray

    Array = NDArray[np.float64]

__all__ = ['urdf_slopes']


def urdf_slopes(model: Any, x: Array, u: Array) -> tuple[Array, Array, Array, Array]:
    """``(Jf, JF, DJf, DJF)``: ``[fx fu]``, ``[Fx Fu]`` and ``DJ[j] = ∂J/∂z_j`` at ``(x, u)``.

    Shapes ``(n, n + m)``, ``(n_f, n + m)``, ``(n + m, n, n + m)``, ``(n + m, n_f, n + m)``,
    as :func:`sioc_core.hamiltonian.differenced_slopes` (see the module docstring).
    ``model`` is a :class:`~sioc_core.robots.URDFModel` (``Any``: that module imports this
    one).
    """
    nv, n, dt = model.nv, model.n, model.dt
    pin, pm, data = model._pin, model.pin_model, model._hess  # its own data
    size = n + model.m
    q, v = np.asarray(x[:nv], dtype=float), np.asarray(x[nv:], dtype=float)
    tau = np.asarray(u, dtype=float)
    fx, fu, Fx, Fu = model.jacobians(x, u)
    Jf, JF = np.hstack((fx, fu)), np.hstack((Fx, Fu))
    target = model.target

    rows = nv if target is None else nv + 1

    def at(qq: Array) -> Array:
        """``[a_q a_v M⁻¹]`` (nv, 3 nv), with ``[Jᵀ(p − t), 0]`` as a last row if any."""
        out = np.empty((rows, size))
        out[:nv, :nv], out[:nv, nv:n], out[:nv, n:] = pin.computeABADerivatives(
            pm, data, qq, v, tau)
        if target is not None:
            p, jac = model.frame_jacobian(qq)
            out[nv, :nv] = jac.T @ (p - target)
            out[nv, nv:] = 0.0
        return out

    dq = partials(at, q, relative_steps(q, model.fd_step))  # (nv, nv [+ 1], 3 nv)
    A = np.zeros((size, nv, size))  # A[j] = ∂[a_q a_v a_τ]/∂z_j
    A[:nv] = dq[:, :nv]
    minv = fu[nv:] / dt
    zero, unit = np.zeros(nv), np.zeros(nv)
    for k in range(nv):
        unit[:] = 0.0
        unit[k] = 1.0
        D = pin.computeRNEADerivatives(pm, data, q, unit, zero)[1]
        A[nv + k, :, nv:n] = -minv @ D  # ∂a_v/∂v_k, exact
    A[nv:n, :, :nv] = A[:nv, :, nv:n].transpose(2, 1, 0)  # ∂a_q/∂v_k = ∂a_v[:, k]/∂q
    A[n:, :, :nv] = A[:nv, :, n:].transpose(2, 1, 0)  # ∂a_q/∂τ_k = ∂M⁻¹[:, k]/∂q
    DJf = np.empty((size, n, size))
    DJf[:, :nv] = (dt * dt) * A
    DJf[:, nv:] = dt * A
    DJF = np.zeros((size, model.n_f, size))
    idx = np.arange(size)
    DJF[idx, idx, idx] = 1.0  # feature j < 3 nv is ½ z_j² (q shifted by q_ref)
    if target is not None:
        ee = dq[:, nv, :nv]  # ee[k, l] = ∂(Jᵀ(p − t))_l/∂q_k
        DJF[:nv, 3 * nv, :nv] = 0.5 * (ee + ee.T)
    return Jf, JF, DJf, DJF
