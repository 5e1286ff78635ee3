r"""The bound under the LQR model: the clipped closed loop and its exact derivatives.

The prediction is ``u = clip(−K(q) x)``, ``x⁺ = A x + B u`` (the gain and its derivatives:
:mod:`sioc_core.lqr`); the nuisance is each run's ``x_0``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from sioc_core.crb.bound import CramerRaoBound, bound_from_blocks
from sioc_core.crb.chart import tangent_basis
from sioc_core.errors import NotApplicableError, SiocError
from sioc_core.lqr import gain_derivatives, lqr_gain
from sioc_core.models import LinearModel
from sioc_core.noise_model import stds

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import ArrayLike, NDArray

    from sioc_core.constraints import Box, Normalization
    from sioc_core.models import Model

    Array = NDArray[np.float64]

__all__ = ['crb_lqr', 'lqr_prediction']

def lqr_prediction(model: LinearModel, q: ArrayLike, x0: ArrayLike, steps: int,
                   box: Box | None = None,
                   derivatives: bool = True) -> tuple[Array, Array, Array, Array]:
    """Closed loop ``x⁺ = A x + B u``, ``u = clip(−K(q) x)``, and its exact derivatives.

    Parameters
    ----------
    model : LinearModel
    q : array_like (n_f,)
    x0 : array_like (n,)
    steps : int
        Number of pairs ``K``.
    box : Box, optional
        Controls are clipped to it (a clipped component has zero derivative).
    derivatives : bool
        Also return the sensitivities w.r.t. ``θ = [q, x0]``.

    Returns
    -------
    xs : ndarray (K, n)
    us : ndarray (K, m)
    dxs : ndarray (K, n, n_f + n)
        ``∂x_k/∂θ`` (``(K, n, 0)`` without ``derivatives``).
    dus : ndarray (K, m, n_f + n)

    Raises
    ------
    NotApplicableError
        No stabilising Riccati solution (see :func:`lqr_gain`).
    """
    qa = np.asarray(q, dtype=float)
    x = np.asarray(x0, dtype=float).copy()
    K, P = lqr_gain(model, qa)
    A, B = model.A, model.B
    n, m, n_f = model.n, model.m, model.n_f
    lo = -np.inf if box is None or box.u_min is None else box.u_min
    hi = np.inf if box is None or box.u_max is None else box.u_max
    xs = np.empty((steps, n))
    us = np.empty((steps, m))
    p = n_f + n if derivatives else 0
    dxs = np.empty((steps, n, p))
    dus = np.empty((steps, m, p))
    dK = gain_derivatives(model, qa, K, P) if derivatives else np.zeros((0, m, n))
    dK_flat = dK.reshape(-1, n)
    dx = np.hstack((np.zeros((n, n_f)), np.eye(n)))
    for k in range(steps):
        v = -K @ x
        u = np.clip(v, lo, hi)
        xs[k], us[k] = x, u
        if derivatives:
            free = (v > lo) & (v < hi)
            du = -K @ dx
            du[:, :n_f] -= (dK_flat @ x).reshape(n_f, m).T
            du[~free] = 0.0
            dxs[k], dus[k] = dx, du
            dx = A @ dx + B @ du
        x = A @ x + B @ u
    return xs, us, dxs, dus


def crb_lqr(model: Model, q: ArrayLike, x0: ArrayLike, steps: int | Sequence[int],
            sigma_x: ArrayLike, sigma_u: ArrayLike, normalization: Normalization,
            box: Box | None = None) -> CramerRaoBound:
    """Cramér–Rao bound on ``q`` under the LQR model (infinite horizon known).

    Parameters
    ----------
    model : LinearModel
    q : array_like (n_f,)
    x0 : array_like (n,) or (R, n)
        Initial state of each run (a run: consecutive pairs; the nuisance).
    steps : int or sequence of int
        Pairs per run.
    sigma_x, sigma_u : array_like
        Absolute noise stds (per coordinate, or one value).
    normalization : Normalization
    box : Box, optional
        The closed loop is clipped to it.

    Raises
    ------
    NotApplicableError
        For a user (nonlinear) model, or weights without a stabilising Riccati solution.
    """
    if not isinstance(model, LinearModel):
        msg = 'the LQR model needs a linear system (system.A, system.B)'
        raise NotApplicableError(msg)
    qa = np.asarray(q, dtype=float)
    x0s = np.atleast_2d(np.asarray(x0, dtype=float))
    lengths = [int(steps)] if isinstance(steps, (int, np.integer)) else [int(s) for s in steps]
    if len(lengths) != x0s.shape[0] or x0s.shape[1] != model.n:
        msg = f'x0 must be ({len(lengths)}, {model.n}) for {len(lengths)} runs; got {x0s.shape}'
        raise SiocError(msg)
    sx = stds('sigma_x', sigma_x, model.n)
    su = stds('sigma_u', sigma_u, model.m)
    T = tangent_basis(normalization, qa)
    blocks = []
    runs = []
    offset = 0
    n_f = model.n_f
    for x_init, length in zip(x0s, lengths, strict=True):
        _xs, _us, dxs, dus = lqr_prediction(model, qa, x_init, length, box)
        J = np.concatenate(((dxs / sx[None, :, None]).reshape(length * model.n, -1),
                            (dus / su[None, :, None]).reshape(length * model.m, -1)))
        blocks.append((J[:, :n_f] @ T, J[:, n_f:]))
        runs.append((offset, offset + length))
        offset += length
    return bound_from_blocks('lqr', qa, model.labels, T, blocks, runs, list(x0s))
