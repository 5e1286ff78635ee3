r"""Noisy pairs: errors-in-variables maximum likelihood on the PMP conditions, online.

The observed pairs are ``y_k = x_k + v_k``, ``w_k = u_k + e_k`` with Gaussian noise of
given standard deviations ``σ_x`` (n) and ``σ_u`` (m). The true pairs obey the paper's
conditions (Cao, Luo, Quan 2023) for some ``q`` and costates ``λ``:

- dynamics ``x_{k+1} = f(x_k, u_k)``;
- costate ``λ_k = Fx(k)ᵀq + fx(k)ᵀλ_{k+1}`` (eq. 6);
- stationarity ``Fu(k)ᵀq + fu(k)ᵀλ_{k+1} = 0`` when ``u_k`` is interior (eqs. 7, 18).

:class:`NoisyPMP` minimises the whitened measurement residuals
``Σ_k ‖(x_k − y_k)/σ_x‖² + ‖(u_k − w_k)/σ_u‖²`` over the true pairs, the costates and
``q`` under these constraints: the maximum likelihood of the PMP model, whose nuisance is
the first state and the last costate, so it holds for any horizon, finite or infinite.
It is never a Riccati equation, and the costate is only ever propagated backward
(``fx(k)ᵀ``, never ``fx⁻ᵀ``): singular ``∂f/∂x`` (paper simulation 2) is fine.

Online form: a square-root information smoother. After pair ``k`` a triangular factor
``R`` with right-hand side ``b`` holds everything the pairs so far say about the
*separator* ``z = (ε_ξ, λ_{k+1}, θ)``: the next state ``x_{k+1} = f(x̂_k, û_k) + σ_x ε_ξ``,
the next costate and the free weights ``θ`` (``q`` without the known element; all of
``q`` with a known norm). A pair is one small QR of the rows (columns
``[ε_x, ε_u | ε_ξ', λ', θ | rhs]``)::

    stationarity   [Hux σ_x, Huu σ_u | 0, fuᵀ, FuᵀE | ·] · W      (u_k interior)
    dynamics       [−fx σ_x, −fu σ_u | σ_x, 0, 0 | ·] · W
    prior          R with λ_k = Fxᵀq + fxᵀλ' + Hxx Δx + Hxu Δu substituted (eq. 6)
    measurement    [I, I | 0 | 0]

linearised at ``(x̂_k, û_k, q̂, λ̂_{k+1})``, ``H`` the Hessian of ``q̂ᵀF + λ̂ᵀf`` (central
differences of the model's Jacobians, exact for :class:`~sioc_core.models.LinearModel`).
The constraint rows are whitened by their noise and weighted by ``W`` (:attr:`HARD`): the
weighting method for equality constraints, so every residual vanishes at the truth and
noise-free data give the exact ``q``. The rows below the triangle are the innovation of the
pair (its χ² contribution); the first ``n + m`` rows give the pair's smoothed values by
back substitution.

The constraints are bilinear (``Fx(x)ᵀq``: the noisy pairs multiply the unknown weights):
linearised at a poor point, the information of a pair is wrong, and a Jacobian taken at
the noisy measurement of a pair below the noise biases ``q̂``. So the last :attr:`WINDOW`
raw pairs are kept with the prior of the window's start and re-filtered (one Gauss–Newton
pass over the window: every pair at its smoothed ``(x̂, û, λ̂)`` and the current ``q̂``)
whenever that is predicted to move the estimate by more than :attr:`RELIN` of its std (the
estimate's distance from the window's linearisation in stds, times the contraction the
last re-filters showed). A re-filter that fits worse at its own point is undone. The
oldest pair is then marginalised into the prior; until the estimate has settled (below)
the window grows to :attr:`WINDOW_MAX` pairs instead, so no pair enters the prior
linearised at an undetermined ``q̂``. The pairs stay linearised at their
measurements (which keeps noise-free data exact for any ``q̂``) until the relative rms
std is below :attr:`SETTLE`; before the weights are determined, ``q̂`` of the
linearisation is the estimate under a weak prior (every weight the known element's value,
std :attr:`KAPPA` times it), used for nothing else. Weights with ``∂²H/∂u²`` not positive
definite (a control weight 0: the stationarity then no longer determines ``u`` and such a
model explains any control) are never linearised at nor published.

Control box (eq. 18): a pair whose control is within ``max(tolerance,`` :attr:`ACTIVE`
``σ_u)`` of a bound gives no stationarity rows, and its costate equation is not used
either (on data of a clipped controller it does not hold across clipped steps): its
``λ_k`` is marginalised, as SIOC restarts there. The dynamics and everything learnt about
``q`` carry on. A missing step (:meth:`NoisyPMP.break_sequence`), or a state more than
:attr:`JUMP` stds off the dynamics (a re-excitation), starts a new sequence: state
and costate are marginalised, ``q``'s information is kept.

Known norm (eq. 17): solved in the chart ``q_i = 1`` of a control weight (the feature with
the most curvature in ``u``, whose weight cannot be 0 in a non-degenerate problem) and
rescaled on output; the PMP conditions are homogeneous in ``(λ, q)``, and the covariance
is mapped by the Jacobian of the rescaling, i.e. projected on the sphere's tangent space.
"""

from __future__ import annotations

import math
import operator
from collections import deque
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import numpy as np
from scipy import special
from scipy.linalg import lapack

from sioc_core.base import EstimatorBase
from sioc_core.certificate import Verdict
from sioc_core.errors import ConfigError
from sioc_core.models import LinearModel, quadratic_weights

if TYPE_CHECKING:
    from collections.abc import Mapping

    from numpy.typing import ArrayLike, NDArray

    from sioc_core.constraints import Box, Normalization
    from sioc_core.models import Model
    from sioc_core.records import Action, Estimate

    Array = NDArray[np.float64]

__all__ = ['NoisyPMP']

Scale = Literal['given', 'estimate']
_TINY = float(np.finfo(float).tiny)


# --------------------------------------------------------------------------- linearisation
class _Point:
    """The model at one linearisation point: Jacobians, Hessian of the Hamiltonian, f."""

    __slots__ = ('FuT', 'FxT', 'Huu', 'Hux', 'Hxx', 'f', 'fu', 'fx')

    def __init__(self, fx: Array, fu: Array, FxT: Array, FuT: Array, Hxx: Array,
                 Hux: Array, Huu: Array, f: Array) -> None:
        self.fx, self.fu, self.FxT, self.FuT = fx, fu, FxT, FuT
        self.Hxx, self.Hux, self.Huu, self.f = Hxx, Hux, Huu, f


class _Linearizer:
    """Evaluates a model at ``(y + Δx, w + Δu)`` for weights ``q̂`` and costate ``λ̂``.

    General models: the Jacobians and their derivatives (central differences) are taken
    once per pair at the measurement; any nearby point follows by first-order Taylor
    (``O(σ²)`` errors, exact at the measurement itself).
    """

    def __init__(self, model: Model) -> None:
        self.model = model
        self.n, self.m, self.n_f = model.n, model.m, model.n_f

    def prepare(self, y: Array, w: Array) -> Any:
        """What :meth:`at` needs of one pair, computed once at its measurement."""
        model, n = self.model, self.n
        z = np.concatenate((y, w))
        size = z.shape[0]

        def jac(zz: Array) -> tuple[Array, Array]:
            fx, fu, Fx, Fu = model.jacobians(zz[:n], zz[n:])
            return (np.hstack((np.asarray(fx, dtype=float), np.asarray(fu, dtype=float))),
                    np.hstack((np.asarray(Fx, dtype=float), np.asarray(Fu, dtype=float))))

        Jf, JF = jac(z)
        dJf = np.empty((size, n, size))
        dJF = np.empty((size, self.n_f, size))
        for j in range(size):
            h = model.fd_step * max(1.0, abs(float(z[j])))
            zp, zm = z.copy(), z.copy()
            zp[j] += h
            zm[j] -= h
            fp, Fp = jac(zp)
            fm, Fm = jac(zm)
            dJf[j] = (fp - fm) / (2.0 * h)
            dJF[j] = (Fp - Fm) / (2.0 * h)
        f0 = np.asarray(model.f(y, w), dtype=float)
        # the derivatives with the contracted axis last, for the Hessian's products (the
        # arrays np.tensordot(dJ, v, axes=(1, 0)) would build on every call)
        dJf_t = dJf.transpose(0, 2, 1).reshape(size * size, n)
        dJF_t = dJF.transpose(0, 2, 1).reshape(size * size, self.n_f)
        return (Jf, JF, dJf, dJF, f0, dJf_t, dJF_t)

    def at(self, cache: Any, y: Array, w: Array, dz: Array, q: Array, lam: Array) -> _Point:
        """The linearisation at ``(y, w) + dz`` (``dz = [Δx; Δu]``) for ``q̂``, ``λ̂``."""
        Jf, JF, dJf, dJF, f0 = cache[:5]
        n, size = self.n, dz.shape[0]
        row = dz.reshape(1, size)  # Σ_j Δz_j ∂J/∂z_j (np.tensordot(dz, dJ, axes=(0, 0)))
        dJf_dz = np.dot(row, dJf.reshape(size, -1)).reshape(n, size)
        Jf_at = Jf + dJf_dz
        JF_at = JF + np.dot(row, dJF.reshape(size, -1)).reshape(self.n_f, size)
        H = self._hessian(cache, q, lam)
        f = f0 + Jf @ dz + 0.5 * dJf_dz @ dz
        return _Point(Jf_at[:, :n], Jf_at[:, n:], JF_at[:, :n].T.copy(),
                      JF_at[:, n:].T.copy(), H[:n, :n], H[n:, :n], H[n:, n:], f)

    def huu(self, cache: Any, q: Array, lam: Array) -> Array:
        """``∂²H/∂u²`` of :meth:`at` (it does not depend on ``Δz``)."""
        return self._hessian(cache, q, lam)[self.n:, self.n:]

    def _hessian(self, cache: Any, q: Array, lam: Array) -> Array:
        """Hessian of ``qᵀF + λᵀf``: ``∂/∂z_j`` of its gradient ``J_Fᵀq + J_fᵀλ``."""
        dJf_t, dJF_t = cache[5], cache[6]
        size = self.n + self.m
        Hc = (np.dot(dJF_t, q.reshape(-1, 1)).reshape(size, size)
              + np.dot(dJf_t, lam.reshape(-1, 1)).reshape(size, size))
        return np.asarray(0.5 * (Hc + Hc.T), dtype=float)


class _Linear(_Linearizer):
    """``x⁺ = Ax + Bu`` with quadratic features: everything in closed form.

    (The estimator's fast path builds the rows of the ``diagonal`` features directly from
    ``A``, ``B`` and ``q̂``; :meth:`at` serves the ``full`` ones.)
    """

    def __init__(self, model: LinearModel) -> None:
        super().__init__(model)
        self.A, self.B = model.A, model.B
        self._model = model

    def prepare(self, y: Array, w: Array) -> Any:
        return None

    def at(self, cache: Any, y: Array, w: Array, dz: Array, q: Array, lam: Array) -> _Point:
        n = self.n
        x, u = y + dz[:n], w + dz[n:]
        fx, fu, Fx, Fu = self._model.jacobians(x, u)
        Q, R = quadratic_weights(q, n, self.m, self._model.kind)
        return _Point(fx, fu, np.asarray(Fx).T.copy(), np.asarray(Fu).T.copy(), Q,
                      np.zeros((self.m, n)), R, self.A @ x + self.B @ u)

    def huu(self, cache: Any, q: Array, lam: Array) -> Array:
        """``R`` of ``q``: the (constant) control block of the Hessian."""
        return quadratic_weights(q, self.n, self.m, self._model.kind)[1]


def _linearizer(model: Model) -> _Linearizer:
    return _Linear(model) if isinstance(model, LinearModel) else _Linearizer(model)


# --------------------------------------------------------------------------- window entries
class _Pair:
    """One pair of the window: its data, linearisation point and post-step factor."""

    __slots__ = ('Rb', 'a2', 'adof', 'cache', 'dof', 'dz', 'e2', 'elim', 'f', 'f0', 'ident',
                 'interior', 'label', 'lam', 'meas', 'point', 'q', 'start', 'w', 'y', 'yw')

    def __init__(self, y: Array, w: Array, interior: bool, start: bool, label: int,
                 cache: Any) -> None:
        self.y, self.w, self.interior, self.start, self.label = y, w, interior, start, label
        self.cache = cache
        self.yw = np.concatenate((y, w))
        self.dz = np.zeros(y.shape[0] + w.shape[0])  # linearisation point − measurement
        self.meas = True  # dz is 0: linearised at the measurement
        self.f0: Array | None = None  # f at the measurement (linear models, once computed)
        self.q = np.zeros(0)  # q̂ of the linearisation
        self.lam = np.zeros(y.shape[0])  # λ̂_{k+1} of the linearisation
        self.point: _Point | None = None
        self.Rb = np.zeros((0, 1))  # [R | b] after this pair
        self.elim = np.zeros((0, 0))
        self.f = np.zeros(y.shape[0])
        self.e2 = 0.0
        self.dof = 0
        self.a2 = 0.0  # the innovation as the pair arrived (the change test's)
        self.adof = 0
        self.ident = False

    @property
    def R(self) -> Array:
        return self.Rb[:, :-1]

    @property
    def b(self) -> Array:
        return self.Rb[:, -1]


class _Prior:
    """The factor at the start of the window (everything older, marginalised)."""

    __slots__ = ('Rb', 'e2', 'f', 'hi', 'lo')

    def __init__(self, c: int) -> None:
        self.Rb = np.zeros((0, c + 1))
        self.f: Array | None = None  # f at the last marginalised pair: x of the first
        self.e2 = 0.0  # innovations of the marginalised pairs
        # the box of the q at which the marginalised pairs were linearised
        self.lo: Array | None = None
        self.hi: Array | None = None

    def add(self, q: Array) -> None:
        """A pair linearised at ``q`` is marginalised."""
        self.lo = q.copy() if self.lo is None else np.minimum(self.lo, q)
        self.hi = q.copy() if self.hi is None else np.maximum(self.hi, q)

    def distance(self, q: Array) -> float:
        """Largest relative distance from ``q`` to the box of linearisation points."""
        if self.lo is None or self.hi is None:
            return 0.0
        far = np.maximum(np.abs(q - self.lo), np.abs(self.hi - q))
        return float(np.linalg.norm(far) / np.linalg.norm(q))


def _triangle(a: Array) -> Array:
    """Upper-triangular factor of ``a`` (Householder QR), ``min(rows, cols)`` rows."""
    qr = lapack.dgeqrf(a, overwrite_a=1)[0]
    rows = min(a.shape)
    return np.triu(qr[:rows])


def _conditional(R: Array, b: Array, z: Array, lo: int, hi: int) -> Array:
    """``z[lo:hi]`` that minimises ``‖R z − b‖`` with the other entries of ``z`` fixed."""
    if R.shape[0] == 0:
        return np.asarray(z[lo:hi], dtype=float)
    rest = b - R[:, :lo] @ z[:lo] - R[:, hi:] @ z[hi:]
    sol = np.linalg.lstsq(R[:, lo:hi], rest, rcond=None)[0]
    return np.asarray(sol, dtype=float)


def _control_pivot(model: Model) -> int:
    """The feature fixed to 1 internally under a known norm: a control weight.

    The feature with the largest curvature in ``u`` (``‖∂²F_i/∂u²‖`` by central
    differences of ``Fu`` at the origin): its weight cannot be 0 in a non-degenerate
    problem (the stationarity would not determine ``u``).
    """
    n, m = model.n, model.m
    x, u = np.zeros(n), np.zeros(m)
    h = model.fd_step
    curv = np.zeros(model.n_f)
    for j in range(m):
        up, um = u.copy(), u.copy()
        up[j] += h
        um[j] -= h
        d = (np.asarray(model.Fu(x, up), dtype=float) - np.asarray(model.Fu(x, um), dtype=float))
        curv += np.abs(d[:, j]) / (2.0 * h)
    return int(np.argmax(curv))


def _as_stds(name: str, value: ArrayLike, size: int) -> Array:
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        msg = f'{name} must be a positive number or {size} of them, got {value!r}'
        raise ValueError(msg) from None
    if arr.shape[0] == 1:
        arr = np.full(size, float(arr[0]))
    if arr.shape[0] != size or not np.all(np.isfinite(arr)) or not np.all(arr > 0.0):
        msg = f'{name} must be a positive finite number or {size} of them, got {arr.tolist()}'
        raise ValueError(msg)
    return arr


# --------------------------------------------------------------------------- the estimator
class NoisyPMP(EstimatorBase):
    r"""Online maximum-likelihood IOC from noisy pairs, with calibrated uncertainty.

    See the module docstring for the model and the algorithm.

    Parameters
    ----------
    model : Model
        Dynamics and features.
    normalization : Normalization
        Known element ``q_i = value`` or known norm ``‖q‖`` (eq. 17).
    box : Box, optional
        Control constraints (eq. 18).
    state_std : float or array_like (n,)
        Absolute standard deviation of the measurement noise on each state coordinate.
    control_std : float or array_like (m,)
        Absolute standard deviation of the noise on each control coordinate.
    scale : {'given', 'estimate'}
        ``given``: the stds are the noise. ``estimate``: only their ratios are known; a
        common factor ``s`` is estimated, ``ŝ² = RSS / dof`` with ``RSS`` the sum of the
        squared whitened innovations and ``dof = (n + m)·K − p`` the number of scalar
        measurements less the parameters fitted (``p``: the free weights, one first state
        per unbroken state sequence, one last costate per run of interior pairs — at most
        ``m`` per interior pair of the run — and the free control of every active pair).
        The covariance is scaled by ``ŝ²``.

    Attributes
    ----------
    n, m, n_f, N : int
        Dimensions; ``N = n + n_f``.
    sigma_x : ndarray (n,)
        ``state_std``.
    sigma_u : ndarray (m,)
        ``control_std``.
    scale : {'given', 'estimate'}
    s : float
        Noise scale factor: 1 (given) or ``ŝ`` (estimated; 1 until ``dof ≥ 1``).
    q : ndarray (n_f,) or None
        Latest published weights (read only).
    std : ndarray (n_f,) or None
        Standard errors of ``q`` (0 for the known element; read only).
    covariance : ndarray (n_f, n_f) or None
        Covariance of ``q``; with a known norm the projection on the sphere's tangent
        space at ``q̂`` (read only).
    R : ndarray (r, c)
        Triangular square-root information of the separator
        ``(ε_ξ, λ_{k+1}, θ)``, ``c = 2n + p`` (``p`` free weights).
    b : ndarray (r,)
        Its right-hand side.
    rss, dof : float, int
        Sum of squared whitened innovations and its degrees of freedom (see ``scale``).
    h : int or None
        Label of the pair that started the current segment (first pair, or where a change
        of the weights was detected).
    steps_in_cycle : int
        Pairs the current segment holds.
    k : int
        Pairs processed.
    change : int or None
        On the record of a detected change: the label the estimate restarted from.
    certificate : Verdict
        Why the latest identification was or was not certified.

    Notes
    -----
    ``dim`` is ``1 +`` the number of directions of ``[λ_{k+1}; θ]`` that the data do not
    determine at all: in coordinates scaled by the size of the known element (``θ``) and by
    ``|value| · max ‖Fu‖/‖fu‖`` over the segment (``λ``, the size stationarity implies),
    the directions whose standard deviation exceeds :attr:`DIM_STD` ``= 10⁴``. On
    noise-free data the undetermined directions have no information at all, so ``dim``
    falls as SIOC's does, unless a direction SIOC resolves is itself weaker than that at
    the declared noise (sim 2 at σ = 10⁻³: one pair later); with noise, a direction
    determined only to worse than ``10⁴`` times its size counts as undetermined.
    ``dim == 1`` is an identification: ``weights`` is published with ``std`` and
    ``covariance`` at every such pair (however large the std: ``certified``
    says whether it is useful). ``gap`` is ``1/‖M⁻¹‖_F`` of that scaled square-root
    information ``M``, a lower bound on its smallest singular value (the weakest
    direction's size over its std, ``≥ 10⁻⁴`` when identified); ``residual`` is
    ``RSS / dof`` (about 1 when the noise model holds); ``error_bound`` is the relative
    rms standard error ``sqrt(tr C_q)/‖q̂‖``; ``steps_in_cycle`` the pairs of the segment.

    ``certified`` (every condition; the first failed one in :attr:`certificate`):
    identified; ``4 · sqrt(tr C_q)/‖q̂‖ ≤ 0.1`` (:attr:`CERT_RMS`), so an error above 0.1
    would be a four-standard-deviation event; the linearisation has converged (a
    re-filter is predicted to move the estimate by at most :attr:`RELIN` std); the pairs
    of the prior were linearised within :attr:`CERT_LIN` ``‖q̂‖`` of ``q̂`` (farther, the
    prior's information is not that of the pairs at ``q̂``); the residuals are consistent
    with the noise model: no change is detected and, with ``scale='given'``, ``RSS`` is
    below the ``1 − 10⁻³`` quantile of ``χ²_dof``.

    Change detection: each pair's innovation is kept as it arrived (whitened residual of
    the pair given all earlier pairs: ``χ²`` with its degrees of freedom under the noise
    model). At every identified pair, for every start ``j`` among the window's pairs that
    arrived settled, the innovations from ``j`` to now are tested (``χ²``; with
    ``scale='estimate'`` an ``F`` test against the scale of the other pairs) at level
    :attr:`ALPHA` over the number of starts: under the model the chance that a pair raises
    a false alarm is at most ``ALPHA = 10⁻⁴``. The change point is the start with the
    largest likelihood ratio of a larger noise from there on (``S − D − D ln(S/D)``),
    moved back over the untested first pairs of its sequence. The estimate restarts from
    there, re-fitting the window's pairs from that point (the pairs before it are dropped,
    the published weights withdrawn); the record's ``reason`` is ``change detected:
    restarted from step j`` and :attr:`change` holds ``j`` on that record.
    """

    method = 'noisy'

    #: pairs kept raw (re-linearised); older ones live in the prior
    WINDOW: ClassVar[int] = 20
    #: ... and up to this many while the estimate is not settled (see :attr:`SETTLE`)
    WINDOW_MAX: ClassVar[int] = 100
    #: re-filter the window when that is predicted to move the estimate by this many stds
    RELIN: ClassVar[float] = 0.1
    #: ... or when the estimate is this many stds from the window's linearisation
    RELIN_MAX: ClassVar[float] = 3.0
    #: bounds [RHO_MIN, 1/RHO_MIN] of the observed Gauss–Newton contraction
    RHO_MIN: ClassVar[float] = 0.05
    #: before identification: re-filter when the estimate moved by this fraction
    RELIN_REL: ClassVar[float] = 0.1
    #: at most this many re-filters per pair
    MAX_RELIN: ClassVar[int] = 2
    #: std, in units of the known element, of the prior that only sets the linearisation
    KAPPA: ClassVar[float] = 10.0
    #: weight of the whitened constraint rows (the weighting method)
    HARD: ClassVar[float] = 1e4
    #: a state this many stds (rms) of x − f(y, w) off the predicted one starts a new sequence
    JUMP: ClassVar[float] = 100.0
    #: ∂²H/∂u² counts as positive definite above this fraction of its largest eigenvalue
    CONVEX: ClassVar[float] = 1e-3
    #: a control within this many σ_u of a bound is active
    ACTIVE: ClassVar[float] = 5.0
    #: a direction counts as undetermined when its scaled std exceeds this: the data say
    #: nothing about it (on noise-free data such directions have no information at all)
    DIM_STD: ClassVar[float] = 1e4
    #: pairs are linearised at their smoothed values once the relative rms std is below
    SETTLE: ClassVar[float] = 0.3
    #: certified needs 4 · relative rms std ≤ 0.1
    CERT_RMS: ClassVar[float] = 0.025
    #: false-alarm probability per pair of the change test
    ALPHA: ClassVar[float] = 1e-4
    #: χ² level of the overall residual check of the certificate
    CERT_CHI2: ClassVar[float] = 1e-3
    #: certified needs the prior's pairs linearised within this relative distance of q̂
    CERT_LIN: ClassVar[float] = 0.25

    def __init__(self, model: Model, normalization: Normalization, box: Box | None = None,
                 *, state_std: ArrayLike, control_std: ArrayLike,
                 scale: Scale = 'given') -> None:
        self.sigma_x = _as_stds('state_std', state_std, model.n)
        self.sigma_u = _as_stds('control_std', control_std, model.m)
        self._var_x, self._var_u = self.sigma_x**2, self.sigma_u**2
        if scale not in ('given', 'estimate'):
            msg = f"scale must be 'given' or 'estimate', got {scale!r}"
            raise ValueError(msg)
        self.scale: Scale = scale
        self._lin = _linearizer(model)
        n, n_f = model.n, model.n_f
        index = normalization.index
        if index is not None and not 0 <= index < n_f:
            msg = f'normalization index {index} out of range 0..{n_f - 1}'
            raise ValueError(msg)
        # a known norm is solved in the chart q_pivot = 1 of a control weight (a zero there
        # is degenerate anyway) and rescaled on output (the conditions are homogeneous)
        self._norm = None if normalization.norm is None else float(normalization.norm)
        self._known = index if index is not None else _control_pivot(model)
        self._free = np.array([i for i in range(n_f) if i != self._known], dtype=np.intp)
        self._value = float(normalization.value) if index is not None else 1.0
        self._a_q = abs(self._value)
        q0 = np.full(n_f, self._value)
        self._q0 = q0
        self._free_ix = np.ix_(self._free, self._free)
        self.p = self._free.shape[0]
        self.c = 2 * n + self.p
        self.n, self.m, self.n_f = n, model.m, n_f
        self._setup()
        self._fu_norm = float(np.linalg.norm(self._diag.B)) if self._diag is not None else 0.0
        super().__init__(model, normalization, box)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_params(cls, model: Model, normalization: Normalization, box: Box | None,
                    params: Mapping[str, Any]) -> NoisyPMP:
        """From a validated mapping: ``noise.state_std``, ``noise.control_std``, ``noise.scale``.

        The stds are one value or one per coordinate; ``noise.scale`` is ``given``
        (default) or ``estimate``. A missing or bad value raises :class:`ConfigError`
        naming its key.
        """
        values = {}
        for key, size in (('noise.state_std', model.n), ('noise.control_std', model.m)):
            value = params.get(key)
            if value is None:
                raise ConfigError(key, 'missing (the noisy-data estimator needs the noise stds)')
            try:
                values[key] = _as_stds(key, value, size)
            except ValueError as exc:
                raise ConfigError(key, str(exc).removeprefix(f'{key} ')) from None
        scale = params.get('noise.scale') or 'given'
        if scale not in ('given', 'estimate'):
            raise ConfigError('noise.scale', f"expected 'given' or 'estimate', got {scale!r}")
        return cls(model, normalization, box, state_std=values['noise.state_std'],
                   control_std=values['noise.control_std'],
                   scale='estimate' if scale == 'estimate' else 'given')

    def reset(self) -> None:
        """Forget everything: pairs, prior and the latest estimate."""
        super().reset()
        self._restart_segment()
        self.change: int | None = None

    def _restart_segment(self) -> None:
        c = self.c
        self._prior = _Prior(c)
        self._window: deque[_Pair] = deque()
        self._runs: deque[list[Any]] = deque()  # [q of the linearisation, pairs using it]
        self.Rb = np.zeros((0, c + 1))
        self._z_lin = np.zeros(c)  # linearisation solution (shrunk)
        self._z_lin[2 * self.n:] = self._q0[self._free]
        self._q_lin = self._q0.copy()
        self._start_next = True
        self._jumped = False
        self._f_meas: Array | None = None  # f(y, w) of the last pair
        self._f_std = self.sigma_x  # std of the next x − f(y, w) under the noise model
        self._a_lam = 0.0  # scale of λ in dim (max ‖Fu‖/‖fu‖ · a_q)
        self._soft = 0  # scalar measurements of the segment
        self._free_params = self.p  # parameters fitted (see scale)
        self._lam_run = 0  # interior pairs in the current costate run
        self.rss = 0.0
        self.dof = 0
        self.s = 1.0
        self._rho = 1.0  # observed contraction of a re-filter (see _moved)
        self._distance = 0.0
        self._identified = False
        # the pairs are linearised at their measurements until the weights are known to
        # SETTLE (relative rms std): a state moved by a poor q̂ would cost exactness
        self._settled = False
        self.h = None
        self.steps_in_cycle = 0

    def break_sequence(self) -> None:
        """The next pair does not follow the last one: state and costate start afresh.

        What the pairs so far taught about ``q`` is kept.
        """
        self._start_next = True

    @property
    def kept(self) -> int:
        """Raw pairs held in the window (at most :attr:`WINDOW`; :attr:`WINDOW_MAX` unsettled)."""
        return len(self._window)

    @property
    def R(self) -> Array:
        """Square-root information of the separator (r, c); read only."""
        return self.Rb[:, :-1]

    @property
    def b(self) -> Array:
        """Its right-hand side (r,); read only."""
        return self.Rb[:, -1]

    # ------------------------------------------------------------------ the step
    def _pt(self, e: _Pair) -> _Point:
        """The pair's linearisation (general models; set by :meth:`_linearise`)."""
        if e.point is None:  # pragma: no cover - the fast path never asks
            msg = 'pair not linearised'
            raise RuntimeError(msg)
        return e.point

    def _setup(self) -> None:
        """Constant blocks of :meth:`_step` (and its linear-diagonal fast path)."""
        n, m, c, p = self.n, self.m, self.c, self.p
        cols = n + m + c + 1
        X, LAM, TH = 0, 2 * n + m, 3 * n + m
        lin = self._lin
        mdl = lin.model
        self._diag = (lin if isinstance(lin, _Linear) and isinstance(mdl, LinearModel)
                      and mdl.kind == 'diagonal' else None)
        self._mask_c = np.triu(np.ones((c, c + 1)))
        self._meas = np.zeros((n + m, cols))
        self._meas[np.arange(n + m), np.arange(n + m)] = 1.0
        G = np.zeros((c + 1, cols))
        G[np.arange(n), X + np.arange(n)] = 1.0  # the prior's ε_ξ is the new ε_x (+ shift)
        G[2 * n + np.arange(p), TH + np.arange(p)] = 1.0  # θ
        G[c, -1] = 1.0  # b
        self._G0 = G
        # _solve_lin's weak prior on θ (rows 2n…) and the places of its ridge on (ε_ξ, λ)
        wq = 1.0 / (self.KAPPA * self._a_q)
        L = np.zeros((c, c + 1))
        L[2 * n + np.arange(p), 2 * n + np.arange(p)] = wq
        L[2 * n + np.arange(p), c] = wq * self._q0[self._free]
        self._lin_prior = L
        self._ridge_ix = np.arange(2 * n)
        self._dim_scales = np.full(n + p, self._a_q)  # _dim's: [a_λ (n), a_q (p)]
        self._sxu = np.concatenate((self.sigma_x, self.sigma_u))
        if self._diag is not None:
            G[n:2 * n, LAM:TH] = self._diag.A.T  # λ_k = Aᵀλ' + …
            self._setup_diag()
        self._G = G.copy()  # the step's G: every entry that varies is rewritten per pair

    def _setup_diag(self) -> None:
        """Constant blocks and index maps of the fast path (:meth:`_blocks_diag`)."""
        if self._diag is None:  # pragma: no cover - only called on the fast path
            return
        n, m, c, p = self.n, self.m, self.c, self.p
        cols = n + m + c + 1
        X, U, XI, LAM, TH = 0, n, n + m, 2 * n + m, 3 * n + m
        A, B = self._diag.A, self._diag.B
        sx, su = self.sigma_x, self.sigma_u
        D = np.zeros((n, cols - 1))
        D[:, X:U] = -A * sx
        D[:, U:XI] = -B * su
        D[np.arange(n), XI + np.arange(n)] = sx
        self._Dscale = self.HARD / np.sqrt(np.einsum('ij,ij->i', D, D))
        self._Dneg = -self._Dscale
        self._Dc = D * self._Dscale[:, None]
        self._Drhs0 = self._Dneg * (A @ np.zeros(n) + B @ np.zeros(m))  # its rhs at Δz = 0
        self._AT = A.T.copy()
        # a row without noise (q̂_u = 0) is whitened as if its noise were 1e-10 of its size
        self._qs_floor = 1e-10 * np.sqrt(np.einsum('ij,ij->j', B, B)) + _TINY
        S = np.zeros((m, cols))
        S[:, LAM:TH] = B.T
        self._S0 = S
        col = np.full(self.n_f, -1, dtype=np.intp)  # θ column of feature j (−1: known)
        col[self._free] = np.arange(p)
        col_x, col_u = col[:n], col[n:]
        self._fx_free = np.flatnonzero(col_x >= 0)
        self._fu_free = np.flatnonzero(col_u >= 0)
        iu = np.arange(m)
        # flat indices into S0 (m, cols) of q_u σ_u, û (Fuᵀq), rhs, and where their values
        # are in _blocks_diag's source vector [q ⊙ σ | ẑ | q ⊙ Δz | −shift] (4 blocks)
        nm = n + m
        self._S_idx = np.concatenate((iu * cols + U + iu,
                                      self._fu_free * cols + TH + col_u[self._fu_free],
                                      iu * cols + cols - 1))
        self._S_src = np.concatenate((n + iu, nm + n + self._fu_free, 2 * nm + n + iu))
        k = self._known
        self._known_x = k if k is not None and k < n else None
        self._known_u = k - n if k is not None and k >= n else None
        # a known control weight: (its rhs in the source vector, its û there)
        self._ku_src = (None if self._known_u is None
                        else (2 * nm + n + self._known_u, nm + n + self._known_u))
        lam = n + np.arange(n)
        fx = self._fx_free
        self._G_idx = np.concatenate((lam * cols + X + np.arange(n),  # q_x σ_x
                                      (n + fx) * cols + TH + col_x[fx],  # x̂ (Fxᵀq)
                                      np.arange(n) * cols + cols - 1,  # −shift
                                      lam * cols + cols - 1))  # q_x ⊙ Δx
        ix = np.arange(n)
        self._G_src = np.concatenate((ix, nm + fx, 3 * nm + ix, 2 * nm + ix))

    def _step(self, Rb: Array, f_prev: Array | None, e: _Pair) -> None:
        """Process pair ``e`` on the prior ``Rb = [R | b]`` at its linearisation point.

        Rows (columns ``[ε_x, ε_u | ε_ξ', λ', θ | rhs]``): stationarity (eq. 7, interior
        pairs), dynamics, the prior with ``λ_k`` of eq. (6) substituted, the measurements.
        The prior's rows are mapped by one product ``[R | b] · G``: ``G`` sends the
        prior's ``ε_ξ`` to ``ε_x`` (shifted by ``(y − f_prev)/σ_x``) and its ``λ_k`` to
        ``Hxx σ_x ε_x + Hux σ_u ε_u + fxᵀλ' + Fxᵀq`` (+ constants).
        """
        n, m, c = self.n, self.m, self.c
        cols = n + m + c + 1
        if e.start:  # no state or costate prior: only θ's rows (upper-triangular factor)
            Rb = Rb[2 * n:]
        elif not e.interior and Rb.shape[0]:  # eq. (18): λ_k is not linked to λ_{k+1}
            Rb = self._marginalise_lam(Rb)
        r = Rb.shape[0]
        ms = m if e.interior else 0
        rows = ms + n + r + n + m
        A = np.empty((rows, cols), order='F')
        G = self._G
        shift = (np.zeros(n) if f_prev is None or e.start
                 else (e.y - f_prev) / self.sigma_x)
        if self._diag is not None:
            self._blocks_diag(e, shift, A, G, ms)
        else:
            self._blocks(e, shift, A, G, ms)
        if r:
            np.matmul(Rb, G, out=A[ms + n:ms + n + r])
        A[ms + n + r:] = self._meas
        qr = lapack.dgeqrf(A, overwrite_a=1)[0]
        XI = n + m
        e.elim = qr[:XI]  # upper triangle (dtrtrs reads only that) and the rest of its rows
        k = min(rows, XI + c) - XI
        e.Rb = qr[XI:XI + k, XI:] * self._mask_c[:k]
        if rows > XI + c:
            e.e2 = float(qr[XI + c, -1] ** 2)
            e.dof = rows - (XI + c)
        else:
            e.e2, e.dof = 0.0, 0

    def _blocks_diag(self, e: _Pair, shift: Array, A: Array, G: Array, ms: int) -> None:
        """Stationarity, dynamics and ``G`` of ``x⁺ = Ax + Bu``, ``F = ½[x², u²]``.

        Closed forms: ``Hxx = diag(q̂_x)``, ``Huu = diag(q̂_u)``, ``Hxu = 0``,
        ``Fxᵀq = x ⊙ q_x``, ``Fuᵀq = u ⊙ q_u``.
        """
        n, m = self.n, self.m
        lin = self._diag
        if lin is None:  # pragma: no cover - only called on the fast path
            return
        dz, q = e.dz, e.q
        zh = e.yw + dz  # [x̂; û]
        src = np.concatenate((q * self._sxu, zh, q * dz, -shift))
        if ms:  # q_u ⊙ u + Bᵀλ' = 0, its noise q_u σ_u per row; rhs q_u ⊙ Δu (− known)
            if self._ku_src is not None:
                rhs_at, u_at = self._ku_src
                src[rhs_at] -= src[u_at] * self._value
            S = self._S0.copy()
            S.flat[self._S_idx] = src[self._S_src]
            qs = src[n:n + m]
            np.multiply(S, (self.HARD / np.maximum(np.abs(qs), self._qs_floor))[:, None],
                        out=A[:m])
        A[ms:ms + n, :-1] = self._Dc  # dynamics (constant but for the rhs)
        if e.meas:
            A[ms:ms + n, -1] = self._Drhs0
        else:
            np.multiply(self._Dneg, lin.A @ dz[:n] + lin.B @ dz[n:], out=A[ms:ms + n, -1])
        # G: λ_k → Hxx σ_x ε_x + Aᵀλ' + x ⊙ q_x (θ columns) + constants:
        # q_x σ_x, x̂ (free features), −shift, q_x ⊙ Δx
        G.flat[self._G_idx] = src[self._G_src]
        if self._known_x is not None:
            G[n + self._known_x, -1] -= zh[self._known_x] * self._value

    def _blocks(self, e: _Pair, shift: Array, A: Array, G: Array, ms: int) -> None:
        """Stationarity, dynamics and ``G`` of a general model from its :class:`_Point`."""
        n, m = self.n, self.m
        X, U, XI, LAM, TH = 0, n, n + m, 2 * n + m, 3 * n + m
        pt = self._pt(e)
        sx, su = self.sigma_x, self.sigma_u
        free = self._free
        ox = -e.dz[:n] / sx  # (y − x̂)/σ_x
        ou = -e.dz[n:] / su
        if ms:  # stationarity, eq. (7)
            S = A[:m]
            S[:] = 0.0
            S[:, X:U] = pt.Hux * sx
            S[:, U:XI] = pt.Huu * su
            S[:, LAM:TH] = pt.fu.T
            S[:, TH:-1] = pt.FuT[:, free]
            rhs = -(S[:, X:U] @ ox + S[:, U:XI] @ ou)
            rhs -= pt.FuT[:, self._known] * self._value
            S[:, -1] = rhs
            noise = np.sqrt(np.einsum('ij,ij->i', S[:, :XI], S[:, :XI]))
            whole = np.sqrt(np.einsum('ij,ij->i', S[:, :-1], S[:, :-1]))
            S *= (self.HARD / np.maximum(noise, 1e-10 * whole + _TINY))[:, None]
        D = A[ms:ms + n]  # dynamics: x_{k+1} = f(x̂, û) + fx Δx + fu Δu
        D[:] = 0.0
        D[:, X:U] = -pt.fx * sx
        D[:, U:XI] = -pt.fu * su
        D[np.arange(n), XI + np.arange(n)] = sx
        D[:, -1] = pt.fx @ (sx * ox) + pt.fu @ (su * ou)
        D *= (self.HARD / np.sqrt(np.einsum('ij,ij->i', D[:, :LAM], D[:, :LAM])))[:, None]
        lam = slice(n, 2 * n)  # G rows of the prior's λ_k; columns as A's
        HxxS = pt.Hxx * sx
        HxuS = pt.Hux.T * su
        G[lam, X:U] = HxxS
        G[lam, U:XI] = HxuS
        G[lam, LAM:TH] = pt.fx.T
        G[lam, TH:-1] = pt.FxT[:, free]
        const = -(HxxS @ ox + HxuS @ ou)
        const -= pt.FxT[:, self._known] * self._value
        G[lam, -1] = const
        G[:n, -1] = -shift

    def _marginalise_lam(self, Rb: Array) -> Array:
        """``[R | b]`` of the prior with ``λ`` integrated out (its columns zero)."""
        n, c = self.n, self.c
        A = np.hstack((Rb[:, n:2 * n], Rb[:, :n], Rb[:, 2 * n:]))
        T = _triangle(np.asfortranarray(A))
        rest = T[n:]
        out = np.zeros((rest.shape[0], c + 1))
        out[:, :n] = rest[:, n:2 * n]
        out[:, 2 * n:] = rest[:, 2 * n:]
        return out

    # ------------------------------------------------------------------ solves
    def _q_of(self, z: Array) -> Array:
        """Full ``q`` (internal chart) from a separator solution ``z = (ε_ξ, λ, θ)``."""
        q = np.empty(self.n_f)
        q[self._known] = self._value
        q[self._free] = z[2 * self.n:]
        return q

    def _solve_lin(self, R: Array, b: Array) -> Array:
        """The linearisation point: the estimate under a weak prior on ``θ``.

        The prior (``θ`` near the known element's value, std :attr:`KAPPA` times it) and
        a ridge far below the data on ``(ε_ξ, λ)`` make every direction solvable before the
        data determine it; once they do, its effect is ``O((std / (KAPPA a))²)``.
        """
        c = self.c
        r = R.shape[0]
        A = np.empty((r + c, c + 1), order='F')
        A[:r, :c] = R
        A[:r, c] = b
        A[r:] = self._lin_prior
        idx = self._ridge_ix
        A[r + idx, idx] = 1e-10 * max(float(np.abs(R).max()) if r else 1.0, 1.0)
        qr = lapack.dgeqrf(A, overwrite_a=1)[0]
        z = lapack.dtrtrs(qr[:c, :c], qr[:c, c])[0]  # reads the upper triangle only
        return np.asarray(z, dtype=float)

    def _point_of(self, R: Array, b: Array) -> Array:
        """Where to linearise: the estimate itself once settled, else :meth:`_solve_lin`.

        An estimate whose control Hessian is not positive definite (:meth:`_convex`) is
        never a linearisation point.
        """
        if self._settled:
            z = self._solve(R, b)
            if z is not None and self._convex(z):
                return z
        return self._solve_lin(R, b)

    def _convex(self, z: Array) -> bool:
        """``∂²H/∂u² ≻ 0`` at the newest pair for ``q(z)``.

        Then the stationarity (eq. 7) determines ``u`` (a minimum). Weights where it fails
        (e.g. a control weight 0) explain any control and are degenerate. Positive
        definite: smallest eigenvalue above :attr:`CONVEX` times the largest.
        """
        if not self._window:
            return True
        if self._diag is not None:  # Huu = diag(q_u): its eigenvalues are q_u
            qu = self._q_of(z)[self.n:]
            return bool(qu.min() > self.CONVEX * max(float(np.abs(qu).max()), _TINY))
        e = self._window[-1]
        Huu = self._lin.huu(e.cache, self._q_of(z), z[self.n:2 * self.n])
        eig = np.linalg.eigvalsh(0.5 * (Huu + Huu.T))
        return bool(eig[0] > self.CONVEX * max(float(np.abs(eig).max()), _TINY))

    def _solve(self, R: Array, b: Array) -> Array | None:
        """The maximum-likelihood separator (``None`` while ``R`` is rank-deficient)."""
        if R.shape[0] < self.c:
            return None
        z, info = lapack.dtrtrs(R, b)[:2]
        if info != 0 or not np.isfinite(z).all():
            return None
        return np.asarray(z, dtype=float)

    # ------------------------------------------------------------------ window passes
    def _linearise(self, e: _Pair, dz: Array, q: Array, lam: Array, meas: bool = False
                   ) -> None:
        """Set the pair's linearisation point (``meas``: ``dz`` is 0, at the measurement)."""
        e.dz, e.q, e.lam, e.meas = dz, q, lam, meas
        if self._diag is not None:  # closed form in _step_diag
            if meas and e.f0 is not None:
                e.f = e.f0
                return
            n = self.n
            e.f = self._diag.A @ (e.y + dz[:n]) + self._diag.B @ (e.w + dz[n:])
            if meas:
                e.f0 = e.f
            return
        e.point = self._lin.at(e.cache, e.y, e.w, dz, q, lam)
        e.f = e.point.f

    def _chain(self) -> None:
        """Re-run every window pair from the prior at its linearisation point."""
        Rb, f = self._prior.Rb, self._prior.f
        for e in self._window:
            self._step(Rb, f, e)
            Rb, f = e.Rb, e.f
        self.Rb = Rb

    def _smooth(self, z: Array) -> list[tuple[Array, Array]]:
        """Smoothed ``(Δz, λ̂_{k+1})`` of every window pair given the separator ``z``.

        Back substitution through the pairs' first ``n + m`` triangle rows; the costate
        one step back follows from eq. (6) at the pair's linearisation.
        """
        n, m, c = self.n, self.m, self.c
        sx = self.sigma_x
        out: list[tuple[Array, Array]] = []
        entries = list(self._window)
        sep = z
        for j in range(len(entries) - 1, -1, -1):
            e = entries[j]
            el = e.elim
            eps = lapack.dtrtrs(el[:, :n + m], el[:, -1] - el[:, n + m:n + m + c] @ sep)[0]
            dz = self._sxu * eps
            out.append((dz, sep[n:2 * n].copy()))
            if j == 0:
                break
            before = entries[j - 1]
            prev = sep.copy()
            if e.start:  # not linked: the earlier pairs' own estimate given θ
                prev[:2 * n] = _conditional(before.R, before.b, prev, 0, 2 * n)
            else:
                prev[:n] = eps[:n] + (e.y - before.f) / sx
                if e.interior:  # eq. (6) at the pair's linearisation
                    q = self._q_of(sep)
                    off = dz - e.dz  # smoothed − linearisation point
                    if self._diag is not None:
                        prev[n:2 * n] = ((e.y + e.dz[:n]) * q[:n] + self._AT @ sep[n:2 * n]
                                         + e.q[:n] * off[:n])
                    else:
                        pt = self._pt(e)
                        prev[n:2 * n] = (pt.FxT @ q + pt.fx.T @ sep[n:2 * n]
                                         + pt.Hxx @ off[:n] + pt.Hux.T @ off[n:])
                else:  # active pair: λ_k given (ξ_k, θ) from the earlier pairs
                    prev[n:2 * n] = _conditional(before.R, before.b, prev, n, 2 * n)
            sep = prev
        out.reverse()
        return out

    def _use_lin(self, q: Array) -> None:
        """A new window pair is linearised at ``q``."""
        runs = self._runs
        if runs and runs[-1][0] is q:
            runs[-1][1] += 1
        else:
            runs.append([q, 1])

    def _drop_lin(self) -> None:
        """The oldest window pair leaves."""
        runs = self._runs
        runs[0][1] -= 1
        if runs[0][1] == 0:
            runs.popleft()

    def _relinearise(self, z: Array) -> None:
        """One Gauss–Newton pass: every window pair at its smoothed values and ``q̂(z)``."""
        q = self._q_of(z)
        self._runs = deque([[q, len(self._window)]])
        if not self._settled and isinstance(self._lin, _Linear):
            # at the measurements, and a linear model's rows do not depend on λ̂: the
            # smoothed values would not be used
            for e in self._window:
                self._linearise(e, np.zeros(self.n + self.m), q, e.lam, meas=True)
        else:
            settled = self._settled
            for e, (dz, lam) in zip(self._window, self._smooth(z), strict=True):
                self._linearise(e, dz if settled else np.zeros_like(dz), q, lam,
                                meas=not settled)
        self._chain()

    def _profile(self) -> float:
        """Residual of the window at its own linearisation point ``q_lin``.

        For a linear model this is the exact profile (``q`` fixed, the pairs and costates
        optimal): the merit of a Gauss–Newton pass.
        """
        n = self.n
        theta = self._runs[0][0][self._free] if self._runs else self._q_lin[self._free]
        resid = self.R[2 * n:, 2 * n:] @ theta - self.b[2 * n:]
        return sum(e.e2 for e in self._window) + float(resid @ resid)

    def _dof_window(self) -> int:
        return max(sum(e.dof for e in self._window), 1)

    _SAVED = ('dz', 'meas', 'q', 'lam', 'point', 'f', 'elim', 'Rb', 'e2', 'dof')

    _saved = operator.attrgetter(*_SAVED)

    def _snapshot(self) -> tuple[list[tuple[Any, ...]], Array, deque[list[Any]]]:
        get = self._saved
        return ([get(e) for e in self._window], self.Rb, deque([list(r) for r in self._runs]))

    def _restore(self, kept: tuple[list[tuple[Any, ...]], Array, deque[list[Any]]]) -> None:
        fields, self.Rb, self._runs = kept
        for e, vals in zip(self._window, fields, strict=True):
            for a, v in zip(self._SAVED, vals, strict=True):
                setattr(e, a, v)

    def _moved(self, z: Array) -> float:
        """Predicted effect of re-filtering, in units of its threshold (> 1: re-filter).

        Identified: the largest Mahalanobis distance ``d`` (stds of ``θ̂``) of ``θ̂`` from
        the window's linearisation points, times the observed contraction ``ρ`` of the
        Gauss–Newton pass (how much a re-filter moved the estimate per std the
        linearisation moved), over :attr:`RELIN`; or ``d`` over :attr:`RELIN_MAX`,
        whichever is larger. Before: the largest relative change over :attr:`RELIN_REL`
        (the information is not yet a usable metric).
        """
        n = self.n
        R = self.R
        theta = z[2 * n:]
        lins = np.array([r[0][self._free] for r in self._runs]) - theta
        if not self._identified or R.shape[0] <= 2 * n:
            big = float(np.sqrt(np.max(np.einsum('ij,ij->i', lins, lins))))
            self._distance = 0.0
            return big / (self.RELIN_REL * max(float(np.linalg.norm(theta)), _TINY))
        d = lins @ R[2 * n:, 2 * n:].T
        self._distance = float(np.sqrt(np.max(np.einsum('ij,ij->i', d, d)))) / self.s
        return max(self._rho * self._distance / self.RELIN, self._distance / self.RELIN_MAX)

    def _contraction(self, z: Array, z_new: Array) -> None:
        """Update ``ρ`` from a re-filter that moved ``θ̂`` from ``z`` to ``z_new``."""
        n = self.n
        if not self._identified or self._distance <= 0.05 or self.R.shape[0] <= 2 * n:
            return
        d = (z_new[2 * n:] - z[2 * n:]) @ self.R[2 * n:, 2 * n:].T
        ratio = float(np.linalg.norm(d)) / self.s / self._distance
        self._rho = min(max(ratio, 0.5 * self._rho, self.RHO_MIN), 1.0 / self.RHO_MIN)

    # ------------------------------------------------------------------ per pair
    def _interior(self, u: Array) -> bool:
        """``u ∈ int(U)`` with a margin of :attr:`ACTIVE` noise stds (eq. 18)."""
        box = self.box
        margin = np.maximum(box.tolerance, self.ACTIVE * self.s * self.sigma_u)
        if box.u_min is not None and np.any(u <= box.u_min + margin):
            return False
        return not (box.u_max is not None and np.any(u >= box.u_max - margin))

    def _count(self, e: _Pair) -> None:
        """Measurements and fitted parameters of the segment (the dof of ``scale``)."""
        n, m = self.n, self.m
        self._soft += n + m
        if e.start:
            self._free_params += n  # a first state
            self._lam_run = 0
        if not e.interior:
            self._free_params += m  # the control of an active pair is free
            self._lam_run = 0
            return
        before = min(n, m * self._lam_run)
        self._lam_run += 1
        self._free_params += min(n, m * self._lam_run) - before  # the run's last costate

    def _lam_scale(self, e: _Pair) -> None:
        """Grow the scale of ``λ`` in ``dim``: ``|value| · ‖Fu‖ / ‖fu‖`` at this pair."""
        if self._diag is not None:
            fu_norm, Fu_norm = self._fu_norm, float(np.linalg.norm(e.w))
        else:
            pt = self._pt(e)
            fu_norm, Fu_norm = float(np.linalg.norm(pt.fu)), float(np.linalg.norm(pt.FuT))
        if fu_norm > 0.0:
            self._a_lam = max(self._a_lam, self._a_q * Fu_norm / fu_norm)

    def update(self, x: ArrayLike, u: ArrayLike, step: int | None = None) -> Estimate:
        """Process the pair ``(x_k, u_k)`` (measured) and return what it produced.

        Raises
        ------
        ValueError
            Wrong length or non-finite values; the estimator state is unchanged.
        """
        xa, ua = (a.copy() for a in self.check_pair(x, u))  # kept raw in the window
        cache = self._lin.prepare(xa, ua)
        self.change = None
        label = self.label(step)
        e = self._new_pair(xa, ua, label, cache)
        self._add(e)
        moved = self._converge()
        keep = self.WINDOW if self._settled else self.WINDOW_MAX
        while len(self._window) > keep:  # marginalise the oldest pairs into the prior
            old = self._window.popleft()
            prior = self._prior
            prior.add(self._runs[0][0])
            self._drop_lin()
            prior.Rb, prior.f = old.Rb, old.f
            prior.e2 += old.e2
        return self._output(label, e, moved)

    def _new_pair(self, x: Array, u: Array, label: int, cache: Any) -> _Pair:
        """The window entry of a pair: interior (eq. 18), and whether it starts a sequence.

        A state more than :attr:`JUMP` stds (rms) off ``f`` of the previous measured pair
        (the std of ``x_{k+1} − f(y_k, w_k)`` under the noise model: ``x``'s own noise and
        the noise of ``(y_k, w_k)`` through ``∂f/∂(x, u)``) is a re-excitation or a missing
        step: a new sequence (state and
        costate start afresh; what is known of ``q`` is kept).
        """
        start = self._start_next
        jump = False
        if not start and self._f_meas is not None:
            d = (x - self._f_meas) / (self.s * self._f_std)
            jump = float(d @ d) > self.JUMP * self.JUMP * self.n
        self._jumped = jump
        e = _Pair(x, u, self._interior(u), start or jump, label, cache)
        self._start_next = False
        e.ident = self._settled  # its innovation is tested for a change (see _change_test)
        if self.h is None:
            self.h = label
        self._count(e)
        return e

    def _add(self, e: _Pair) -> None:
        """Step the new pair at the measurement, then (once settled) at its filtered value.

        Its innovation then is the change test's.
        """
        n, m, c = self.n, self.m, self.c
        f_prev = self._window[-1].f if self._window else self._prior.f
        Rb0 = self.Rb
        self._linearise(e, np.zeros(n + m), self._q_lin, self._z_lin[n:2 * n], meas=True)
        self._step(Rb0, f_prev, e)
        self._lam_scale(e)
        if self._settled:
            z1 = self._point_of(e.R, e.b)
            el = e.elim
            eps = lapack.dtrtrs(el[:, :n + m], el[:, -1] - el[:, n + m:n + m + c] @ z1)[0]
            self._linearise(e, self._sxu * eps, self._q_lin, z1[n:2 * n])
            self._step(Rb0, f_prev, e)
        e.a2, e.adof = e.e2, e.dof
        self._f_meas = (self._diag.A @ e.y + self._diag.B @ e.w if self._diag is not None
                        else np.asarray(self.model.f(e.y, e.w), dtype=float))
        pt, vx, vu = e.point, self._var_x, self._var_u  # x's own noise and what f carries
        if pt is not None:
            self._f_std = np.sqrt(vx + (pt.fx * pt.fx) @ vx + (pt.fu * pt.fu) @ vu)
        self._window.append(e)
        self._use_lin(e.q)
        self.Rb = e.Rb
        self.steps_in_cycle += 1

    def _converge(self) -> float:
        """Re-filter the window (Gauss–Newton) while that is predicted to matter.

        A re-filter that fits worse at its own linearisation point (the profile residual
        up by more than one std of its χ²) is undone. Returns the predicted effect of a
        further re-filter (see :meth:`_moved`).
        """
        z = self._point_of(self.R, self.b)
        moved = self._moved(z)
        refused = False
        for _ in range(self.MAX_RELIN):
            if moved <= 1.0:
                break
            kept = self._snapshot()
            before = self._profile()
            self._relinearise(z)
            if self._profile() > before + math.sqrt(2.0 * self._dof_window()):
                self._restore(kept)
                refused = True
                break
            z_new = self._point_of(self.R, self.b)
            self._contraction(z, z_new)
            z = z_new
            moved = self._moved(z)
        self._z_lin = z
        # new pairs are linearised at the estimate, unless a re-filter there was refused
        self._q_lin = self._runs[-1][0] if refused else self._q_of(z)
        return moved

    # ------------------------------------------------------------------ what a pair gives
    def _dim(self) -> tuple[int, float]:
        """``1 +`` the undetermined directions of ``[λ; θ]``, and ``gap``.

        ``M``: the square-root information of ``[λ; θ]`` (``ξ`` marginalised: the
        triangle's lower rows) in scaled coordinates. ``gap = 1/‖M⁻¹‖_F``, a lower bound
        on its smallest singular value (the scaled std of the weakest direction is at most
        ``1/gap``); when ``gap ≥ 1/DIM_STD`` every direction is determined, else the
        singular values are counted.
        """
        n, c = self.n, self.c
        R = self.R
        a_lam = self._a_lam if self._a_lam > 0.0 else self._a_q
        width = c - n
        scales = self._dim_scales
        scales[:n] = a_lam
        if R.shape[0] == c:
            M = R[n:, n:] * scales
            Mi, info = lapack.dtrtri(M)
            if info == 0:
                fro = float(np.sqrt(np.einsum('ij,ij->', Mi, Mi))) * self.s
                if math.isfinite(fro) and fro > 0.0 and fro <= self.DIM_STD:
                    return 1, 1.0 / fro
        M = (R[n:, n:] if R.shape[0] > n else np.zeros((0, width))) * scales
        sv = np.zeros(width)
        if M.shape[0]:
            vals = lapack.dgesdd(np.asfortranarray(M), compute_uv=0)[1]
            sv[:vals.shape[0]] = vals
        sv /= self.s
        undetermined = int(np.count_nonzero(sv < 1.0 / self.DIM_STD))
        inv = sv[sv > 0.0]
        gap = (0.0 if undetermined or inv.shape[0] < width
               else 1.0 / float(np.sqrt(np.sum(1.0 / (inv * inv)))))
        return 1 + undetermined, gap

    def _covariance(self) -> Array | None:
        """Covariance of ``q̂`` (n_f, n_f) in the internal chart, scaled by ``ŝ²``."""
        n, n_f = self.n, self.n_f
        Ti, info = lapack.dtrtri(self.R[2 * n:, 2 * n:])
        if info != 0 or not np.all(np.isfinite(Ti)):
            return None
        C = np.zeros((n_f, n_f))
        C[self._free_ix] = Ti @ Ti.T
        return np.asarray(C * (self.s * self.s), dtype=float)

    def _published(self, q: Array, C: Array, e: _Pair) -> tuple[Array, Array]:
        """``(q̂, C)`` in the user's normalisation (eq. 17).

        Known norm: ``q̂ = ± norm · q/‖q‖`` with the sign of a non-negative stage cost, and
        ``C`` mapped by its Jacobian ``(norm/‖q‖)(I − ûûᵀ)``: the covariance projected on
        the sphere's tangent space.
        """
        if self._norm is None:
            return q, C
        size = float(np.linalg.norm(q))
        unit = q / size
        J = (np.eye(self.n_f) - np.outer(unit, unit)) * (self._norm / size)
        out = self._norm * unit
        cost = float(out @ np.asarray(self.model.F(e.y, e.w), dtype=float))
        if cost < 0.0 or (cost == 0.0 and out[np.argmax(np.abs(out))] < 0.0):
            out = -out
        return out, J @ C @ J.T

    def _output(self, label: int, e: _Pair, moved: float) -> Estimate:
        """The record of a pair: dim, and at an identification the estimate (published)."""
        self.rss = self._prior.e2 + sum(w.e2 for w in self._window)
        resid = self.R @ self._z_lin - self.b  # energy not yet in the innovations
        self.rss += float(resid @ resid)
        self.dof = self._soft - self._free_params
        if self.scale == 'estimate' and self.dof >= 1:
            self.s = math.sqrt(max(self.rss, _TINY) / self.dof)
        action: Action = 'reinit' if e.start else 'intersect' if e.interior else 'skip'
        why = ('state off the dynamics: a new sequence' if self._jumped else
               'first pair of a sequence' if e.start else
               'u_k on a constraint: no stationarity, costate link dropped'
               if not e.interior else '')
        dim, gap = self._dim()
        self._identified = self._settled = False
        if dim != 1:
            return self.record(label, action, dim=dim, gap=gap,
                               reason=why or f'{dim - 1} direction(s) not yet determined')
        z = self._solve(self.R, self.b)
        C = None if z is None else self._covariance()
        if z is None or C is None:
            return self.record(label, action, dim=dim, gap=gap,
                               reason='dimension 1 but the factor is singular')
        if not self._convex(z):
            return self.record(label, action, dim=dim, gap=gap,
                               reason='degenerate weights: d2H/du2 not positive definite')
        self._identified = True
        change = self._change_test()
        if change is not None:
            return self._changed(label, action, change)
        q_z = self._q_of(z)
        q, C = self._published(q_z, C, e)
        std = np.sqrt(np.clip(np.diag(C), 0.0, None))
        rel = float(math.sqrt(max(float(np.trace(C)), 0.0)) / np.linalg.norm(q))
        self.publish(q, std, C)
        self._settled = rel <= self.SETTLE
        residual = self.rss / self.dof if self.dof > 0 else None
        certified = self._certify(rel, moved, q_z)
        return self.record(label, action, dim=1, identified=True, gap=gap,
                           residual=residual, error_bound=rel, certified=certified,
                           reason=why or 'identified')

    def _certify(self, rel: float, moved: float, q_z: Array) -> bool:
        """The certificate of the class notes; the verdict goes to :attr:`certificate`."""
        if not rel <= self.CERT_RMS:
            return self.uncertified(f'relative rms std {rel:.2g} > {self.CERT_RMS}')
        if moved > 1.0:
            return self.uncertified('linearisation not converged')
        far = self._prior.distance(q_z)
        if far > self.CERT_LIN:
            return self.uncertified(f'older pairs linearised far from the estimate: '
                                    f'relative distance {far:.2g} > {self.CERT_LIN}')
        if self.scale == 'given':
            if self.dof < 1:
                return self.uncertified('no degrees of freedom to check the residuals')
            limit = float(special.chdtri(self.dof, self.CERT_CHI2))
            if self.rss > limit:
                return self.uncertified(f'residuals inconsistent with the noise: '
                                        f'RSS {self.rss:.3g} > {limit:.3g}')
        self.certificate = Verdict(True, 'certified')
        return True

    # ------------------------------------------------------------------ change of q
    def _change_test(self) -> int | None:
        """Label of the most significant start of an inconsistent run, or ``None``.

        For every start ``j`` among the window's identified pairs, the innovations
        ``S_j`` (``D_j`` degrees of freedom) from ``j`` to now: ``P(χ²_D ≥ S/ŝ²)``, or the
        ``F`` test against the other pairs' scale when it is estimated; an alarm when the
        smallest is below :attr:`ALPHA` over the number of starts.
        """
        entries = [e for e in self._window if e.ident and e.adof > 0]
        if not entries:
            return None
        e2 = np.array([e.a2 for e in entries])[::-1].cumsum()[::-1]
        dof = np.array([e.adof for e in entries], dtype=float)[::-1].cumsum()[::-1]
        if self.scale == 'given':
            scaled = e2 / (self.s * self.s)
            pvals = special.chdtrc(dof, scaled)
        else:
            rest = self.rss - e2
            rest_dof = self.dof - dof
            ok = (rest_dof >= 1) & (rest > 0.0)
            if not np.any(ok):
                return None
            s2 = np.where(ok, rest / np.maximum(rest_dof, 1.0), 1.0)
            scaled = e2 / s2
            pvals = np.where(ok, special.fdtrc(dof, np.maximum(rest_dof, 1.0), scaled / dof),
                             1.0)
        if not float(pvals.min()) < self.ALPHA / len(entries):
            return None
        # the change point: the start with the largest likelihood ratio of a larger noise
        # from there on, S − D − D·ln(S/D) (S: scaled innovations, D: their dof)
        excess = np.where(scaled > dof, scaled - dof - dof * np.log(np.maximum(scaled, _TINY)
                                                                    / dof), 0.0)
        start = entries[int(np.argmax(excess))]
        window = list(self._window)
        i = window.index(start)
        while i > 0 and not window[i].start and not (window[i - 1].ident and window[i - 1].adof):
            i -= 1  # back over the untested pairs that begin its sequence
        return window[i].label

    def _changed(self, label: int, action: Action, start: int) -> Estimate:
        """Restart the estimate from the pair labelled ``start`` (a detected change)."""
        n, m = self.n, self.m
        kept = [e for e in self._window if e.label >= start]
        f_meas, f_std = self._f_meas, self._f_std
        self._restart_segment()
        self._start_next, self._f_meas = False, f_meas  # the next pair follows the kept ones
        self._f_std = f_std
        self.q = self.std = self.covariance = None
        for i, e in enumerate(kept):
            e.start = e.start or i == 0
            e.ident = False
            self._count(e)
            self._window.append(e)
            self._linearise(e, np.zeros(n + m), self._q0, np.zeros(n), meas=True)
            self._use_lin(self._q0)
        self.h = kept[0].label
        self.steps_in_cycle = len(kept)
        self._chain()
        z = self._solve_lin(self.R, self.b)
        for _ in range(3):  # Gauss–Newton over the kept pairs
            self._relinearise(z)
            z = self._solve_lin(self.R, self.b)
        self._z_lin, self._q_lin = z, self._q_of(z)
        self.change = start
        dim, gap = self._dim()
        self._identified = False
        self.uncertified('weights changed: restarted')
        return self.record(label, action, dim=dim, gap=gap,
                           reason=f'change detected: restarted from step {start}',
                           )._replace(change=start)
