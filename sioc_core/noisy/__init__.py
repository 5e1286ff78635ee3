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
The constraint rows are whitened by their noise and weighted by ``W`` (``Tuning.hard``): the
weighting method for equality constraints, so every residual vanishes at the truth and
noise-free data give the exact ``q``. The rows below the triangle are the innovation of the
pair (its χ² contribution); the first ``n + m`` rows give the pair's smoothed values by
back substitution.

The constraints are bilinear (``Fx(x)ᵀq``: the noisy pairs multiply the unknown weights):
linearised at a poor point, the information of a pair is wrong, and a Jacobian taken at
the noisy measurement of a pair below the noise biases ``q̂``. So the last ``Tuning.window``
raw pairs are kept with the prior of the window's start and re-filtered (one Gauss–Newton
pass over the window: every pair at its smoothed ``(x̂, û, λ̂)`` and the current ``q̂``)
whenever that is predicted to move the estimate by more than ``Tuning.relin`` of its std (the
estimate's distance from the window's linearisation in stds, times the contraction the
last re-filters showed). A re-filter that fits worse at its own point is undone. The
oldest pair is then marginalised into the prior; until the estimate has settled (below)
the window grows to ``Tuning.window_max`` pairs instead, so no pair enters the prior
linearised at an undetermined ``q̂``; once settled, pairs leave it ``Tuning.lag`` at a
time, after one more re-filter, so each enters the prior linearised at its values smoothed
by at least ``Tuning.window`` later pairs (at its filtered value, the noise left in the
Jacobians biases ``q̂`` pair after pair). The pairs stay linearised at their
measurements (which keeps noise-free data exact for any ``q̂``) until the relative rms
std is below ``Tuning.settle``; before the weights are determined, ``q̂`` of the
linearisation is the estimate under a weak prior (every weight the known element's value,
std ``Tuning.kappa`` times it), used for nothing else. Weights with ``∂²H/∂u²`` not positive
definite (a control weight 0: the stationarity then no longer determines ``u`` and such a
model explains any control) are never linearised at nor published.

Control box (eq. 18): a pair whose control is within ``max(tolerance,`` ``active.WIDTH``
``σ_u)`` of a bound gives no stationarity rows, and its costate equation is not used
either (on data of a clipped controller it does not hold across clipped steps): its
``λ_k`` is marginalised, as SIOC restarts there. The dynamics and everything learnt about
``q`` carry on. A missing step (:meth:`NoisyPMP.break_sequence`), or a state more than
``Tuning.jump`` stds off the dynamics (a re-excitation), starts a new sequence: state
and costate are marginalised, ``q``'s information is kept.

Known norm (eq. 17): solved in the chart ``q_i = 1`` of a control weight (the feature with
the most curvature in ``u``, whose weight cannot be 0 in a non-degenerate problem) and
rescaled on output; the PMP conditions are homogeneous in ``(λ, q)``, and the covariance
is mapped by the Jacobian of the rescaling, i.e. projected on the sphere's tangent space.

The package, one role per module (as GTSAM separates factors, the smoother and its
parameters):

- :mod:`~sioc_core.noisy.tuning`: :class:`Tuning`, every constant, frozen;
- :mod:`~sioc_core.noisy.layout`: the unknowns and the chart of ``q``;
- :mod:`~sioc_core.noisy.linearisation`: the typed protocol a model is seen through, with
  :mod:`~sioc_core.noisy.general` (any model) and
  :mod:`~sioc_core.noisy.linear_quadratic` (``x⁺ = Ax + Bu``, diagonal quadratic features);
- :mod:`~sioc_core.noisy.factor`: the pair factor; :mod:`~sioc_core.noisy.srif`: the
  square-root information kernel (absorb, marginalise, solve, covariance, innovation);
- :mod:`~sioc_core.noisy.window`: the fixed-lag window and its prior;
- :mod:`~sioc_core.noisy.relinearise`: the re-linearisation policy;
- :mod:`~sioc_core.noisy.change`: the change detector;
- :mod:`~sioc_core.noisy.summary`: ``dim``, the covariance, the certificate;
- :mod:`~sioc_core.noisy.estimator`: :class:`NoisyPMP`, orchestration only.
"""

from sioc_core.noisy.estimator import NoisyPMP
from sioc_core.noisy.tuning import Tuning

__all__ = ['NoisyPMP', 'Tuning']
