"""The data checks of the certificate: dynamics (check 2) and feasibility (check 8).

:class:`DynamicsCheck` compares each pair with the model's prediction from the previous
one, ``x_{k+1} − f(x_k, u_k)``, against the data's precision; :class:`Feasibility` says
whether identified weights make a cost a regulator can have. The rule that combines them
with the other checks: :mod:`sioc_core.certificate`.
"""

from __future__ import annotations

import math
from collections import deque
from typing import TYPE_CHECKING

import numpy as np

from sioc_core.hamiltonian import pair_control_hessian
from sioc_core.linalg import EPS
from sioc_core.models import LinearModel
from sioc_core.robots import URDFModel

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from sioc_core.models import Model

    Array = NDArray[np.float64]

__all__ = ['ADAPTIVE_FACTOR', 'ADAPTIVE_WINDOW', 'DYNAMICS_REL', 'MISMATCH_SHARE',
           'DynamicsCheck', 'Feasibility', 'feasibility', 'mismatch',
           'square_features', 'state_features']

#: Default relative tolerance of the dynamics check, ``‖x_{k+1} − f(x_k, u_k)‖_∞ ≤
#: DYNAMICS_REL · s`` with ``s`` the scale of the step (:class:`DynamicsCheck`), when no
#: ``estimator.data_precision`` is declared: rounding of float64 data is ~1e-15 of ``s``;
#: the modelling mistakes measured (dt +10 %, another URDF, RK4 data for an Euler model)
#: are 1e-2 … 1e1 of it.
DYNAMICS_REL = 1e-12

#: Noisy-data methods (``robust``) without a declared precision: a pair is off when its
#: defect exceeds ``ADAPTIVE_FACTOR`` times the median of the last ``ADAPTIVE_WINDOW``
#: defects (a jump: a re-excitation or a missing step), as the noise shows no scale.
ADAPTIVE_FACTOR = 20.0
ADAPTIVE_WINDOW = 32

#: A run whose share of pairs off the dynamics exceeds this does not match its model.
MISMATCH_SHARE = 0.25

def mismatch(off: int, pairs: int) -> bool:
    """Many pairs off the dynamics: more than :data:`MISMATCH_SHARE` of at least 8."""
    return pairs >= 8 and off > MISMATCH_SHARE * pairs


class DynamicsCheck:
    """Check 2's per-pair test: ``x_{k+1} − f(x_k, u_k)`` against the data's precision.

    With a declared absolute precision ``δ = (δx, δu)`` (``estimator.data_precision``)
    a pair is *off the dynamics* when some coordinate of the defect exceeds
    ``δx + |fx| δx + |fu| δu`` (every error at its bound) plus the rounding of ``f``;
    without one, when ``‖defect‖_∞ > DYNAMICS_REL · s``, ``s = ‖fx‖_∞‖x_k‖_∞ +
    ‖fu‖_∞‖u_k‖_∞ + ‖x_{k+1}‖_∞`` (the size of the terms that cancel). For a
    :class:`~sioc_core.models.LinearModel` the norms are taken once.

    Parameters
    ----------
    model : Model
    precision : ndarray (n + m,) or None
        Absolute precision of ``[x; u]``'s coordinates; ``None``: not declared.
    adaptive : bool
        Without a declared precision, judge each defect against the median of the
        recent ones (:data:`ADAPTIVE_FACTOR`; for noisy-data methods) instead of
        :data:`DYNAMICS_REL`.

    Attributes
    ----------
    pairs, off : int
        Pairs checked (they had a previous pair) and pairs off the dynamics since
        :meth:`reset` (read only).
    worst : float
        Largest defect ratio seen (defect / tolerance; ``> 1`` is off).
    last : float
        The latest pair's ratio (0 when it had no previous pair).
    """

    def __init__(self, model: Model, precision: Array | None = None,
                 adaptive: bool = False) -> None:
        self.model, self.n = model, model.n
        self.adaptive = adaptive and precision is None
        self._recent: deque[float] = deque(maxlen=ADAPTIVE_WINDOW)
        self.linear = model if isinstance(model, LinearModel) else None
        self.precision = None if precision is None else np.asarray(precision, dtype=float)
        # central-difference Jacobians make the rows less precise than eps: the
        # certificate's precision is at least this ``floor`` (check 9)
        floor = getattr(model, 'jacobian_precision', None)
        self.floor = max(EPS, float(floor())) if callable(floor) else EPS
        self._tol: Array | None = None  # constant tolerance vector (linear, declared)
        if self.linear is not None:
            self._AB = np.hstack((self.linear.A, self.linear.B))
            self._xu = np.empty(self._AB.shape[1])
            self._norms = (float(np.abs(model.A).sum(axis=1).max()),  # type: ignore[attr-defined]
                           float(np.abs(model.B).sum(axis=1).max()))  # type: ignore[attr-defined]
            if self.precision is not None:
                dx, du = self.precision[:model.n], self.precision[model.n:]
                self._tol = (dx + np.abs(model.A) @ dx  # type: ignore[attr-defined]
                             + np.abs(model.B) @ du)  # type: ignore[attr-defined]
        self.reset()

    def reset(self) -> None:
        """Forget the previous pair and the counts."""
        self.pairs = self.off = 0
        self.worst = self.last = 0.0
        self._recent.clear()
        self.forget()

    def forget(self) -> None:
        """The next pair does not follow the last one: it is not checked."""
        self._pred: Array | None = None
        self._checked: tuple[Array, float] | None = None
        self._scale = 0.0
        self._tol_k: Array | None = None

    def check(self, x: Array) -> bool:
        """Whether ``x`` is off the previous pair's prediction (no previous pair: not)."""
        self.last = 0.0
        pred = self._pred
        if pred is None:
            self._checked = None
            return False
        diff = x - pred
        xn = _amax(x)
        self._checked = (x, xn)  # predict() reuses ‖x‖_∞
        if self._tol_k is not None:
            ratio = float((np.abs(diff) / (self._tol_k + 64.0 * EPS * (self._scale + xn))).max())
        else:
            top, den = _amax(diff), DYNAMICS_REL * (self._scale + xn)
            ratio = 0.0 if top == 0.0 else top / den if den > 0.0 else math.inf
        self.pairs += 1
        self.last = ratio
        self.worst = max(self.worst, ratio)
        limit = 1.0
        if self.adaptive:  # noisy data: a jump against the defects' own recent size
            if len(self._recent) >= 8:
                limit = max(1.0, ADAPTIVE_FACTOR * float(np.median(self._recent)))
                self.last = ratio / limit
            else:
                limit = math.inf
            self._recent.append(ratio)
        off = not ratio <= limit
        self.off += off
        return off

    def predict(self, x: Array, u: Array, Mt: Array, S: Array) -> None:
        """Predict the next state from ``(x, u)``; ``Mt``, ``S``: the pair's stage rows."""
        checked = self._checked
        xn = checked[1] if checked is not None and checked[0] is x else _amax(x)
        un = _amax(u)
        if self.linear is not None:  # one product [A B] [x; u]
            xu, n = self._xu, self.n
            xu[:n] = x
            xu[n:] = u
            self._pred = np.dot(self._AB, xu)
            self._scale = self._norms[0] * xn + self._norms[1] * un
            self._tol_k = self._tol
            return
        n = self.n
        self._pred = np.asarray(self.model.f(x, u), dtype=float)
        fxT, fuT = np.abs(Mt[:, :n]), np.abs(S[:, :n])
        self._scale = float(fxT.sum(axis=0).max()) * xn + float(fuT.sum(axis=0).max()) * un
        if self.precision is not None:
            dx, du = self.precision[:n], self.precision[n:]
            self._tol_k = dx + fxT.T @ dx + fuT.T @ du

    def relative(self, x: Array, u: Array) -> float:
        """The declared precision relative to the pair's size (eps when none declared)."""
        if self.precision is None:
            return EPS
        n = self.n
        out = EPS
        for part, prec in ((x, self.precision[:n]), (u, self.precision[n:])):
            size = float(np.abs(part).max()) if part.size else 0.0
            out = max(out, float(prec.max()) / size if size > 0.0 else math.inf)
        return out

    def summary(self) -> str:
        """One line on the run's pairs off the dynamics ('' when none)."""
        if not self.off:
            return ''
        what = ('the model does not match the data (check system.dt, the URDF, the '
                'integrator) or the data are less precise than declared'
                if mismatch(self.off, self.pairs) else 'each started a new sequence')
        return (f'{self.off} of {self.pairs} pairs off the dynamics x_(k+1) = f(x_k, u_k) '
                f'(largest defect {self.worst:.3g} x the tolerance): {what}')


def _amax(v: Array) -> float:
    """``‖v‖_∞`` (0 for an empty vector); plain Python below 16 entries (cheaper)."""
    if v.shape[0] < 16:
        return max(map(abs, v.tolist()), default=0.0)
    return float(np.abs(v).max())


def square_features(model: Model) -> list[int]:
    """Indices of the features that are squares (label ``…^2``): their weights are ≥ 0."""
    return [i for i, label in enumerate(model.labels) if label.endswith('^2')]


def state_features(model: Model) -> list[int]:
    """Indices of the features of the state (linear and URDF models; else none)."""
    if isinstance(model, LinearModel):
        return [i for i, label in enumerate(model.labels) if label.startswith('x')]
    if isinstance(model, URDFModel):
        return [i for i in range(model.n_f) if not 2 * model.nv <= i < 3 * model.nv]
    return []


def feasibility(model: Model, q: Array, x: Array, u: Array, s: Array | None = None,
                slack: float = 0.0) -> str | None:
    """Why ``q`` makes the cost indefinite (check 7), or ``None`` when it does not.

    A square feature's weight below ``-slack · ‖q‖`` (rounding of a zero weight is
    allowed that much), every state feature's weight zero (a cost blind to the state:
    what constant, saturated controls fit), or ``∂²H/∂u²`` not positive definite at the
    pair.
    """
    size = float(np.linalg.norm(q))
    for i in square_features(model):
        if q[i] < -slack * size:
            return f'negative weight {q[i]:.3g} of the square feature {model.labels[i]}'
    state = state_features(model)
    if state and all(q[i] <= slack * size for i in state):
        return 'every state feature has zero weight (the cost ignores the state)'
    try:
        hess = pair_control_hessian(model, q, s, x, u)
        low = float(np.linalg.eigvalsh(hess)[0])
    except (ValueError, np.linalg.LinAlgError):
        return 'd2H/du2 could not be evaluated'
    if not low > 0.0:
        return f'd2H/du2 not positive definite (smallest eigenvalue {low:.3g})'
    return None




class Feasibility:
    """:func:`feasibility` with the model's feature indices found once (check 8).

    For diagonal linear features and URDF models ``∂²H/∂u²`` is the diagonal of the
    control weights: positive definite iff each is positive (no eigenvalues needed).
    """

    def __init__(self, model: Model) -> None:
        self.model = model
        self.squares = np.array(square_features(model), dtype=int)
        self.state = np.array(state_features(model), dtype=int)
        self.controls: NDArray[np.intp] | None = None  # indices of a diagonal ∂²H/∂u²
        if isinstance(model, LinearModel) and model.kind == 'diagonal':
            self.controls = np.arange(model.n, model.n_f)
        elif isinstance(model, URDFModel):
            self.controls = np.arange(2 * model.nv, 3 * model.nv)
        self._squares = self.squares.tolist()
        self._state = self.state.tolist()
        self._controls = [] if self.controls is None else self.controls.tolist()

    def __call__(self, q: Array, x: Array, u: Array, s: Array | None = None,
                 slack: float = 0.0) -> str | None:
        """Why ``q`` makes the cost indefinite, or ``None`` (:func:`feasibility`)."""
        if self.controls is None:
            return feasibility(self.model, q, x, u, s, slack)
        ql = q.tolist()  # a few dozen weights: plain Python is cheaper than numpy here
        low = slack * math.sqrt(math.fsum(v * v for v in ql))
        for i in self._squares:
            if ql[i] < -low:
                return (f'negative weight {ql[i]:.3g} of the square feature '
                        f'{self.model.labels[i]}')
        if self._state and max(ql[i] for i in self._state) <= low:
            return 'every state feature has zero weight (the cost ignores the state)'
        smallest = min(ql[i] for i in self._controls)
        if not smallest > 0.0:
            return f'd2H/du2 not positive definite (smallest eigenvalue {smallest:.3g})'
        return None
