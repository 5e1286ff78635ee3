"""The tuning of :class:`~sioc_core.noisy.NoisyPMP`: one frozen record, validated once.

Every constant of the noisy-data estimator lives here (GTSAM's ``*Params`` objects): the
window, the re-linearisation policy, the weighting of the constraints, the rules of
``dim``, settling and the certificate, and the change test. ``NoisyPMP(...,
tuning=Tuning(window=50))`` changes one; the defaults are the documented ones.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

__all__ = ['Tuning']


@dataclass(frozen=True, slots=True)
class Tuning:
    """Constants of the noisy-data estimator (see :mod:`sioc_core.noisy`).

    Attributes
    ----------
    window : int
        Pairs kept raw (re-linearised); older ones live in the prior.
    window_max : int
        ... and up to this many while the estimate is not settled (see ``settle``).
    relin : float
        Re-filter the window when that is predicted to move the estimate by this many stds.
    relin_max : float
        ... or when the estimate is this many stds from the window's linearisation.
    rho_min : float
        Bounds ``[rho_min, 1/rho_min]`` of the observed Gauss–Newton contraction.
    relin_rel : float
        Before identification: re-filter when the estimate moved by this fraction.
    max_relin : int
        At most this many re-filters per pair.
    history : int
        Marginalised pairs kept (with their factors) so the prior can be re-linearised;
        0: none (the prior's linearisation is final).
    lag : int
        Once settled (linear models), pairs leave the window ``lag`` at a time: when it
        holds ``window + lag`` pairs it is re-filtered once (every pair at its smoothed
        values) and the oldest ``lag`` are marginalised, so each pair enters the prior
        linearised at its values smoothed by at least ``window`` later pairs, not at its
        filtered value (whose noise, left in the Jacobians, biases ``q̂`` pair after pair);
        0: one pair at a time, at its latest linearisation.
    relin_prior : float
        Re-linearise the prior (the history with the window) when the estimate is this
        many of its stds from the history's linearisation points.
    mode_passes : int
        Gauss–Newton passes per start of the global-mode check (:mod:`~sioc_core.noisy.modes`).
    mode_p : float
        The mode's window cost must have a ``χ²`` p-value above this to settle on it; an
        alarm is only raised when no single ``q`` reaches it.
    misdeclared : float
        An alarm whose earlier pairs show a noise this many times the declared one (and
        inconsistent at ``cert_chi2``) is reported as misdeclared noise, not a change.
    huber : float
        Threshold of the Huber loss, in stds (``loss='huber'``).
    min_segment : int
        The change test starts this many pairs after the estimate first settled (on the
        global mode) in a segment.
    kappa : float
        Std, in units of the known element, of the prior that only sets the linearisation.
    hard : float
        Weight of the whitened constraint rows (the weighting method).
    jump : float
        A state whose whitened offset from ``f(y, w)`` of the previous pair (``χ²_n`` under
        the noise model, by the full covariance of ``x − f(y, w)``) has a p-value below
        this starts a new sequence.
    convex : float
        ``∂²H/∂u²`` counts as positive definite above this fraction of its largest
        eigenvalue.
    dim_std : float
        A direction counts as undetermined when its scaled std exceeds this: the data say
        nothing about it (on noise-free data such directions have no information at all).
    settle : float
        Pairs are linearised at their smoothed values once the relative rms std is below.
    cert_rms : float
        Certified needs ``4 · relative rms std ≤ 0.1``.
    alpha : float
        False-alarm probability per pair of the change test.
    cert_chi2 : float
        χ² level of the overall residual check of the certificate.
    cert_lin : float
        Certified needs the prior's pairs linearised within this relative distance of q̂.
    """

    window: int = 20
    window_max: int = 100
    relin: float = 0.1
    relin_max: float = 3.0
    rho_min: float = 0.05
    relin_rel: float = 0.1
    max_relin: int = 2
    history: int = 1000
    lag: int = 20
    relin_prior: float = 1.0
    mode_passes: int = 6
    mode_p: float = 1e-4
    misdeclared: float = 1.5
    huber: float = 1.345
    min_segment: int = 5
    kappa: float = 10.0
    hard: float = 1e4
    jump: float = 1e-6
    convex: float = 1e-3
    dim_std: float = 1e4
    settle: float = 0.3
    cert_rms: float = 0.025
    alpha: float = 1e-4
    cert_chi2: float = 1e-3
    cert_lin: float = 0.25

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (value > 0 or (f.name in ('history', 'lag') and value == 0)):
                msg = f'Tuning.{f.name} must be positive, got {value!r}'
                raise ValueError(msg)
        if self.window_max < self.window:
            msg = f'Tuning.window_max ({self.window_max}) must be >= window ({self.window})'
            raise ValueError(msg)
        if not 0.0 < self.rho_min < 1.0:
            msg = f'Tuning.rho_min must be in (0, 1), got {self.rho_min}'
            raise ValueError(msg)
