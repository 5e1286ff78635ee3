"""Maximum-likelihood fit of the PMP model to noisy pairs (variable projection)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from sioc_core.crb.bound import CramerRaoBound, range_basis
from sioc_core.crb.chart import chart, chart_jacobian, normalise, tangent_basis
from sioc_core.crb.pmp import Segment, check_data, crb_pmp, fit_nuisance, segments
from sioc_core.errors import NotApplicableError

if TYPE_CHECKING:
    from numpy.typing import ArrayLike, NDArray

    from sioc_core.constraints import Box, Normalization
    from sioc_core.models import Model

    Array = NDArray[np.float64]

__all__ = ['MAX_NFEV', 'PMPFit', 'fit_pmp']

#: Evaluations allowed to ``scipy.optimize.least_squares`` in a fit.
MAX_NFEV = 100


class PMPFit(NamedTuple):
    """Maximum-likelihood fit of the PMP model to noisy pairs (:func:`fit_pmp`).

    Attributes
    ----------
    q : ndarray (n_f,)
        ``q̂`` (normalised).
    bound : CramerRaoBound
        The bound at ``q̂``: its ``covariance`` is the Gauss–Newton covariance of ``q̂``.
    nuisance : list of ndarray (2n,)
        Per segment, ``[x_start, λ_end]``.
    cost : float
        ``½‖r‖²`` of the whitened residuals.
    scale : float
        ``sqrt(‖r‖² / (M − p))``: about 1 when the stated noise stds are right.
    success : bool
    message : str
    """

    q: Array
    bound: CramerRaoBound
    nuisance: list[Array]
    cost: float
    scale: float
    success: bool
    message: str


class _VarPro:
    """Variable projection for :func:`fit_pmp`: nuisance fitted inside, ``q`` outside."""

    def __init__(self, model: Model, normalization: Normalization, start: Array,
                 segs: list[Segment]) -> None:
        self.model, self.normalization, self.start, self.segs = model, normalization, start, segs
        self.T = tangent_basis(normalization, start)
        self.nuis: list[Array | None] = [None] * len(segs)
        self.size = sum((g.stop - g.start) * (model.n + model.m) for g in segs)
        self.failed = False
        self._key = b''
        self._value = (np.zeros(0), np.zeros((0, 0)))

    def evaluate(self, a: Array) -> tuple[Array, Array]:
        key = a.tobytes()
        if key == self._key:
            return self._value
        q = chart(self.normalization, self.start, self.T, a)
        dq = chart_jacobian(self.normalization, self.start, self.T, a)
        rs, js = [], []
        nuis = list(self.nuis)
        try:
            for i, seg in enumerate(self.segs):
                z, r, J_q, J_n = fit_nuisance(self.model, q, seg, nuis[i])
                nuis[i] = z
                U = range_basis(J_n)
                Ja = J_q @ dq
                rs.append(r)
                js.append(Ja - U @ (U.T @ Ja))  # Kaufman: nuisance projected out
        except (NotApplicableError, np.linalg.LinAlgError):
            self.failed = True
            value = (np.full(self.size, 1e8), np.zeros((self.size, self.T.shape[1])))
        else:
            self.failed = False
            self.nuis = nuis
            value = (np.concatenate(rs), np.vstack(js))
        self._key, self._value = key, value
        return value

    def residuals(self, a: Array) -> Array:
        return self.evaluate(a)[0]

    def jacobian(self, a: Array) -> Array:
        return self.evaluate(a)[1]


def fit_pmp(model: Model, xs: ArrayLike, us: ArrayLike, sigma_x: ArrayLike,
            sigma_u: ArrayLike, normalization: Normalization, q0: ArrayLike,
            box: Box | None = None, steps: ArrayLike | None = None,
            active: ArrayLike | None = None) -> PMPFit:
    """Fit ``q`` and the PMP nuisance to noisy pairs: maximum likelihood under the PMP model.

    Variable projection: for each ``q`` the segments' nuisance is fitted by Gauss–Newton
    (each segment on its own: the problem is separable), and the outer problem in the
    free weights is solved by ``scipy.optimize.least_squares`` with the nuisance-projected
    Jacobian (Kaufman's approximation; the gradient is exact at the inner optimum).

    Parameters
    ----------
    q0 : array_like (n_f,)
        Start (e.g. the robust estimator's or a least-squares estimate); it is
        normalised first.
    Other parameters as for :func:`crb_pmp`.

    Raises
    ------
    NotApplicableError
        No interior pair, or the PMP conditions are singular at the start.
    """
    from scipy.optimize import least_squares  # noqa: PLC0415

    xa, ua, sx, su = check_data(model, xs, us, sigma_x, sigma_u)
    start = normalise(normalization, q0)
    segs = segments(xa, ua, sx, su, box, steps, active)
    if not segs:
        msg = 'no interior pair: the PMP model has no stationarity to use'
        raise NotApplicableError(msg)
    vp = _VarPro(model, normalization, start, segs)
    vp.evaluate(np.zeros(vp.T.shape[1]))
    if vp.failed:
        msg = 'the PMP conditions cannot be solved at the start q0'
        raise NotApplicableError(msg)
    res = least_squares(vp.residuals, np.zeros(vp.T.shape[1]), jac=vp.jacobian, method='trf',
                        x_scale='jac', max_nfev=MAX_NFEV, xtol=1e-12, ftol=1e-12, gtol=1e-12)
    q_hat = chart(normalization, start, vp.T, res.x)
    resid = vp.residuals(res.x)
    ok = not vp.failed
    bound = crb_pmp(model, q_hat, xa, ua, sx, su, normalization, box, steps, active)
    cost = 0.5 * float(resid @ resid)
    dof = max(vp.size - vp.T.shape[1] - 2 * model.n * len(segs), 1)
    nuisance = [np.asarray(z, dtype=float) for z in vp.nuis if z is not None]
    return PMPFit(q_hat, bound, nuisance, cost, math.sqrt(2.0 * cost / dof),
                  ok and bool(res.status > 0), str(res.message))
