r"""Output-error maximum likelihood for linear-quadratic data (the LQR model, offline).

The observed pairs are the closed loop ``x⁺ = A x + B u``, ``u = clip(−K(q) x)`` (``K``
from the discrete algebraic Riccati equation) plus Gaussian noise of known stds per
coordinate. The fit minimises the whitened residuals of every observed ``x`` and ``u``
over the free weights and each run's initial state,

.. math::

    \min_{q, x_0} \tfrac12 \sum_k \|(x_k(q, x_0) − x̃_k)/σ_x\|²
    + \|(u_k(q, x_0) − ũ_k)/σ_u\|²,

with ``scipy.optimize.least_squares`` (trust-region reflective, exact Jacobian from
:func:`sioc_core.crb.lqr_prediction`) from several starts, keeping the best. It is the
maximum-likelihood estimate under the LQR model and the offline accuracy reference for
such data (its covariance reaches the LQR Cramér–Rao bound, :func:`sioc_core.crb.crb_lqr`).

Starts (in order): the caller's ``q0`` (e.g. an online estimate), the flat start (every
weight equal to the known element; all equal for a known norm), then ``n_random`` draws
log-uniform in ``[0.1, 10]`` times the flat start (``default_rng(SEED)``). Each run's
``x_0`` starts at its first measured state. With diagonal features and a known element
the free weights are kept non-negative (bounds), so the Riccati equation stays solvable;
a start below a bound is moved to ``10⁻³ · |value|`` above it.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from sioc_core.active import interior_runs
from sioc_core.crb import (
    CramerRaoBound,
    chart,
    chart_jacobian,
    crb_lqr,
    lqr_prediction,
    normalise,
    tangent_basis,
)
from sioc_core.errors import NotApplicableError, SiocError
from sioc_core.models import LinearModel
from sioc_core.noise_model import stds

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import ArrayLike, NDArray

    from sioc_core.constraints import Box, Normalization
    from sioc_core.models import Model

    Array = NDArray[np.float64]

__all__ = ['MAX_NFEV', 'SEED', 'OutputErrorFit', 'fit_output_error', 'lower_bounds', 'starts_of']

#: Residual of a parameter point without a stabilising Riccati solution (per entry).
_FAIL = 1e8
#: Seed of the random starts.
SEED = 0
#: Evaluations allowed to ``scipy.optimize.least_squares`` per start.
MAX_NFEV = 200


class OutputErrorFit(NamedTuple):
    """Result of :func:`fit_output_error`.

    Attributes
    ----------
    q : ndarray (n_f,)
        ``q̂``, normalised.
    covariance : ndarray (n_f, n_f)
        Gauss–Newton covariance of ``q̂`` with the stated noise (the LQR bound at ``q̂``;
        zero row and column for a known element).
    std : ndarray (n_f,)
        ``sqrt(diag covariance)``.
    x0 : ndarray (R, n)
        Fitted initial state of each run.
    cost : float
        ``½‖r‖²`` of the whitened residuals at ``q̂``.
    scale : float
        ``sqrt(‖r‖² / (M − p))``: about 1 when the stated noise stds are right.
    success : bool
        The best start converged (``least_squares``'s status > 0, finite cost).
    starts : list of (ndarray, float)
        Each start's ``q`` and the cost it reached.
    bound : CramerRaoBound
        The LQR bound at ``q̂`` (directions, relative rms).
    """

    q: Array
    covariance: Array
    std: Array
    x0: Array
    cost: float
    scale: float
    success: bool
    starts: list[tuple[Array, float]]
    bound: CramerRaoBound


class _Residuals:
    """Whitened output-error residuals and their exact Jacobian, from one start's chart."""

    def __init__(self, model: LinearModel, xs: Array, us: Array, sx: Array, su: Array,
                 normalization: Normalization, box: Box | None, runs: list[tuple[int, int]],
                 start: Array) -> None:
        self.model, self.xs, self.us, self.sx, self.su = model, xs, us, sx, su
        self.normalization, self.box, self.runs, self.start = normalization, box, runs, start
        self.T = tangent_basis(normalization, start)
        self.n_a = model.n_f - 1
        self.size = xs.shape[0] * (model.n + model.m)
        self.failed = False
        self._key = b''
        self._value = (np.zeros(0), np.zeros((0, 0)))

    def q(self, p: Array) -> Array:
        return chart(self.normalization, self.start, self.T, p[:self.n_a])

    def evaluate(self, p: Array) -> tuple[Array, Array]:
        key = p.tobytes()
        if key == self._key:
            return self._value
        model, n, n_f, n_a = self.model, self.model.n, self.model.n_f, self.n_a
        a, x0s = p[:n_a], p[n_a:].reshape(len(self.runs), n)
        q = self.q(p)
        dq = chart_jacobian(self.normalization, self.start, self.T, a)
        width = n_a + len(self.runs) * n
        res, jac = [], []
        try:
            for i, (lo, hi) in enumerate(self.runs):
                px, pu, dx, du = lqr_prediction(model, q, x0s[i], hi - lo, self.box)
                res += [((px - self.xs[lo:hi]) / self.sx).reshape(-1),
                        ((pu - self.us[lo:hi]) / self.su).reshape(-1)]
                for d, s in ((dx, self.sx), (du, self.su)):
                    Jb = (d / s[None, :, None]).reshape(-1, n_f + n)
                    block = np.zeros((Jb.shape[0], width))
                    block[:, :n_a] = Jb[:, :n_f] @ dq
                    block[:, n_a + i * n:n_a + (i + 1) * n] = Jb[:, n_f:]
                    jac.append(block)
        except NotApplicableError:  # no stabilising Riccati solution here
            self.failed = True
            value = (np.full(self.size, _FAIL), np.zeros((self.size, width)))
        else:
            self.failed = False
            value = (np.concatenate(res), np.vstack(jac))
        self._key, self._value = key, value
        return value

    def residuals(self, p: Array) -> Array:
        return self.evaluate(p)[0]

    def jacobian(self, p: Array) -> Array:
        return self.evaluate(p)[1]


def starts_of(model: LinearModel, normalization: Normalization,
              q0: ArrayLike | Sequence[ArrayLike] | None, n_random: int) -> list[Array]:
    """The fit's starts (module docstring), normalised and inside the bounds.

    With diagonal features and a known element the free weights are bounded below
    (:func:`lower_bounds`); a start below a bound (a noisy online estimate may have a
    negative weight) is moved to ``10⁻³ · |value|`` above it.
    """
    n_f = model.n_f
    flat = (np.full(n_f, normalization.value) if normalization.index is not None
            else np.ones(n_f))
    starts: list[Array] = []
    if q0 is not None:
        starts += list(np.atleast_2d(np.asarray(q0, dtype=float)))
    starts.append(flat)
    rng = np.random.default_rng(SEED)
    starts += [flat * np.exp(rng.uniform(math.log(0.1), math.log(10.0), n_f))
               for _ in range(n_random)]
    starts = [normalise(normalization, v) for v in starts]
    floor = lower_bounds(model, normalization)
    if floor is not None:
        lift = floor + 1e-3 * abs(normalization.value)
        starts = [np.where(v < floor, lift, v) for v in starts]
    return starts


def lower_bounds(model: LinearModel, normalization: Normalization) -> Array | None:
    """Lower bounds of ``q`` (diagonal features, known element), else ``None``.

    ``q_j ≥ 0`` for a state weight, ``> 0`` for a control weight (``R`` must stay definite).
    """
    if model.kind != 'diagonal' or normalization.index is None:
        return None
    return np.asarray(np.where(np.arange(model.n_f) < model.n, 0.0,
                               1e-9 * abs(normalization.value)), dtype=float)


def fit_output_error(model: Model, xs: ArrayLike, us: ArrayLike, sigma_x: ArrayLike,
                     sigma_u: ArrayLike, normalization: Normalization,
                     box: Box | None = None, steps: ArrayLike | None = None,
                     q0: ArrayLike | Sequence[ArrayLike] | None = None,
                     n_random: int = 4) -> OutputErrorFit:
    """Output-error ML fit of ``q`` (and each run's ``x_0``) to noisy closed-loop pairs.

    Parameters
    ----------
    model : LinearModel
    xs, us : array_like (K, n), (K, m)
        Observed pairs.
    sigma_x, sigma_u : array_like (n,), (m,) or scalar
        Absolute noise stds; only their ratios matter for ``q̂``, their size for the
        covariance.
    normalization : Normalization
    box : Box, optional
        The controller's clipping box.
    steps : array_like of int (K,), optional
        Step labels; a missing step starts a new run with its own ``x_0``.
    q0 : array_like (n_f,) or sequence of them, optional
        Extra starts, tried first.
    n_random : int
        Random starts (module docstring; ``default_rng(SEED)``).

    Raises
    ------
    NotApplicableError
        For a user (nonlinear) model, or when no start reaches weights with a
        stabilising Riccati solution.
    """
    from scipy.optimize import least_squares  # noqa: PLC0415

    if not isinstance(model, LinearModel):
        msg = 'the output-error fit needs a linear system (system.A, system.B)'
        raise NotApplicableError(msg)
    xa = np.asarray(xs, dtype=float)
    ua = np.asarray(us, dtype=float)
    n, m, n_f = model.n, model.m, model.n_f
    if xa.ndim != 2 or ua.ndim != 2 or xa.shape != (ua.shape[0], n) or ua.shape[1] != m:
        msg = f'xs and us must be (K, {n}) and (K, {m}); got {xa.shape} and {ua.shape}'
        raise SiocError(msg)
    sx, su = stds('sigma_x', sigma_x, n), stds('sigma_u', sigma_u, m)
    runs = interior_runs(xa.shape[0], None, steps)
    floor = lower_bounds(model, normalization)
    free = [j for j in range(n_f) if j != normalization.index]
    results: list[tuple[Array, float]] = []
    best: tuple[float, Array, Array, bool] | None = None
    for start in starts_of(model, normalization, q0, n_random):
        problem = _Residuals(model, xa, ua, sx, su, normalization, box, runs, start)
        p0 = np.concatenate((np.zeros(problem.n_a), np.concatenate([xa[a] for a, _b in runs])))
        lower = np.full(p0.shape[0], -np.inf)
        if floor is not None:
            lower[:problem.n_a] = floor[free] - start[free]
        out = least_squares(problem.residuals, p0, jac=problem.jacobian,
                            bounds=(lower, np.full(p0.shape[0], np.inf)), method='trf',
                            x_scale='jac', max_nfev=MAX_NFEV, xtol=1e-12, ftol=1e-12,
                            gtol=1e-10)
        r = problem.residuals(out.x)
        cost = math.inf if problem.failed else 0.5 * float(r @ r)
        results.append((start, cost))
        if best is None or cost < best[0]:
            best = (cost, problem.q(out.x), out.x[problem.n_a:].reshape(len(runs), n),
                    bool(out.status > 0))
    if best is None or not math.isfinite(best[0]):
        msg = 'no start reached weights with a stabilising Riccati solution'
        raise NotApplicableError(msg)
    cost, q_hat, x0s, ok = best
    bound = crb_lqr(model, q_hat, x0s, [b - a for a, b in runs], sx, su, normalization, box)
    dof = max(xa.shape[0] * (n + m) - (n_f - 1) - len(runs) * n, 1)
    return OutputErrorFit(q_hat, bound.covariance, bound.std, x0s, cost,
                          math.sqrt(2.0 * cost / dof), ok, results, bound)
