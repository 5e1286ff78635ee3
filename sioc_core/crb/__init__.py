r"""Cramér–Rao bound on the weights ``q`` from noisy measurements of ``x`` and ``u``.

Measurement model: the observed pairs are ``x̃_k = x_k + v_k``, ``ũ_k = u_k + w_k``
(``k = 0 … K-1``), with independent Gaussian noise of known standard deviations per
coordinate, ``σ_x`` (n,) and ``σ_u`` (m,). The true pairs are a *prediction*
``(x_k(θ), u_k(θ))`` of a model whose parameters ``θ`` are the free weights plus
nuisance parameters. The Fisher information is ``JᵀJ`` of the whitened predictions
``J = ∂[(x_k/σ_x), (u_k/σ_u)]/∂θ``; the bound on the covariance of any unbiased
estimator is its inverse. The nuisance is projected out (the efficient information of
``q``, ``J_qᵀ(I − P_n)J_q`` with ``P_n`` the projector on the nuisance columns), so
nuisance the data cannot determine costs nothing.

The free weights: with a known element ``q_i = value`` (eq. 17) the others, and the
known element has std 0; with a known norm the tangent space of the sphere at ``q``.

Two prediction models:

- **PMP** (:func:`crb_pmp`): all a method that assumes no horizon can use. Nuisance: the
  first state and the terminal costate. The prediction solves the PMP conditions
  (eqs. 6-7) as one two-point boundary-value system::

      x_{k+1} = f(x_k, u_k)
      Fu(k)ᵀq + fu(k)ᵀλ_{k+1} = 0
      λ_k = Fx(k)ᵀq + fx(k)ᵀλ_{k+1}

  for ``x_1 …, u_0 …, λ_1 …`` given ``x_0`` and the last costate (:func:`pmp_prediction`).
  It is never propagated through ``fx⁻ᵀ`` (singular for the paper's simulation 2).
  Linear models with quadratic features make it linear: Newton converges in one step.
  Nonlinear models take Newton steps; the Hessian of the Hamiltonian
  ``qᵀF + λᵀf`` is taken by central differences of the model's Jacobians (exact for
  :class:`~sioc_core.models.LinearModel`). The derivatives of the prediction w.r.t.
  ``θ`` are exact (implicit-function theorem on the linearised system).

  *Control box* (eq. 18): a step whose control is on a bound has no stationarity and,
  for clipped-controller data, no costate equation across it. Every maximal run of
  interior, consecutive steps is its own PMP segment with its own nuisance (first state,
  last costate); ``q`` is shared. The measurements of active steps carry no
  information on ``q`` and are not used (nor is the dynamics across an active window:
  under this model the unclipped components of an active control are not described).

- **LQR** (:func:`crb_lqr`): the infinite horizon is known (linear systems only).
  Nuisance: ``x_0``. The prediction is the closed loop ``u = clip(−K(q) x)``, ``K`` from
  the discrete algebraic Riccati equation; its derivatives are exact (a discrete
  Lyapunov equation per weight, :func:`lqr_prediction`).

An efficient estimator's error is ``e ~ N(0, C_q)``; :func:`efficient_error` gives the
quantiles of ``‖e‖/‖q‖``. :func:`relative_noise` is the convention "σ times the
per-coordinate std of the clean trajectory".

The package, one concern a module: :mod:`~sioc_core.crb.chart` (the chart of the
normalisation), :mod:`~sioc_core.crb.bound` (the bound from whitened Jacobian blocks, its
summaries), :mod:`~sioc_core.crb.tpbvp` (the PMP two-point boundary-value solve),
:mod:`~sioc_core.crb.pmp` (segments, nuisance fit, :func:`crb_pmp`),
:mod:`~sioc_core.crb.fits` (the ML fit :func:`fit_pmp`), :mod:`~sioc_core.crb.lqr_model`
(:func:`crb_lqr`). Shared with the estimators: the active-control rule
(:mod:`sioc_core.active`), the LQR gain (:mod:`sioc_core.lqr`), the Hessian of the
Hamiltonian (:mod:`sioc_core.hamiltonian`), the noise stds (:mod:`sioc_core.noise_model`).
"""

from __future__ import annotations

from sioc_core.active import active_steps, interior_runs
from sioc_core.crb.bound import RANK_RTOL, CramerRaoBound, efficient_error, relative_noise
from sioc_core.crb.chart import chart, chart_jacobian, normalise, tangent_basis
from sioc_core.crb.fits import MAX_NFEV, PMPFit, fit_pmp
from sioc_core.crb.lqr_model import crb_lqr, lqr_prediction
from sioc_core.crb.pmp import crb_pmp
from sioc_core.crb.tpbvp import PMPSolution, pmp_prediction
from sioc_core.lqr import lqr_gain

__all__ = [
    'MAX_NFEV',
    'RANK_RTOL',
    'CramerRaoBound',
    'PMPFit',
    'PMPSolution',
    'active_steps',
    'chart',
    'chart_jacobian',
    'crb_lqr',
    'crb_pmp',
    'efficient_error',
    'fit_pmp',
    'interior_runs',
    'lqr_gain',
    'lqr_prediction',
    'normalise',
    'pmp_prediction',
    'relative_noise',
    'tangent_basis',
]
