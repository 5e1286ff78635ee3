"""What every online estimator shares: :class:`EstimatorBase` and :class:`CycleEstimator`.

Every estimator works on the paper's per-pair blocks ``S_k`` (eq. 7) and ``M_k`` (eq. 9)
(:mod:`sioc_core.blocks`) and is driven through :class:`sioc_core.online.OnlineEstimator`.
:class:`EstimatorBase` holds the input checks (:meth:`~EstimatorBase.pair`), the previous
pair's state for eq. (18), reset / :meth:`~EstimatorBase.break_sequence`, publishing, the
records and :meth:`~EstimatorBase.batch`; :class:`CycleEstimator` adds the cycle's limits
and judges its identifications by the one certificate rule.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, ClassVar, TypeVar

import numpy as np
from scipy.linalg import blas

from sioc_core.agreement import Agreement
from sioc_core.certificate import CertificateRule, Evidence, Verdict
from sioc_core.checks import DynamicsCheck, Feasibility
from sioc_core.constraints import Box
from sioc_core.errors import ConfigError
from sioc_core.linalg import EPS
from sioc_core.online import OnlineEstimator, batch
from sioc_core.records import Estimate

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from numpy.typing import ArrayLike, NDArray

    from sioc_core.certificate import Theorem1Monitor
    from sioc_core.constraints import Normalization
    from sioc_core.models import Model
    from sioc_core.records import Action

    Array = NDArray[np.float64]

#: ``OnlineEstimator`` and ``batch`` live in :mod:`sioc_core.online` (re-exported here)
__all__ = ['CycleEstimator', 'EstimatorBase', 'OnlineEstimator', 'batch']

E = TypeVar('E', bound='EstimatorBase')
C = TypeVar('C', bound='CycleEstimator')


class EstimatorBase:
    """Base of the online estimators: checks, eq. (18) bookkeeping, publishing, batch.

    Parameters
    ----------
    model : Model
        Dynamics and features.
    normalization : Normalization
        How the scale of ``q`` is fixed (eq. 17).
    box : Box, optional
        Control constraints for eq. (18); default unconstrained.

    Attributes
    ----------
    method : str
        Registry name of the method (class attribute).
    n, m, n_f, N : int
        State, control and feature dimensions; ``N = n + n_f`` (read only).
    q : ndarray (n_f,) or None
        Latest published weights ``q̂`` (read only).
    std, covariance : ndarray or None
        Their standard errors (n_f,) and covariance (n_f, n_f), when the method gives
        them (read only).
    S_prev : ndarray (m, N)
        ``S_{k-1}``, the previous pair's stationarity rows (eq. 7).
    prev_interior : bool or None
        ``u_{k-1} ∈ int(U)``; ``None`` when no previous pair follows (eq. 18).
    h : int or None
        Label of the pair that started the current cycle (``None``: no cycle).
    steps_in_cycle : int
        Steps since ``h``.
    k : int
        Number of pairs processed.
    certificate : Verdict
        Verdict of the latest identification (:mod:`sioc_core.certificate`).
    agreeing : Agreement
        The sequence's earlier estimates for check 4 (:mod:`sioc_core.agreement`).
    """

    method: str = ''
    certificate_rule: CertificateRule = CertificateRule()
    #: the method is meant for noisy pairs: without a declared precision its dynamics
    #: check looks for jumps against the recent defects (``DynamicsCheck(adaptive=True)``)
    noisy_data: ClassVar[bool] = False
    #: the keys of :attr:`Estimate.stats <sioc_core.records.Estimate.stats>` the method
    #: fills, each defined in the table of docs/comparison.md
    stats_keys: ClassVar[tuple[str, ...]] = ()

    def __init__(self, model: Model, normalization: Normalization,
                 box: Box | None = None) -> None:
        n_f = model.n_f
        normalization.check(n_f)
        self.model = model
        self.n, self.m, self.n_f = model.n, model.m, n_f
        self.N = model.n + n_f
        self.normalization = normalization
        self.box = box if box is not None else Box()
        self.precision: Array | None = None  # declared absolute precision of [x; u]
        self.reset()

    @classmethod
    def from_params(cls: type[E], model: Model, normalization: Normalization,
                    box: Box | None, params: Mapping[str, Any]) -> E:
        """Build from a validated problem-file mapping (:func:`sioc_core.schema.validate`)."""
        raise NotImplementedError

    def reset(self) -> None:
        """Forget everything: cycle, previous pair and the latest estimate."""
        self.q: Array | None = None
        self.std: Array | None = None
        self.covariance: Array | None = None
        self.k = 0
        self.S_prev = np.zeros((self.m, self.N))
        self.prev_interior: bool | None = None
        self.h: int | None = None
        self.steps_in_cycle = 0
        self.certificate = Verdict(False, 'no identification yet')
        self.dynamics = DynamicsCheck(self.model, self.precision, self.noisy_data)
        self.feasibility = Feasibility(self.model)
        self._off_note = ''
        self._pair: tuple[Array, Array] | None = None
        self.agreeing = Agreement()  # check 4: the sequence's earlier precise estimates
        self._seen_precision = EPS  # largest precision read off the sequence's spare rows

    def set_precision(self, precision: ArrayLike | None, key: str = 'data_precision') -> None:
        """Declare the absolute precision of the pairs (``None``: not declared).

        One value, or one per coordinate of ``[x; u]`` (``n + m``). Resets the estimator.

        Raises
        ------
        ConfigError
            Wrong length or a value that is not positive and finite (named ``key``).
        """
        if precision is None:
            self.precision = None
        else:
            p = np.atleast_1d(np.asarray(precision, dtype=float)).reshape(-1)
            size = self.n + self.m
            if p.shape[0] == 1:
                p = np.full(size, float(p[0]))
            if p.shape[0] != size:
                raise ConfigError(key, f'{p.shape[0]} values; expected one, or n + m = '
                                       f'{size} (the coordinates of x, then of u)')
            if not (np.all(np.isfinite(p)) and np.all(p > 0.0)):
                raise ConfigError(key, f'must be positive and finite, got {p.tolist()}')
            self.precision = p
        self.reset()

    def apply_precision_params(self, params: Mapping[str, Any]) -> None:
        """``estimator.data_precision`` of a validated mapping (:meth:`set_precision`)."""
        value = params.get('estimator.data_precision')
        if value is not None:
            self.set_precision(value, 'estimator.data_precision')

    def break_sequence(self) -> None:
        """Declare that the next pair does not follow the last one (a missing step).

        The cycle is dropped and the next pair starts afresh, as the first pair of a
        stream does: no constraint is ever carried across a hole in the data.
        """
        self.prev_interior = None
        self.dynamics.forget()
        self.agreeing.forget()
        self._seen_precision = EPS
        self.end_cycle()

    def end_cycle(self) -> None:
        """End the current cycle (the previous pair is kept)."""
        self.h = None
        self.steps_in_cycle = 0

    # ------------------------------------------------------------------ per pair
    def check_pair(self, x: ArrayLike, u: ArrayLike) -> tuple[Array, Array]:
        """``(x, u)`` as float arrays of the right lengths (views where possible).

        Raises
        ------
        ValueError
            Wrong length, NaN/Inf, or magnitudes whose squares overflow.
        """
        xa = np.asarray(x, dtype=float)
        ua = np.asarray(u, dtype=float)
        if xa.shape != (self.n,) or ua.shape != (self.m,):
            xa, ua = xa.reshape(-1), ua.reshape(-1)
            if xa.shape[0] != self.n or ua.shape[0] != self.m:
                msg = (f'pair has len(x)={xa.shape[0]}, len(u)={ua.shape[0]}; '
                       f'expected {self.n} and {self.m}')
                raise ValueError(msg)
        # one scalar test: NaN/Inf anywhere, or magnitudes past 1e154 whose squares overflow
        if not math.isfinite(blas.ddot(xa, xa) + blas.ddot(ua, ua)):
            msg = 'pair contains NaN, Inf or a magnitude above 1e154'
            raise ValueError(msg)
        return xa, ua

    def pair(self, x: ArrayLike, u: ArrayLike,
             rows_finite: bool = False) -> tuple[Array, Array, Array, Array]:
        """Checked ``(x, u)`` (:meth:`check_pair`) and the model's blocks (eqs. 7, 9).

        Returns ``(x, u, M_top, S)``: ``M_top = [fxᵀ Fxᵀ]``, the top block row of
        ``M_k``, and ``S = [fuᵀ Fuᵀ]``. ``rows_finite``: the caller knows finite pairs give
        finite blocks (linear models), which saves that check.

        Raises
        ------
        ValueError
            As :meth:`check_pair`, or non-finite model Jacobians; the estimator state is
            unchanged.
        """
        xa, ua = self.check_pair(x, u)
        Mt, S = self.model.stage_rows(xa, ua)  # M_k's top rows, eq. (9); S_k, eq. (7)
        if not (rows_finite or math.isfinite(blas.dnrm2(Mt.ravel()) + blas.dnrm2(S.ravel()))):
            msg = 'model Jacobians are not finite at this pair'
            raise ValueError(msg)
        self.check_dynamics(xa, ua, Mt, S)
        return xa, ua, Mt, S

    def check_dynamics(self, x: Array, u: Array, Mt: Array, S: Array) -> bool:
        """Check 2 (:class:`~sioc_core.certificate.DynamicsCheck`) for the pair.

        A pair off the dynamics starts a new sequence (:meth:`break_sequence`) and its
        record says so.

        :meth:`pair` calls it; a method that reads pairs otherwise calls it itself.
        """
        dyn = self.dynamics
        off = dyn.check(x)
        self._off_note = ''
        if off:
            self.break_sequence()
            self._off_note = (f'off the dynamics (defect {dyn.last:.3g} x the tolerance): '
                              'new sequence')
        dyn.predict(x, u, Mt, S)
        self._pair = (x, u)
        return off

    def label(self, step: int | None) -> int:
        """The record's step label (default: the pair counter); counts the pair."""
        label = self.k if step is None else int(step)
        self.k += 1
        return label

    def shift(self, S: Array, interior: bool) -> tuple[bool | None, Array]:
        """Make pair k the previous pair; return ``(u_{k-1} interior, S_{k-1})``."""
        prev = (self.prev_interior, self.S_prev)
        self.prev_interior, self.S_prev = interior, S
        return prev

    # ------------------------------------------------------------------ output
    def publish(self, q: Array, std: Array | None = None,
                covariance: Array | None = None) -> Array:
        """Make ``q`` (and its uncertainty) the latest estimate; read-only copies."""
        self.q = _frozen(q)
        self.std = None if std is None else _frozen(std)
        self.covariance = None if covariance is None else _frozen(covariance)
        return self.q

    def record(self, label: int, action: Action, *, dim: int | None = None,
               identified: bool = False, stats: Mapping[str, float] | None = None,
               error_bound: float | None = None, certified: bool = False, reason: str = '',
               steps: int | None = None) -> Estimate:
        """An :class:`Estimate` carrying the latest published estimate.

        ``stats``: the method's statistics of the step, by :attr:`stats_keys`. A pair off
        the dynamics (:meth:`check_dynamics`) says so first in ``reason``.
        """
        if self._off_note:
            reason = f'{self._off_note}; {reason}' if reason else self._off_note
        return Estimate(step=label, action=action, dim=dim, identified=identified,
                        weights=self.q,
                        steps_in_cycle=self.steps_in_cycle if steps is None else steps,
                        error_bound=error_bound, certified=certified, reason=reason,
                        std=self.std, covariance=self.covariance, stats=stats)

    def uncertified(self, why: str) -> bool:
        """Record that an identification is not certified, and why; returns ``False``."""
        self.certificate = Verdict(False, why)
        return False

    def batch(self, xs: ArrayLike, us: ArrayLike,
              steps: Sequence[int] | None = None) -> list[Estimate]:
        """Run :meth:`update` over whole arrays ``xs`` (K, n) and ``us`` (K, m)."""
        return batch(self, xs, us, steps)

    def update(self, x: ArrayLike, u: ArrayLike, step: int | None = None) -> Estimate:
        """Process the pair ``(x_k, u_k)`` and return what it produced."""
        raise NotImplementedError


class CycleEstimator(EstimatorBase):
    """An estimator whose constraints accumulate in cycles that end and restart.

    ``param_keys`` pairs the method's own constructor arguments with their problem-file
    keys, for :meth:`from_params`.

    Parameters
    ----------
    model, normalization, box
        As for :class:`EstimatorBase`.
    max_cycle_steps : int
        A cycle that has not identified after this many steps restarts.
    gap_min : float
        Singular-value ratio that marks the edge of a null space
        (:func:`sioc_core.linalg.null_dimension`).
    floor : float, optional
        Relative singular value treated as rounding noise; default ``100 · N · eps``.
    """

    param_keys: ClassVar[tuple[tuple[str, str], ...]] = ()
    #: ``Estimate.stats`` names of the decision statistic and of the residual (:meth:`stats`)
    stats_keys: ClassVar[tuple[str, ...]] = ('sigma_ratio', 'rel_residual')

    def __init__(self, model: Model, normalization: Normalization, box: Box | None = None,
                 max_cycle_steps: int = 200, gap_min: float = 1e3,
                 floor: float | None = None) -> None:
        if max_cycle_steps < 1:
            msg = f'max_cycle_steps must be 1 or greater, got {max_cycle_steps}'
            raise ValueError(msg)
        if not gap_min > 1.0:
            msg = f'gap_min must be greater than 1, got {gap_min}'
            raise ValueError(msg)
        self.max_cycle_steps = int(max_cycle_steps)
        self.gap_min = float(gap_min)
        size = model.n + model.n_f
        self.floor = float(floor) if floor is not None else 100.0 * size * EPS
        super().__init__(model, normalization, box)

    def stats(self, statistic: float | None,
              residual: float | None = None) -> dict[str, float] | None:
        """A record's ``stats``: the decision statistic and the residual, by :attr:`stats_keys`.

        ``statistic`` is what the method compares with its threshold to decide that the
        cycle identifies (the certificate's ``rank`` check compares it with ``gap_min``),
        ``residual`` how far the best ``s`` is from the cycle's constraints (its
        ``consistency`` check). Only those given; ``None`` for neither.
        """
        out = {key: value for key, value in zip(self.stats_keys, (statistic, residual),
                                                strict=True) if value is not None}
        return out or None

    def identified(self, label: int, action: Action, *, dim: int = 1,  # noqa: PLR0913
                   statistic: float | None = None,
                   residual: float | None = None, error_bound: float | None = None,
                   steps: int | None = None, monitor: Theorem1Monitor | None = None,
                   spare: int | None = None, costate: Array | None = None,
                   precision: float | None = None,
                   declared_precision: float | None = None) -> Estimate:
        """The record of a just published estimate, judged by the one certificate rule.

        ``error_bound`` is the eps-level bound; the record carries it scaled to the data's
        precision: ``precision`` when the caller gives it (after its own
        :meth:`agreement`), else :meth:`CertificateRule.precision` from the residual of the
        ``spare`` rows and the declared precision (``declared_precision``, relative;
        default the pair's), times :meth:`agreement`. ``costate``:
        ``λ_{k+1}`` of the pair, for ``∂²H/∂u²`` of a general model (check 7).
        ``statistic`` and ``residual``: as for :meth:`stats`.
        """
        rule, dyn = self.certificate_rule, self.dynamics
        q = self.q if self.q is not None else np.zeros(self.n_f)
        x, u = self._pair if self._pair is not None else (np.zeros(self.n), np.zeros(self.m))
        declared = max(rule.data_precision, EPS, dyn.relative(x, u) if declared_precision
                       is None else declared_precision)
        if precision is None:
            precision = rule.precision(residual, spare, dyn.relative(x, u))
            if error_bound is not None:
                precision *= self.agreement(q, rule.scaled_bound(error_bound, precision))
        # rows from central-difference Jacobians are no better than their own precision
        declared, precision = max(declared, dyn.floor), max(precision, dyn.floor)
        bound = None if error_bound is None else rule.scaled_bound(error_bound, precision)
        slack = 1e3 * EPS if bound is None or not math.isfinite(bound) else max(
            1e3 * EPS, 10.0 * bound)
        s = None if costate is None or self.feasibility.controls is not None else \
            np.concatenate((costate, q))  # only a general model's ∂²H/∂u² needs it
        evidence = Evidence(dyn.off, dyn.pairs, spare,
                            self.feasibility(q, x, u, s, slack), precision,
                            self.agreeing.compared, precision > declared * (1.0 + 1e-12))
        self.certificate = verdict = rule.verdict(
            statistic, residual, bound, self.gap_min, self.floor,
            0 if monitor is None else monitor.violations, self.method,
            monitor is not None and monitor.in_range, evidence)
        reason = ('identified, certified' if verdict.certified
                  else f'identified, not certified: {verdict.reason}')
        return self.record(label, action, dim=dim, identified=True,
                           stats=self.stats(statistic, residual), error_bound=bound,
                           certified=verdict.certified, reason=reason,
                           steps=steps)._replace(checks=verdict.checks)

    def agreement(self, q: Array, bound: float) -> float:
        """Check 4 for ``q`` of error bound ``bound`` (:meth:`Agreement.factor`)."""
        return self.agreeing.factor(q, bound, self.certificate_rule)

    @classmethod
    def from_params(cls: type[C], model: Model, normalization: Normalization,
                    box: Box | None, params: Mapping[str, Any]) -> C:
        """The cycle keys and the method's own (:attr:`param_keys`), as validated."""
        est = cls(model, normalization, box, **cls.cycle_params(params),
                  **{arg: params[key] for arg, key in cls.param_keys})
        est.apply_precision_params(params)
        return est

    @staticmethod
    def cycle_params(params: Mapping[str, Any]) -> dict[str, Any]:
        """``max_cycle_steps``, ``gap_min`` and ``floor`` from a validated mapping."""
        return {'max_cycle_steps': int(params['estimator.max_cycle_steps']),
                'gap_min': float(params['estimator.gap_min']),
                'floor': params['estimator.floor']}


def _frozen(a: Array) -> Array:
    out = np.array(a, dtype=float)
    out.flags.writeable = False  # records share it; a new array per identification
    return out
