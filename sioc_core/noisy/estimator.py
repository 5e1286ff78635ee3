r"""The noisy-data estimator: orchestration of the factor, the window and the policies.

``dim`` is ``1 +`` the number of directions of ``[λ_{k+1}; θ]`` that the data do not
determine at all: in coordinates scaled by the size of the known element (``θ``) and by
``|value| · max ‖Fu‖/‖fu‖`` over the segment (``λ``, the size stationarity implies), the
directions whose standard deviation exceeds ``Tuning.dim_std = 10⁴``. On noise-free data
the undetermined directions have no information at all, so ``dim`` falls as SIOC's does,
unless a direction SIOC resolves is itself weaker than that at the declared noise (sim 2
at σ = 10⁻³: one pair later); with noise, a direction determined only to worse than
``10⁴`` times its size counts as undetermined. ``dim == 1`` is an identification:
``weights`` is published with ``std`` and ``covariance`` at every such pair (however large
the std: ``certified`` says whether it is useful). The record's ``stats``
(docs/comparison.md): ``info_gap`` is ``1/‖M⁻¹‖_F`` of that scaled square-root
information ``M``, a lower bound on its smallest singular value (the weakest direction's
size over its std, ``≥ 10⁻⁴`` when identified); at an identification also
``rss_per_dof``, ``RSS / dof`` (about 1 when the noise model holds), and ``rel_std``, the
relative rms standard error ``sqrt(tr C_q)/‖q̂‖``. ``error_bound`` is ``None`` (no
first-order bound at the data's precision); ``steps_in_cycle`` the pairs of the segment.

``certified`` (every condition; the first failed one in :attr:`NoisyPMP.certificate`):
identified; ``4 · sqrt(tr C_q)/‖q̂‖ ≤ 0.1`` (``cert_rms``), so an error above 0.1 would be
a four-standard-deviation event; the linearisation has converged (a re-filter is predicted
to move the estimate by at most ``relin`` std); the pairs of the prior were linearised
within ``cert_lin`` ``‖q̂‖`` of ``q̂`` (farther, the prior's information is not that of the
pairs at ``q̂``); the residuals are consistent with the noise model: no change is detected
and, with ``scale='given'``, ``RSS`` is below the ``1 − 10⁻³`` quantile of ``χ²_dof``;
the estimate settled on the global mode (:mod:`sioc_core.noisy.modes`) at least
``tuning.window`` pairs ago; the profile likelihood along the scale of ``q`` is as curved
as the std says (checked once a window); the estimate has not jumped without a detected
change (:mod:`sioc_core.noisy.guard`). A misdeclared noise is named in the reason.

Change detection (:mod:`sioc_core.noisy.change`): at every identified pair; on an alarm
the estimate restarts from the change point, re-fitting the window's pairs from there (the
pairs before it are dropped, the published weights withdrawn); the record's ``reason`` is
``change detected: restarted from step j`` and :attr:`NoisyPMP.change` holds ``j`` on that
record.
"""

from __future__ import annotations

import math
from collections import deque
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from scipy import special
from scipy.linalg import lapack

from sioc_core import active
from sioc_core.base import EstimatorBase
from sioc_core.certificate import Verdict
from sioc_core.errors import ConfigError
from sioc_core.models import LinearModel
from sioc_core.noise_model import noise_from_params, stds
from sioc_core.noisy.change import change_point
from sioc_core.noisy.factor import PairFactor
from sioc_core.noisy.general import General
from sioc_core.noisy.guard import JumpGuard
from sioc_core.noisy.layout import Layout
from sioc_core.noisy.linear_quadratic import LinearQuadratic
from sioc_core.noisy.linearisation import ClosedForm, Taylor
from sioc_core.noisy.pair import Pair
from sioc_core.noisy.relinearise import Relinearisation
from sioc_core.noisy.settling import Settling
from sioc_core.noisy.srif import back_substitute
from sioc_core.noisy.srif import solve as srif_solve
from sioc_core.noisy.summary import DofCount, certify, statistics
from sioc_core.noisy.summary import dim as dimension
from sioc_core.noisy.summary import estimate as fit_at
from sioc_core.noisy.tuning import Tuning
from sioc_core.noisy.window import Window

if TYPE_CHECKING:
    from collections.abc import Mapping

    from numpy.typing import ArrayLike, NDArray

    from sioc_core.constraints import Box, Normalization
    from sioc_core.models import Model
    from sioc_core.noisy.linearisation import Linearisation
    from sioc_core.records import Action, Estimate

    Array = NDArray[np.float64]

__all__ = ['NoisyPMP', 'linearisation', 'noise_arguments']

Scale = Literal['given', 'estimate']
Loss = Literal['l2', 'huber']
_TINY = float(np.finfo(float).tiny)


def linearisation(model: Model, layout: Layout, tuning: Tuning) -> Linearisation:
    """The :class:`~sioc_core.noisy.linearisation.Linearisation` of ``model``."""
    if isinstance(model, LinearModel):
        if model.kind == 'diagonal':
            return LinearQuadratic(model, layout, tuning.hard)
        return General(ClosedForm(model), layout, tuning.hard)
    return General(Taylor(model), layout, tuning.hard)


def noise_arguments(model: Model, params: Mapping[str, Any]) -> dict[str, Any]:
    """``state_std``, ``control_std``, ``scale``, ``loss`` of :class:`NoisyPMP`.

    The noise is the schema's one :class:`~sioc_core.noise_model.Noise`
    (:func:`~sioc_core.noise_model.noise_from_params`); ``noise.loss`` is ``l2`` (default)
    or ``huber``. A missing or bad value raises :class:`ConfigError` naming its key.
    """
    noise = noise_from_params(params, model.n, model.m)
    if noise is None:
        raise ConfigError('noise.state_std',
                          'missing (the noisy-data estimator needs the noise stds)')
    loss = params.get('noise.loss') or 'l2'
    if loss not in ('l2', 'huber'):
        raise ConfigError('noise.loss', f"expected 'l2' or 'huber', got {loss!r}")
    return {'state_std': noise.state_std, 'control_std': noise.control_std,
            'scale': noise.scale, 'loss': loss}


def _cholesky(S: Array) -> Array:
    """Lower Cholesky factor of a covariance (a tiny ridge if it is only semidefinite)."""
    try:
        return np.asarray(np.linalg.cholesky(S), dtype=float)
    except np.linalg.LinAlgError:
        ridge = 1e-12 * max(float(np.trace(S)), _TINY) * np.eye(S.shape[0])
        return np.asarray(np.linalg.cholesky(S + ridge), dtype=float)


def _weak_prior(lay: Layout, tuning: Tuning) -> tuple[Array, NDArray[np.intp]]:
    """Rows of the weak prior on ``θ`` and its ridge's places (:meth:`NoisyPMP._solve_lin`).

    ``θ`` near the known element's value, std ``kappa`` times it; a ridge far below the
    data on ``(ε_ξ, λ)``: every direction is solvable before the data determine it; once
    they do, its effect is ``O((std / (kappa a))²)``.
    """
    n, c, p = lay.n, lay.c, lay.p
    wq = 1.0 / (tuning.kappa * lay.a_q)
    L = np.zeros((c, c + 1))
    L[2 * n + np.arange(p), 2 * n + np.arange(p)] = wq
    L[2 * n + np.arange(p), c] = wq * lay.q0[lay.free]
    return L, np.arange(2 * n)


class NoisyPMP(Settling, EstimatorBase):
    r"""Online maximum-likelihood IOC from noisy pairs, with calibrated uncertainty.

    See :mod:`sioc_core.noisy` for the model and the algorithm, and
    :mod:`sioc_core.noisy.estimator` for ``dim``, the certificate and change detection.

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
        common factor ``ŝ² = RSS / dof`` is estimated (``RSS``: the squared whitened
        innovations; ``dof``: :class:`~sioc_core.noisy.DofCount`) and scales the
        covariance.
    loss : {'l2', 'huber'}
        ``huber``: residuals beyond ``tuning.huber`` stds weigh in linearly (heavy tails).
    tuning : Tuning, optional
        The constants (:class:`~sioc_core.noisy.tuning.Tuning`); default the documented.

    Attributes
    ----------
    tuning, layout : Tuning, Layout
        The constants; the unknowns and the chart of ``q``.
    sigma_x, sigma_u, scale : as given
    s, rss, dof : float, float, int
        Noise scale (1, or ``ŝ``), the squared whitened innovations and their dof.
    q, std, covariance : ndarray or None
        Latest published weights, standard errors and covariance (read only).
    R, b : ndarray
        Square-root information ``[R | b]`` of the separator ``(ε_ξ, λ_{k+1}, θ)``.
    h, steps_in_cycle, k, change, certificate
        Segment start and pairs, pairs processed, restart label, latest verdict.
    """

    method = 'noisy'
    stats_keys = ('info_gap', 'rss_per_dof', 'rel_std')  # Estimate.stats (docs/comparison.md)

    def __init__(self, model: Model, normalization: Normalization, box: Box | None = None,
                 *, state_std: ArrayLike, control_std: ArrayLike,
                 scale: Scale = 'given', loss: Loss = 'l2', tuning: Tuning | None = None
                 ) -> None:
        self.sigma_x = stds('state_std', state_std, model.n)
        self.sigma_u = stds('control_std', control_std, model.m)
        if scale not in ('given', 'estimate'):
            msg = f"scale must be 'given' or 'estimate', got {scale!r}"
            raise ValueError(msg)
        self.scale: Scale = scale
        if loss not in ('l2', 'huber'):
            msg = f"loss must be 'l2' or 'huber', got {loss!r}"
            raise ValueError(msg)
        self.loss: Loss = loss
        self.tuning = Tuning() if tuning is None else tuning
        # everything reset() (called by the base) needs, built from the arguments alone
        self.layout = Layout.build(model, normalization, self.sigma_x, self.sigma_u)
        self.lin = linearisation(model, self.layout, self.tuning)
        self.factor = PairFactor(self.layout, self.lin)
        self._jump_limit = float(special.chdtri(model.n, self.tuning.jump))
        self._chi2_median = float(special.chdtri(model.n, 0.5))
        self._weak = _weak_prior(self.layout, self.tuning)
        super().__init__(model, normalization, box)

    @classmethod
    def from_params(cls, model: Model, normalization: Normalization, box: Box | None,
                    params: Mapping[str, Any]) -> NoisyPMP:
        """From a validated mapping: ``noise.state_std``, ``noise.control_std``, ``noise.scale``.

        A missing or bad value raises :class:`ConfigError` naming its key.
        """
        return cls(model, normalization, box, **noise_arguments(model, params))

    def reset(self) -> None:
        """Forget everything: pairs, prior and the latest estimate."""
        super().reset()
        self._restart_segment()
        self.change: int | None = None

    def _restart_segment(self) -> None:
        lay = self.layout
        n = lay.n
        hist = self.tuning.history if self.lin.lambda_free else 0  # (general: too slow)
        self.window = Window(lay, self.factor, hist)
        self.policy = Relinearisation(lay, self.tuning)
        self.dofs = DofCount(n, lay.m, lay.p)
        self._z_lin = np.zeros(lay.c)  # linearisation solution (shrunk)
        self._z_lin[2 * n:] = lay.q0[lay.free]
        self._q_lin = lay.q0.copy()
        self._start_next, self._jumped = True, False
        self._f_meas: Array | None = None  # f(y, w) of the last pair
        self._f_chol = np.diag(self.sigma_x)  # of the covariance of the next x − f(y, w)
        self._f_cov: Array | None = None
        self._recent: deque[float] = deque(maxlen=self.tuning.window)  # jump statistics
        self._a_lam = 0.0  # scale of λ in dim (max ‖Fu‖/‖fu‖ · a_q)
        self.rss, self.dof, self.s = 0.0, 0, 1.0
        self._identified = False
        # the pairs are linearised at their measurements until the weights are known to
        # ``settle`` (relative rms std): a state moved by a poor q̂ would cost exactness
        self._settled = False
        self._next_check = 0  # the pair from which a degenerate estimate gets a mode check
        self._ray_ok_until = 0  # the certificate's ray check holds until this pair
        self._misdeclared: float | None = None  # noise factor once found misdeclared
        self._a2 = (0.0, 0)  # the segment's innovations as they arrived, their dof
        self._started = self._rebuilt = 0  # the newest sequence's start; the last rebuild
        self._settled_at: int | None = None  # first settled: the change test waits from it
        self.h: int | None = None
        self.steps_in_cycle = 0
        self.guard = JumpGuard(lay.p, self.tuning.alpha)

    def break_sequence(self) -> None:
        """The next pair does not follow the last one: state and costate start afresh."""
        self._start_next = True

    # ------------------------------------------------------------------ the step
    def update(self, x: ArrayLike, u: ArrayLike, step: int | None = None) -> Estimate:
        """Process the pair ``(x_k, u_k)`` (measured) and return what it produced.

        Raises
        ------
        ValueError
            Wrong length or non-finite values; the estimator state is unchanged.
        """
        xa, ua = (a.copy() for a in self.check_pair(x, u))  # kept raw in the window
        self.window.huber = self.tuning.huber * self.s if self.loss == 'huber' else None
        prep = self.lin.prepare(xa, ua)
        self.change = None
        label = self.label(step)
        e = self._new_pair(xa, ua, label, prep)
        self._add(e)
        z, moved = self._converge(settled=self._settled, identified=self._identified)
        z, moved = self._leave_window(z, moved)
        return self._output(label, e, moved)

    def _new_pair(self, x: Array, u: Array, label: int, prep: Any) -> Pair:
        """The window entry of a pair: interior (eq. 18), and whether it starts a sequence.

        A state off ``f(y_k, w_k)`` at the χ² level ``tuning.jump`` (whitened by the
        covariance of ``x_{k+1} − f(y_k, w_k)``) is a re-excitation or a missing step:
        state and costate start afresh, ``q`` is kept.
        """
        start = self._start_next
        jump = False
        if not start and self._f_meas is not None:
            d = lapack.dtrtrs(self._f_chol, x - self._f_meas, lower=1)[0] / self.s
            # an estimated scale without the dof to estimate it: only gross jumps (100 stds);
            # and relative to the recent level (a misdeclared noise is not a jump)
            early = self.scale == 'estimate' and self.dof < 4 * (self.n + self.m)
            d2, recent = float(d @ d), self._recent
            jump = d2 > (1e4 * self.n if early else self._jump_limit)
            if jump and not early and len(recent) >= 5:  # relative to the recent level
                jump = d2 > self._jump_limit * max(1.0, float(np.median(recent))
                                                   / self._chi2_median)
            recent.append(d2)  # (the median: a re-excitation does not move the level)
        self._jumped = jump
        e = Pair(x, u, self.box.interior(u, active.margin(self.box, self.sigma_u, self.s)),
                 start or jump, label, prep)
        self._start_next = False
        e.ident = self._settled  # its innovation is tested for a change
        if self.h is None:
            self.h = label
        self.dofs.count(e)
        return e

    def _add(self, e: Pair) -> None:
        """Step the new pair at the measurement, then (once settled) at its filtered value."""
        lay, win = self.layout, self.window
        n, m = lay.n, lay.m
        f_prev = win.last_f()
        Rb0 = win.Rb
        win.set_point(e, np.zeros(n + m), self._q_lin, self._z_lin[n:2 * n], meas=True)
        self.factor.step(Rb0, f_prev, e)
        fu_norm, Fu_norm = self.lin.lam_norms(e)
        if fu_norm > 0.0:
            self._a_lam = max(self._a_lam, lay.a_q * Fu_norm / fu_norm)
        if self._settled:
            z1 = self._point_of(e.R, e.b)
            eps = back_substitute(e.elim, n + m, z1)
            win.set_point(e, lay.sxu * eps, self._q_lin, z1[n:2 * n])
            self.factor.step(Rb0, f_prev, e)
        e.a2, e.adof = e.e2, e.dof
        self._a2 = (self._a2[0] + e.a2, self._a2[1] + e.adof)
        if e.start:
            self._started = self.k
        self._f_meas = self.lin.f_meas(e)
        cov = self.lin.f_cov(e)
        if cov is not self._f_cov:  # (constant for linear models: factored once)
            self._f_cov, self._f_chol = cov, _cholesky(cov)
        win.append(e, e.q)
        self.steps_in_cycle += 1

    # ------------------------------------------------------------------ solves
    # ------------------------------------------------------------------ output
    def _output(self, label: int, e: Pair, moved: float) -> Estimate:
        """The record of a pair: dim, and at an identification the estimate (published)."""
        lay, win, tun = self.layout, self.window, self.tuning
        self.rss = win.prior.e2 + sum(w.e2 for w in win.pairs)
        resid = self.R @ self._z_lin - self.b  # energy not yet in the innovations
        self.rss += float(resid @ resid)
        self.dof = self.dofs.dof
        if self.scale == 'estimate' and self.dof >= 1:
            self.s = math.sqrt(max(self.rss, _TINY) / self.dof)
        action: Action = 'reinit' if e.start else 'intersect' if e.interior else 'skip'
        why = ('state off the dynamics: a new sequence' if self._jumped else
               'first pair of a sequence' if e.start else
               'u_k on a constraint: no stationarity, costate link dropped'
               if not e.interior else '')
        dim, gap = dimension(self.R, lay, self._a_lam, self.s, tun.dim_std)
        self._identified = self._settled = False
        if dim != 1:
            return self.record(label, action, dim=dim, stats={'info_gap': gap},
                               reason=why or f'{dim - 1} direction(s) not yet determined')
        z = srif_solve(self.R, self.b)
        due = self.lin.lambda_free and self.k >= self._next_check
        if z is not None and due and not self._convex(z):
            z = self._global_mode(z)[0]  # never stuck: a start of its own (modes.py)
        fit = None if z is None else fit_at(z, self.R, lay, self.s, self.model, e)
        if fit is None:
            return self.record(label, action, dim=dim, stats={'info_gap': gap},
                               reason='dimension 1 but the factor is singular')
        if not self._convex(fit.z):
            return self.record(label, action, dim=dim, stats={'info_gap': gap},
                               reason='degenerate weights: d2H/du2 not positive definite')
        self._identified = True
        tested = self._settled_at is not None and self.k - self._settled_at >= tun.min_segment
        noise = self.s * (self._misdeclared or 1.0)  # once misdeclared: the noise found
        change = None if not tested else change_point(
            win.pairs, alpha=tun.alpha, scale=self.scale, s=noise, rss=self.rss, dof=self.dof)
        fit, consistent, change = self._check_mode(fit, change, e)
        if fit is None:
            return self.record(label, action, dim=dim, stats={'info_gap': gap},
                               reason='degenerate weights: d2H/du2 not positive definite')
        if change is not None:
            return self._changed(label, action, change)
        q_z, q, C, std, rel = fit.q_z, fit.q, fit.C, fit.std, fit.rel
        f = self._misdeclared or 1.0  # found misdeclared: the std of the noise found
        self.publish(q, std * f, C * (f * f))
        self._settled = rel <= tun.settle and consistent
        if self._settled and self._settled_at is None:
            self._settled_at = self.k  # first settled on the global mode
        self.certificate = certify(tun, rel, moved, win.prior.distance(q_z),
                                           self.scale, self.rss, self.dof)
        young = self._settled_at is None or self.k - self._settled_at < tun.window
        if self.certificate.certified and young:
            self.certificate = Verdict(False, 'not settled for a window yet (a new segment)')
        self.certificate = self.guard.check(self.certificate, q, C * (f * f),
                                            armed=self._settled_at is not None)
        if self._misdeclared is not None and not self.certificate.certified:
            why = (f'noise misdeclared: residuals {self._misdeclared:.3g} times the declared '
                   'noise; set noise.scale: estimate')
            self.certificate = Verdict(False, why)
        ray_due = self.lin.lambda_free and self.k >= self._ray_ok_until
        if (self.certificate.certified and ray_due
                and not self._ray(fit)):
            self.certificate = Verdict(False, 'profile likelihood flatter than the std says '
                                              'along the scale of q (a wrong mode?)')
        stats = statistics(gap, self.rss, self.dof, rel * f)  # the published std's
        return self.record(label, action, dim=1, identified=True, stats=stats,
                           certified=self.certificate.certified, reason=why or 'identified')

    def _changed(self, label: int, action: Action, start: int) -> Estimate:
        """Restart the estimate from the pair labelled ``start`` (a detected change)."""
        lay = self.layout
        kept = [e for e in self.window.pairs if e.label >= start]
        f_meas, f_chol, f_cov, recent = self._f_meas, self._f_chol, self._f_cov, self._recent
        self._restart_segment()
        self._start_next, self._f_meas = False, f_meas  # the next pair follows the kept ones
        self._f_chol, self._f_cov, self._recent = f_chol, f_cov, recent
        self.q = self.std = self.covariance = None
        for i, e in enumerate(kept):
            e.start = e.start or i == 0
            e.ident = False
            self.dofs.count(e)
        self.h = kept[0].label
        self.steps_in_cycle = len(kept)
        z = self.window.refit(kept, self._solve_lin, passes=3)
        self._z_lin, self._q_lin = z, lay.q_of(z)
        self.change = start
        dim, gap = dimension(self.R, lay, self._a_lam, self.s, self.tuning.dim_std)
        self._identified = False
        self.certificate = Verdict(False, 'weights changed: restarted')
        return self.record(label, action, dim=dim, stats={'info_gap': gap},
                           reason=f'change detected: restarted from step {start}',
                           )._replace(change=start)
