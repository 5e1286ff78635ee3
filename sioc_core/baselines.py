"""Peer IOC methods behind the SIOC interface: ``molloy2020``, ``jin2021``, ``batch``.

Each is a :class:`sioc_core.base.CycleEstimator` (``update``, ``reset``,
``break_sequence``, ``batch``, ``from_params``), so the CLI, the nodes and the comparison
suite run them as they run SIOC. All use the paper's
per-pair blocks (Cao, Luo, Quan 2023, eqs. 7-9), in the unknowns ``s_k = [λ_{k+1}; q]``::

    S_k = [fu(k)ᵀ  Fu(k)ᵀ]                  (m, N)  stationarity at k (needs u_k interior)
    M_k = [[fx(k)ᵀ, Fx(k)ᵀ], [0, I]]        (N, N)  M_k s_k = s_{k-1} (costate, always)

Constraints (the eq. 18 analogue of each method): stationarity rows enter only at
inactive times. ``molloy2020`` propagates its costate map through active times, as its
paper does (valid for trajectories that are optimal *with* the constraint).
``jin2021`` and ``batch`` end their segment / window at an active time and start afresh
at the next inactive one, as SIOC's eq. (18) does: on data from a clipped controller
(the paper's simulation 2) the costate equation does not hold at clipped steps, so no
constraint may be carried across them.

- :class:`Molloy2020`: Molloy, Ford, Perez, "Online inverse optimal control for
  control-constrained discrete-time systems on finite and infinite horizons",
  Automatica 120 (2020) 109109. Costate map propagated forward (needs ``∂f/∂x``
  invertible), Gram matrix of the stationarity rows, identified when the reduced Gram
  matrix is positive definite.
- :class:`Jin2021`: Jin, Kulić, Mou, Hirche, "Inverse optimal control from incomplete
  trajectory observations", IJRR 40 (2021). Recovery matrix
  ``H(t, l+1) = [H(t, l); S_{t+l-1}] M_{t+l}``, stop on ``κ = σ_{N-1}/σ_N ≥ γ``.
- :class:`BatchPMP`: Molloy, Ford, Perez, "Finite-horizon inverse optimal control for
  discrete-time nonlinear systems", Automatica 87 (2018) 442-446, over a sliding window:
  stack the stationarity rows of the last ``W`` pairs, minimise ``‖R s‖`` under the
  normalisation.

The cycles of ``molloy2020`` and ``jin2021`` restart after each identification, as the
SIOC paper's comparison does (its Fig. 2 plots the steps per cycle of Molloy's method);
the restart keeps the information SIOC keeps (its ``H_k``: the stationarity rows of the
last two pairs), so steps per cycle are compared on equal terms.

Record fields: ``dim`` is the method's own null-space dimension (documented per class);
``gap`` is the method's own decision statistic. ``certified`` follows the one documented
rule (:mod:`sioc_core.certificate`): the peers supply no error bound, so it is false,
with that reason in ``certificate``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from scipy.linalg import lu_factor, lu_solve

from sioc_core.base import CycleEstimator, propagate
from sioc_core.errors import NotApplicableError
from sioc_core.linalg import EPS, inverse_column_norms, null_dimension, singular_values, svd
from sioc_core.models import LinearModel

if TYPE_CHECKING:

    from numpy.typing import ArrayLike, NDArray

    from sioc_core.constraints import Box, Normalization
    from sioc_core.models import Model
    from sioc_core.records import Action, Estimate

    Array = NDArray[np.float64]

__all__ = ['BatchPMP', 'Jin2021', 'Molloy2020', 'solve_rows']

# --------------------------------------------------------------------------- helpers
def _residual(R: Array, v: Array) -> float:
    """``‖R v‖ / (‖R‖_F ‖v‖)``."""
    return float(np.linalg.norm(R @ v)) / max(float(np.linalg.norm(R) * np.linalg.norm(v)), EPS)


def solve_rows(R: Array, n: int, normalization: Normalization, features: Array,
               floor: float) -> tuple[Array | None, Array | None, float]:
    r"""Minimise ``‖R s‖`` under the normalisation (eq. 17), columns equilibrated.

    Known element ``q[i] = value``: the constrained least-squares problem

    .. math:: \min_s \|R s\| \quad \text{s.t.} \quad s_{n+i} = \text{value}

    (Molloy et al. 2018; Jin et al.'s ``SolveH``). Known norm: the right singular vector
    of the smallest singular value, scaled and signed by :class:`Normalization`.

    Parameters
    ----------
    R : ndarray (r, N)
        Stacked constraints on ``s = [λ; q]``.
    n : int
        State dimension (``s[:n]`` is the costate).
    normalization : Normalization
    features : ndarray (n_f,)
        ``F(x_k, u_k)`` of the current pair (sign of the known-norm solution).
    floor : float
        Smallest relative singular value of the equilibrated (reduced) matrix that
        counts as full rank.

    Returns
    -------
    q : ndarray (n_f,) or None
        ``None`` when the solution is not unique (rank test failed) or not normalisable.
    s : ndarray (N,) or None
        The full minimiser (``q = s[n:]``).
    ratio : float
        ``σ_min/σ_max`` of the matrix whose rank decides uniqueness.
    """
    N = R.shape[1]
    if normalization.index is not None:
        c = n + normalization.index
        others = np.r_[0:c, c + 1:N]
        A = R[:, others]
        if A.shape[0] < N - 1:
            return None, None, 0.0
        d = inverse_column_norms(A)
        b = -normalization.value * R[:, c]
        # min ‖A z + R_c·value‖, z = D y: equilibrated least squares
        y, _res, _rank, sv = np.linalg.lstsq(A * d, b, rcond=None)
        ratio = float(sv[-1] / sv[0]) if sv[0] > 0.0 else 0.0
        if not ratio >= floor:
            return None, None, ratio
        s = np.empty(N)
        s[others] = y * d
        s[c] = normalization.value
    else:
        d = inverse_column_norms(R)
        _u, sv, vt = svd(R * d)
        sv = np.concatenate((sv, np.zeros(N - sv.shape[0])))
        ratio = float(sv[-2] / sv[0]) if sv[0] > 0.0 else 0.0
        if not ratio >= floor:  # null space of dimension > 1
            return None, None, ratio
        s = vt[-1] * d  # s = D y, y the right singular vector of σ_N
    if not np.all(np.isfinite(s)):
        return None, None, ratio
    q = normalization.apply(s[n:], features)
    if q is None:
        return None, None, ratio
    alpha = float(q @ s[n:]) / float(s[n:] @ s[n:])  # the scale and sign q was given
    return q, s * alpha, ratio


# --------------------------------------------------------------------------- Molloy 2020
class Molloy2020(CycleEstimator):
    r"""Online IOC of Molloy, Ford, Perez (Automatica 120, 2020).

    The costate is propagated *forward* from the cycle start ``h``: with
    ``z = s_h = [λ_{h+1}; q]`` and ``λ_{k+1} = L_k z``,

    .. math:: L_k = fx(k)^{-T} (L_{k-1} - [0\;\; Fx(k)^T]), \qquad L_h = [I\;\; 0]

    (the costate equation solved for ``λ_{k+1}``, which needs ``∂f/∂x`` invertible). At
    every inactive time the stationarity rows ``S_k [L_k; 0 I]`` enter the Gram matrix
    ``G = Σ rowsᵀ rows`` (N, N). Identified when the reduced matrix (``G`` without the
    row and column of the known weight, Jacobi-scaled to unit diagonal so the test does
    not depend on units) is positive definite, ``λ_min > pd_tol · λ_max``; then
    ``z_r = -G_rr⁻¹ G_rc · value``. With a known norm:
    when the second-smallest eigenvalue of ``G`` passes the same test, ``z`` is the
    eigenvector of the smallest.

    Parameters
    ----------
    model, normalization, box, max_cycle_steps, gap_min, floor
        As for :class:`sioc_core.sioc.SIOC`.
    pd_tol : float, optional
        Relative eigenvalue threshold of the positive-definiteness test; default
        ``sqrt(eps) ≈ 1.5e-8``. The Gram matrix squares the conditioning of the rows: the
        error of ``z`` grows like ``eps / (λ_min/λ_max)``, so a smaller threshold
        identifies sooner but less accurately (``docs/comparison.md``).
    inv_tol : float
        ``∂f/∂x`` counts as singular when ``σ_min/σ_max < inv_tol``.

    Raises
    ------
    NotApplicableError
        ``∂f/∂x`` is not invertible: at construction for a :class:`LinearModel`
        (e.g. paper simulation 2, rank-2 ``A``), else at the first pair where it is not.

    Notes
    -----
    ``dim`` is ``1 +`` the number of eigenvalues of the reduced Gram matrix below the
    threshold (the nullity of ``G`` for a generic known element); ``gap`` is the margin
    of the test, ``λ_min / (pd_tol · λ_max)`` (≥ 1: identified).

    The forward map multiplies by ``fx⁻ᵀ`` at every pair: for a stable ``A`` it grows like
    ``|λ_min(A)|^{-k}`` and the new rows align with the fastest-decaying mode, so on
    stable systems the Gram matrix loses rank numerically after a few pairs (``dim`` rises
    again). Active controls: the costate map is propagated through them (the method
    assumes the trajectory is optimal *with* the constraint).
    """

    method = 'molloy2020'
    param_keys = (('pd_tol', 'estimator.pd_tol'), ('inv_tol', 'estimator.inv_tol'))

    def __init__(self, model: Model, normalization: Normalization, box: Box | None = None,
                 max_cycle_steps: int = 200, gap_min: float = 1e3, floor: float | None = None,
                 pd_tol: float | None = None, inv_tol: float = 1e-10) -> None:
        if not 0.0 < inv_tol < 1.0:
            msg = f'inv_tol must be in (0, 1), got {inv_tol}'
            raise ValueError(msg)
        self.inv_tol = float(inv_tol)
        self._fxT: Array | None = None
        self._lu: tuple[Array, Array] | None = None
        if isinstance(model, LinearModel):
            self._factor(model.A.T, 'construction (A of the linear system)')
        super().__init__(model, normalization, box, max_cycle_steps, gap_min, floor)
        self.pd_tol = float(pd_tol) if pd_tol is not None else math.sqrt(EPS)
        if not 0.0 < self.pd_tol < 1.0:
            msg = f'pd_tol must be in (0, 1), got {pd_tol}'
            raise ValueError(msg)

    def reset(self) -> None:
        """Forget everything: cycle, previous pair and the latest estimate."""
        super().reset()
        self.L = np.zeros((self.n, self.N))  # λ_{k+1} = L z (n, N)
        self.G = np.zeros((self.N, self.N))  # Gram matrix of the stationarity rows (N, N)

    def _factor(self, fxT: Array, where: str) -> tuple[Array, Array]:
        """LU of ``fx(k)ᵀ`` (cached while ``∂f/∂x`` does not change); refuse if singular."""
        if self._lu is not None and self._fxT is not None and np.array_equal(fxT, self._fxT):
            return self._lu
        s = np.linalg.svd(fxT, compute_uv=False)
        ratio = float(s[-1] / s[0]) if s[0] > 0.0 else 0.0
        if not ratio >= self.inv_tol:
            rank = int(np.count_nonzero(s > max(fxT.shape) * EPS * s[0]))
            msg = (f'molloy2020 needs ∂f/∂x invertible (it propagates the costate forward, '
                   f'λ_(k+1) = (∂f/∂x)^-T (λ_k - ∂F/∂x^T q)); at {where} ∂f/∂x has rank '
                   f'{rank} of {fxT.shape[0]} (σ_min/σ_max = {ratio:.1e} < inv_tol = '
                   f'{self.inv_tol:g}); use method rows, paper, jin2021 or batch')
            raise NotApplicableError(msg)
        self._fxT = fxT.copy()
        self._lu = lu_factor(self._fxT)
        return self._lu

    def _restart(self, M_top: Array, S: Array, S_prev: Array, prev: bool | None,
                 interior: bool, label: int) -> None:
        """New cycle at this pair: ``z = s_k``, keeping this and the previous stationarity."""
        self.L = np.zeros((self.n, self.N))
        self.L[:, :self.n] = np.eye(self.n)
        self.G = np.zeros((self.N, self.N))
        self.h, self.steps_in_cycle = label, 0
        if interior:
            self.G += S.T @ S
        if prev:  # stationarity at k-1 on s_k: S_{k-1} M_k, eq. (8) first block row
            rows = propagate(S_prev, M_top, self.n)
            self.G += rows.T @ rows
            self.h, self.steps_in_cycle = label - 1, 1

    def update(self, x: ArrayLike, u: ArrayLike, step: int | None = None) -> Estimate:
        """Process the pair ``(x_k, u_k)``; see the class docstring.

        Raises
        ------
        NotApplicableError
            ``∂f/∂x`` is singular at this pair (state unchanged).
        ValueError
            Wrong length or non-finite values (state unchanged).
        """
        xa, ua, M_top, S = self.pair(x, u)
        n = self.n
        prev = self.prev_interior
        start = prev is None or self.h is None
        if not start:
            lu = self._factor(M_top[:, :n], f'step {self.k if step is None else step}')
        label = self.label(step)
        interior = self.box.interior(ua)
        S_prev = self.S_prev
        self.S_prev, self.prev_interior = S, interior
        if start:
            self._restart(M_top, S, S_prev, None, interior, label)
        else:
            X = self.L.copy()
            X[:, n:] -= M_top[:, n:]
            # the forward map grows like ‖fx⁻ᵀ‖^k: overflow is caught below (restart)
            with np.errstate(over='ignore', invalid='ignore'):
                self.L = lu_solve(lu, X, check_finite=False)  # L_k = fx⁻ᵀ(L_{k-1} - [0 Fxᵀ])
                self.steps_in_cycle += 1
                if interior:
                    rows = S[:, :n] @ self.L  # S_k [L_k; 0 I]: stationarity on z
                    rows[:, n:] += S[:, n:]
                    self.G += rows.T @ rows
        action: Action = 'intersect' if interior else 'skip'
        if not np.any(self.G):
            return self.record(label, action, reason='u_k on a constraint' if not interior
                               else 'no constraint')
        if not np.all(np.isfinite(self.G)):
            self._restart(M_top, S, S_prev, prev, interior, label)
            return self.record(label, action, reason='Gram matrix overflowed: restarted')
        q, z, dim, margin = self._solve(xa, ua)
        if q is not None and z is not None and interior:
            self.publish(q)
            residual = float(math.sqrt(max(float(z @ self.G @ z), 0.0))
                             / max(math.sqrt(float(np.trace(self.G)))
                                   * float(np.linalg.norm(z)),
                                   EPS))
            steps = self.steps_in_cycle
            costate = self.L @ z  # λ_{k+1} = L_k z
            self._restart(M_top, S, S_prev, prev, interior, label)
            return self.identified(label, action, gap=margin, residual=residual, steps=steps,
                                   spare=self.m * (steps + 1) - (self.N - 1),
                                   costate=costate)
        if self.steps_in_cycle >= self.max_cycle_steps:
            est = self.record(label, action, dim=dim, gap=margin,
                              reason='max_cycle_steps: restarted')
            self._restart(M_top, S, S_prev, prev, interior, label)
            return est
        return self.record(label, action, dim=dim, gap=margin,
                           reason='reduced Gram matrix not positive definite')

    def _solve(self, x: Array, u: Array) -> tuple[Array | None, Array | None, int, float]:
        """PD test of the reduced Gram matrix and its minimiser ``z``."""
        N = self.N
        diag = np.diag(self.G)
        dg = 1.0 / np.sqrt(np.where(diag > 0.0, diag, 1.0))
        G = self.G * dg[:, None] * dg[None, :]  # Jacobi scaling G̃ = D G D (unit diagonal)
        if self.normalization.index is not None:
            c = self.n + self.normalization.index
            others = np.r_[0:c, c + 1:N]
            w, V = np.linalg.eigh(G[np.ix_(others, others)])  # reduced Gram matrix G̃_rr
            top = self.pd_tol * w[-1]
            dim = 1 + int(np.count_nonzero(w <= top))
            margin = float(w[0] / top) if top > 0.0 else 0.0
            if not w[0] > top:
                return None, None, dim, margin
            b = G[others, c] * (self.normalization.value / dg[c])
            z = np.empty(N)
            # z_r = -G_rr⁻¹ G_rc · value = -D_r G̃_rr⁻¹ G̃_rc · value / d_c
            z[others] = -dg[others] * (V @ ((V.T @ b) / w))
            z[c] = self.normalization.value
        else:
            w, V = np.linalg.eigh(G)
            top = self.pd_tol * w[-1]
            dim = max(1, int(np.count_nonzero(w <= top)))
            margin = float(w[1] / top) if top > 0.0 else 0.0
            if not w[1] > top:
                return None, None, dim, margin
            z = dg * V[:, 0]
        if not np.all(np.isfinite(z)):
            return None, None, dim, margin
        q = self.normalization.apply(z[self.n:], self.model.F(x, u))
        return q, z, dim, margin


# --------------------------------------------------------------------------- Jin 2021
class Jin2021(CycleEstimator):
    r"""Recovery-matrix IOC of Jin, Kulić, Mou, Hirche (IJRR 2021).

    The recovery matrix of the segment starting at ``t`` grows by one block per pair,
    as in the authors' public code (``H1 ← [H1 + H2 ∂φ/∂xᵀ; ...]``,
    ``H2 ← [H2 ∂f/∂xᵀ; ...]``), here in the unknowns ``s_k``:

    .. math:: H(t, l+1) = [H(t, l);\; S_{t+l-1}]\, M_{t+l}

    (the stationarity of pair ``k-1`` enters when pair ``k`` arrives, through the
    costate equation at ``k``). Identified when ``H`` has at least ``N`` rows,
    ``κ = σ_{N-1}/σ_N ≥ γ`` (``γ = 45`` in the authors' code) and ``σ_{N-1} ≥ floor·σ_1``
    (their noise-free rank condition ``rank H = N-1``: without it, on exact data, the
    ratio of two rounding-level values passes ``γ`` by chance), singular values taken of
    the column-equilibrated ``H`` (unit-invariant, as for every method here); the weights
    minimise
    ``‖H s‖`` under the normalisation (their ``SolveH``, with our normalisation in place
    of their sum-to-one constraint). ``H`` is kept whole (``m·l × N``), as in the method.

    Parameters
    ----------
    model, normalization, box, max_cycle_steps, gap_min, floor
        As for :class:`sioc_core.sioc.SIOC`; ``gap_min`` and ``floor`` only set the
        reported ``dim``.
    gamma : float
        Threshold ``γ`` of ``κ``.

    Notes
    -----
    ``dim`` is the null dimension of ``H`` by :func:`sioc_core.linalg.null_dimension`;
    ``gap`` is ``κ``.
    """

    method = 'jin2021'
    param_keys = (('gamma', 'estimator.gamma'),)

    def __init__(self, model: Model, normalization: Normalization, box: Box | None = None,
                 max_cycle_steps: int = 200, gap_min: float = 1e3, floor: float | None = None,
                 gamma: float = 45.0) -> None:
        if not gamma > 1.0:
            msg = f'gamma must be greater than 1, got {gamma}'
            raise ValueError(msg)
        self.gamma = float(gamma)
        super().__init__(model, normalization, box, max_cycle_steps, gap_min, floor)

    def reset(self) -> None:
        """Forget everything: cycle, previous pair and the latest estimate."""
        super().reset()
        self.H = np.zeros((0, self.N))  # recovery matrix on s_k (m·l, N)

    def _restart(self, M_top: Array, S_prev: Array, prev: bool | None, label: int) -> None:
        """New segment at pair k-1: ``H = S_{k-1} M_k`` (or empty)."""
        if prev:
            self.H = propagate(S_prev, M_top, self.n)
            self.h, self.steps_in_cycle = label - 1, 1
        else:
            self.H = np.zeros((0, self.N))
            self.h, self.steps_in_cycle = label, 0

    def update(self, x: ArrayLike, u: ArrayLike, step: int | None = None) -> Estimate:
        """Process the pair ``(x_k, u_k)``; see the class docstring."""
        xa, ua, M_top, S = self.pair(x, u)
        label = self.label(step)
        interior = self.box.interior(ua)
        prev = self.prev_interior
        S_prev = self.S_prev
        self.S_prev, self.prev_interior = S, interior
        if not interior:  # the segment ends: no costate equation across a clipped step
            self.H = np.zeros((0, self.N))
            self.h, self.steps_in_cycle = None, 0
            return self.record(label, 'skip', reason='u_k on a constraint')
        if not prev or self.h is None:
            self.H = np.zeros((0, self.N))
            self.h, self.steps_in_cycle = label, 0
            return self.record(label, 'reinit', reason='first pair of a segment')
        # H(t, l+1) = [H(t, l); S_{k-1}] M_k
        self.H = propagate(np.vstack((self.H, S_prev)), M_top, self.n)
        self.steps_in_cycle += 1
        s = singular_values(self.H * inverse_column_norms(self.H), self.N)
        if not np.all(np.isfinite(s)):
            self._restart(M_top, S_prev, prev, label)
            return self.record(label, 'intersect', reason='recovery matrix overflowed')
        dim, _gap = null_dimension(s, self.gap_min, self.floor)
        kappa = 0.0
        if self.H.shape[0] >= self.N:  # rank N-1 needs at least N rows (their r < c → 0)
            kappa = float(s[-2] / s[-1]) if s[-1] > 0.0 else math.inf
        # noise-free rank condition rank H = N-1: σ_{N-1} is signal, not rounding
        if kappa >= self.gamma and s[-2] >= self.floor * s[0]:
            q, v, _ratio = solve_rows(self.H, self.n, self.normalization,
                                      self.model.F(xa, ua), 0.0)
            steps = self.steps_in_cycle
            H = self.H
            self._restart(M_top, S_prev, prev, label)
            if q is not None and v is not None:
                self.publish(q)
                return self.identified(label, 'intersect', gap=kappa, residual=_residual(H, v),
                                       spare=H.shape[0] - (self.N - 1), costate=v[:self.n],
                                       steps=steps)
            return self.record(label, 'intersect', dim=dim, gap=kappa, steps=steps,
                               reason='κ ≥ γ but q cannot be normalised: restarted')
        if self.steps_in_cycle >= self.max_cycle_steps:
            est = self.record(label, 'intersect', dim=dim, gap=kappa,
                              reason='max_cycle_steps: restarted')
            self._restart(M_top, S_prev, prev, label)
            return est
        return self.record(label, 'intersect', dim=dim, gap=kappa,
                           reason=f'κ = {kappa:.3g} < γ' if kappa < self.gamma else
                           'σ_(N-1) at rounding level: rank H < N-1')


# --------------------------------------------------------------------------- batch PMP
class BatchPMP(CycleEstimator):
    r"""Batch PMP IOC (Molloy, Ford, Perez, Automatica 87, 2018) over a sliding window.

    The stationarity rows of the last ``window`` pairs, each rewritten on the newest
    unknowns ``s_k`` through the costate equations (``R ← R M_k``, then ``S_k``
    appended; a pair whose control is on a bound empties the window), are stacked and

    .. math:: \hat s = \arg\min_s \|R s\| \ \text{under the normalisation}

    is solved afresh at every pair (:func:`solve_rows`). Identified whenever the
    minimiser is unique: the reduced equilibrated matrix has full column rank
    (``σ_min/σ_max ≥ floor``). Memory and work grow with the window (``m·W × N``).

    Parameters
    ----------
    model, normalization, box, max_cycle_steps, gap_min, floor
        As for :class:`sioc_core.sioc.SIOC` (``max_cycle_steps`` unused: the window
        bounds the data).
    window : int
        Number of most recent pairs ``W``.

    Notes
    -----
    ``dim`` is the null dimension of the equilibrated ``R`` by
    :func:`sioc_core.linalg.null_dimension`; ``gap`` is its ``σ_{N-1}/σ_N``;
    ``steps_in_cycle`` is the number of pairs in the window.
    """

    method = 'batch'
    param_keys = (('window', 'estimator.window'),)

    def __init__(self, model: Model, normalization: Normalization, box: Box | None = None,
                 max_cycle_steps: int = 200, gap_min: float = 1e3, floor: float | None = None,
                 window: int = 20) -> None:
        if window < 1:
            msg = f'window must be 1 or greater, got {window}'
            raise ValueError(msg)
        self.window = int(window)
        super().__init__(model, normalization, box, max_cycle_steps, gap_min, floor)

    def reset(self) -> None:
        """Forget everything: window, previous pair and the latest estimate."""
        super().reset()
        self.R = np.zeros((0, self.N))  # stacked stationarity rows on s_k (r, N)
        self._origin = np.zeros(0, dtype=int)  # sequence index of each row's pair
        self._seq = -1  # index of the current pair in its sequence

    def break_sequence(self) -> None:
        """The next pair does not follow the last one: the window is emptied."""
        super().break_sequence()
        self._seq = -1

    def update(self, x: ArrayLike, u: ArrayLike, step: int | None = None) -> Estimate:
        """Process the pair ``(x_k, u_k)``; see the class docstring."""
        xa, ua, M_top, S = self.pair(x, u)
        label = self.label(step)
        interior = self.box.interior(ua)
        self.prev_interior = interior
        if not interior:  # the window ends: no costate equation across a clipped step
            self.break_sequence()
            self.R = np.zeros((0, self.N))
            self._origin = np.zeros(0, dtype=int)
            return self.record(label, 'skip', reason='u_k on a constraint')
        if self._seq < 0:
            self.R = np.zeros((0, self.N))
            self._origin = np.zeros(0, dtype=int)
            self.h = label
        else:
            self.R = propagate(self.R, M_top, self.n)  # rows on s_{k-1} → rows on s_k
        self._seq += 1
        self.R = np.vstack((self.R, S))  # stationarity at k, eq. (7)
        self._origin = np.concatenate((self._origin, np.full(S.shape[0], self._seq)))
        keep = self._origin > self._seq - self.window
        if not np.all(keep):
            self.R, self._origin = self.R[keep], self._origin[keep]
        self.steps_in_cycle = min(self._seq + 1, self.window)
        if not np.all(np.isfinite(self.R)):
            self.break_sequence()
            return self.record(label, 'intersect', reason='rows overflowed: window emptied')
        sv = singular_values(self.R * inverse_column_norms(self.R), self.N)
        dim, gap = null_dimension(sv, self.gap_min, self.floor)
        q, v, _ratio = solve_rows(self.R, self.n, self.normalization, self.model.F(xa, ua),
                                  self.floor)
        if q is None or v is None:
            return self.record(label, 'intersect', dim=dim, gap=gap,
                               reason='minimiser not unique')
        self.publish(q)
        return self.identified(label, 'intersect', dim=dim, gap=gap,
                               residual=_residual(self.R, v),
                               spare=self.R.shape[0] - (self.N - 1), costate=v[:self.n])
