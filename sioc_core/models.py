"""System models: dynamics ``f``, features ``F`` and their Jacobians at a pair.

The estimator needs, at every observed pair ``(x_k, u_k)``, the Jacobians of the
paper's eqs. (6)-(9)::

    fx = ∂f/∂x  (n, n)     fu = ∂f/∂u  (n, m)
    Fx = ∂F/∂x  (n_f, n)   Fu = ∂F/∂u  (n_f, m)

A :class:`Model` provides them. Subclasses implement ``f`` and ``F``; any Jacobian
they do not override is taken by central finite differences.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any, Literal, cast

import numpy as np

from sioc_core.differences import jacobian
from sioc_core.errors import ModelError
from sioc_core.linalg import EPS

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping

    from numpy.typing import ArrayLike, NDArray

    Array = NDArray[np.float64]

__all__ = [
    'FeatureKind',
    'FunctionModel',
    'LinearModel',
    'Model',
    'feature_labels',
    'load_model',
    'quadratic_weights',
]

FeatureKind = Literal['diagonal', 'full']

#: The Jacobians a model may leave to central differences.
JACOBIANS = ('fx', 'fu', 'Fx', 'Fu')


class Model:
    """Interface of a system model with features.

    Attributes
    ----------
    n : int
        State dimension.
    m : int
        Control dimension.
    n_f : int
        Number of features (length of ``q``).
    labels : list of str
        One name per feature, used to label published weights.
    """

    n: int
    m: int
    n_f: int
    labels: list[str]
    #: relative step of the central differences (tuned on ``examples.pendulum``)
    fd_step: float = 1e-4

    def f(self, x: Array, u: Array) -> Array:
        """Dynamics ``x_{k+1} = f(x_k, u_k)``, shape ``(n,)``."""
        raise NotImplementedError

    def F(self, x: Array, u: Array) -> Array:
        """Feature vector ``F(x_k, u_k)``, shape ``(n_f,)``."""
        raise NotImplementedError

    def fx(self, x: Array, u: Array) -> Array:
        """``∂f/∂x`` at the pair, shape ``(n, n)`` (central differences by default)."""
        return jacobian(lambda z: self.f(z, u), x, self.fd_step)

    def fu(self, x: Array, u: Array) -> Array:
        """``∂f/∂u`` at the pair, shape ``(n, m)``."""
        return jacobian(lambda z: self.f(x, z), u, self.fd_step)

    def Fx(self, x: Array, u: Array) -> Array:
        """``∂F/∂x`` at the pair, shape ``(n_f, n)``."""
        return jacobian(lambda z: self.F(z, u), x, self.fd_step)

    def Fu(self, x: Array, u: Array) -> Array:
        """``∂F/∂u`` at the pair, shape ``(n_f, m)``."""
        return jacobian(lambda z: self.F(x, z), u, self.fd_step)

    def differenced(self) -> bool:
        """Whether some Jacobian is central differences (not given by the class)."""
        cls = type(self)
        if cls.jacobians is not Model.jacobians or cls.stage_rows is not Model.stage_rows:
            return False
        return any(getattr(cls, name) is getattr(Model, name) for name in JACOBIANS)

    def jacobian_precision(self) -> float:
        """Relative precision of the per-pair rows (eqs. 7, 9) the Jacobians give.

        Analytic Jacobians: eps. Central differences of relative step ``h = fd_step``:
        their truncation ``h²`` (smooth models) plus their rounding ``eps / h``, which
        the certificate's error bound must carry (measured on ``examples.pendulum``
        without its Jacobians: errors up to 315 × an eps-level bound).
        """
        if not self.differenced():
            return EPS
        return self.fd_step ** 2 + EPS / self.fd_step

    def jacobians(self, x: Array, u: Array) -> tuple[Array, Array, Array, Array]:
        """Return ``(fx, fu, Fx, Fu)`` at one pair; subclasses may share work here."""
        return self.fx(x, u), self.fu(x, u), self.Fx(x, u), self.Fu(x, u)

    def stage_rows(self, x: Array, u: Array) -> tuple[Array, Array]:
        """The estimator's per-pair blocks, eqs. (7) and (9).

        Returns
        -------
        Mt : ndarray, shape (n, n + n_f)
            ``[fxᵀ  Fxᵀ]``, the top block row of ``M_k``.
        S : ndarray, shape (m, n + n_f)
            ``[fuᵀ  Fuᵀ]``, the stationarity rows of step k.
        """
        fx, fu, Fx, Fu = self.jacobians(x, u)
        return (np.hstack((np.asarray(fx, dtype=float).T, np.asarray(Fx, dtype=float).T)),
                np.hstack((np.asarray(fu, dtype=float).T, np.asarray(Fu, dtype=float).T)))


def _monomial_pairs(d: int, kind: FeatureKind) -> list[tuple[int, int]]:
    """Index pairs ``(i, j)`` of the quadratic monomials ``v_i v_j`` used as features."""
    if kind == 'diagonal':
        return [(i, i) for i in range(d)]
    return [(i, j) for i in range(d) for j in range(i, d)]  # upper triangle, row-major


def feature_labels(n: int, m: int, kind: FeatureKind) -> list[str]:
    """Names of the quadratic features, e.g. ``['x1^2', 'x1*x2', ..., 'u2^2']``."""

    def name(v: str, i: int, j: int) -> str:
        return f'{v}{i + 1}^2' if i == j else f'{v}{i + 1}*{v}{j + 1}'

    return ([name('x', i, j) for i, j in _monomial_pairs(n, kind)]
            + [name('u', i, j) for i, j in _monomial_pairs(m, kind)])


def quadratic_weights(q: ArrayLike, n: int, m: int, kind: FeatureKind) -> tuple[Array, Array]:
    """Symmetric ``Q`` (n, n) and ``R`` (m, m) with ``qᵀF(x, u) = ½(xᵀQx + uᵀRu)``.

    Parameters
    ----------
    q : array_like, shape (n_f,)
        Weights in the feature order of :func:`feature_labels`.
    n, m : int
        State and control dimensions.
    kind : {'diagonal', 'full'}
        Feature set.

    Returns
    -------
    Q, R : ndarray
        For ``full`` features an off-diagonal weight ``q_ij`` multiplies ``½ x_i x_j``
        once, so ``Q_ij = Q_ji = q_ij / 2``.
    """
    q = np.asarray(q, dtype=float)
    mats = []
    offset = 0
    for d in (n, m):
        pairs = _monomial_pairs(d, kind)
        mat = np.zeros((d, d))
        for w, (i, j) in zip(q[offset:offset + len(pairs)], pairs, strict=True):
            if i == j:
                mat[i, i] = w
            else:
                mat[i, j] = mat[j, i] = w / 2.0
        mats.append(mat)
        offset += len(pairs)
    return mats[0], mats[1]


class LinearModel(Model):
    """Linear dynamics ``x⁺ = A x + B u`` with quadratic features (paper eq. 19-20).

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    kind : {'diagonal', 'full'}
        ``diagonal``: ``F = ½[x₁², …, x_n², u₁², …, u_m²]`` (the paper's).
        ``full``: ``½`` times the upper-triangle monomials of ``x xᵀ`` then of
        ``u uᵀ``, row-major (``x₁², x₁x₂, …, x_n², u₁², u₁u₂, …``).
    """

    def __init__(self, A: ArrayLike, B: ArrayLike, kind: FeatureKind = 'diagonal') -> None:
        self.A = np.array(A, dtype=float, ndmin=2)
        self.B = np.array(B, dtype=float, ndmin=2)
        n, m = self.B.shape
        if self.A.shape != (n, n):
            msg = (f'Incompatible dimensions of A matrix; expected ({n}, {n}) '
                   f'but found {self.A.shape}')
            raise ModelError(msg)
        if kind not in ('diagonal', 'full'):
            msg = f"unknown feature kind {kind!r}; expected 'diagonal' or 'full'"
            raise ModelError(msg)
        self.n, self.m, self.kind = n, m, kind
        pairs_x = _monomial_pairs(n, kind)
        pairs_u = _monomial_pairs(m, kind)
        self.n_f = len(pairs_x) + len(pairs_u)
        self.labels = feature_labels(n, m, kind)
        # Feature r is ½ v_i v_j with v = [x; u] and (i, j) in these index arrays.
        self._i = np.array([i for i, _ in pairs_x] + [n + i for i, _ in pairs_u])
        self._j = np.array([j for _, j in pairs_x] + [n + j for _, j in pairs_u])
        self._rows = np.arange(self.n_f)
        self._diag = kind == 'diagonal'
        size = n + self.n_f
        # Templates of stage_rows for diagonal features: [Aᵀ diag(x) 0] and [Bᵀ 0 diag(u)].
        self._Mt0 = np.zeros((n, size))
        self._Mt0[:, :n] = self.A.T
        self._S0 = np.zeros((m, size))
        self._S0[:, :n] = self.B.T
        self._ix = np.arange(n) * size + n + np.arange(n)
        self._iu = np.arange(m) * size + 2 * n + np.arange(m)

    def f(self, x: Array, u: Array) -> Array:
        """``A x + B u``."""
        return self.A @ x + self.B @ u

    def F(self, x: Array, u: Array) -> Array:
        """Quadratic features ``½ v_i v_j``, ``v = [x; u]``."""
        v = np.concatenate((x, u))
        out: Array = 0.5 * v[self._i] * v[self._j]
        return out

    def _Fv(self, x: Array, u: Array) -> Array:
        """``∂F/∂[x; u]``, shape ``(n_f, n + m)``: ``∂(½ v_i v_j)/∂v = ½(v_j e_i + v_i e_j)``."""
        v = np.concatenate((x, u))
        jac = np.zeros((self.n_f, self.n + self.m))
        if self._diag:
            jac[self._rows, self._i] = v[self._i]
            return jac
        np.add.at(jac, (self._rows, self._i), 0.5 * v[self._j])
        np.add.at(jac, (self._rows, self._j), 0.5 * v[self._i])
        return jac

    def fx(self, x: Array, u: Array) -> Array:
        """``A``."""
        return self.A

    def fu(self, x: Array, u: Array) -> Array:
        """``B``."""
        return self.B

    def Fx(self, x: Array, u: Array) -> Array:
        """``∂F/∂x``."""
        return self._Fv(x, u)[:, :self.n]

    def Fu(self, x: Array, u: Array) -> Array:
        """``∂F/∂u``."""
        return self._Fv(x, u)[:, self.n:]

    def jacobians(self, x: Array, u: Array) -> tuple[Array, Array, Array, Array]:
        """``(A, B, ∂F/∂x, ∂F/∂u)`` from one feature Jacobian."""
        jac = self._Fv(x, u)
        return self.A, self.B, jac[:, :self.n], jac[:, self.n:]

    def stage_rows(self, x: Array, u: Array) -> tuple[Array, Array]:
        """``([Aᵀ Fxᵀ], [Bᵀ Fuᵀ])``; for diagonal features filled into templates."""
        if not self._diag:
            return super().stage_rows(x, u)
        Mt = self._Mt0.copy()
        S = self._S0.copy()
        Mt.put(self._ix, x)  # ∂(½x_i²)/∂x_i = x_i
        S.put(self._iu, u)
        return Mt, S


class FunctionModel(Model):
    """A model from plain callables; missing Jacobians use central differences.

    Parameters
    ----------
    f : callable ``f(x, u) -> (n,)``
    F : callable ``F(x, u) -> (n_f,)``
    n, m : int
        State and control dimensions.
    fx, fu, Fx, Fu : callable, optional
        Analytic Jacobians with the shapes of :class:`Model`.
    labels : list of str, optional
        Feature names; default ``F1 … F{n_f}``.
    """

    def __init__(self, f: Callable[..., Any], F: Callable[..., Any], n: int, m: int,
                 *, fx: Callable[..., Any] | None = None, fu: Callable[..., Any] | None = None,
                 Fx: Callable[..., Any] | None = None,
                 Fu: Callable[..., Any] | None = None,
                 labels: list[str] | None = None) -> None:
        self.n, self.m = int(n), int(m)
        self._f, self._F = f, F
        self._jac = {'fx': fx, 'fu': fu, 'Fx': Fx, 'Fu': Fu}
        feats = np.asarray(F(np.zeros(self.n), np.zeros(self.m)), dtype=float)
        if feats.ndim != 1:
            msg = f'F(x, u) must return a 1-D array; got shape {feats.shape}'
            raise ModelError(msg)
        self.n_f = feats.shape[0]
        self.labels = list(labels) if labels is not None else [
            f'F{i + 1}' for i in range(self.n_f)]
        if len(self.labels) != self.n_f:
            msg = f'labels has {len(self.labels)} names for {self.n_f} features'
            raise ModelError(msg)

    def differenced(self) -> bool:
        """Whether some Jacobian was not given (central differences)."""
        return any(fun is None for fun in self._jac.values())

    def f(self, x: Array, u: Array) -> Array:
        """User dynamics."""
        return np.asarray(self._f(x, u), dtype=float)

    def F(self, x: Array, u: Array) -> Array:
        """User features."""
        return np.asarray(self._F(x, u), dtype=float)

    def _user_or_fd(self, name: str, x: Array, u: Array, shape: tuple[int, int]) -> Array:
        fun = self._jac[name]
        val = (getattr(super(), name)(x, u) if fun is None
               else np.asarray(fun(x, u), dtype=float).reshape(shape))
        return val

    def fx(self, x: Array, u: Array) -> Array:
        """User ``∂f/∂x`` or central differences."""
        return self._user_or_fd('fx', x, u, (self.n, self.n))

    def fu(self, x: Array, u: Array) -> Array:
        """User ``∂f/∂u`` or central differences."""
        return self._user_or_fd('fu', x, u, (self.n, self.m))

    def Fx(self, x: Array, u: Array) -> Array:
        """User ``∂F/∂x`` or central differences."""
        return self._user_or_fd('Fx', x, u, (self.n_f, self.n))

    def Fu(self, x: Array, u: Array) -> Array:
        """User ``∂F/∂u`` or central differences."""
        return self._user_or_fd('Fu', x, u, (self.n_f, self.m))


def load_model(spec: str, params: Mapping[str, Any] | None = None) -> Model:
    """Import a user model given as ``"package.module:factory"``.

    Parameters
    ----------
    spec : str
        Import path of a callable. It is called as ``factory(**params)`` and must
        return a :class:`Model` (for instance a :class:`FunctionModel`).
    params : mapping, optional
        Keyword arguments for the factory (the problem file's ``system.params``).

    Returns
    -------
    Model
        Checked for ``n``, ``m``, ``n_f`` and the shapes of ``f`` and ``F`` at zero.

    Raises
    ------
    ModelError
        If the module or factory cannot be found, or the model is malformed.
    """
    module_name, sep, attr = spec.partition(':')
    if not sep or not module_name or not attr:
        msg = f"model {spec!r} must be given as 'package.module:factory'"
        raise ModelError(msg)
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        msg = f'model {spec!r}: cannot import {module_name!r} ({exc})'
        raise ModelError(msg) from None
    factory = getattr(module, attr, None)
    if not callable(factory):
        msg = f'model {spec!r}: {module_name!r} has no callable {attr!r}'
        raise ModelError(msg)
    try:
        model = factory(**dict(params or {}))
    except Exception as exc:  # noqa: BLE001 - any user failure becomes a clear ModelError
        msg = f'model {spec!r}: factory raised {type(exc).__name__}: {exc}'
        raise ModelError(msg) from None
    check_model(model, spec)
    return cast('Model', model)


def check_model(model: object, name: str = 'model') -> None:
    """Raise :class:`ModelError` unless ``model`` has the attributes and shapes of a Model."""
    for attr in ('n', 'm', 'n_f', 'f', 'F', 'jacobians'):
        if not hasattr(model, attr):
            msg = f'{name}: the object returned has no attribute {attr!r} (use sioc_core.Model)'
            raise ModelError(msg)
    x, u = np.zeros(model.n), np.zeros(model.m)  # type: ignore[attr-defined]
    try:
        fx, fu, Fx, Fu = model.jacobians(x, u)  # type: ignore[attr-defined]
        shapes = {'f': np.shape(model.f(x, u)), 'F': np.shape(model.F(x, u)),  # type: ignore[attr-defined]
                  'fx': np.shape(fx), 'fu': np.shape(fu), 'Fx': np.shape(Fx), 'Fu': np.shape(Fu)}
    except Exception as exc:  # noqa: BLE001
        msg = f'{name}: evaluating the model at zero raised {type(exc).__name__}: {exc}'
        raise ModelError(msg) from None
    n, m, n_f = model.n, model.m, model.n_f  # type: ignore[attr-defined]
    expected = {'f': (n,), 'F': (n_f,), 'fx': (n, n), 'fu': (n, m), 'Fx': (n_f, n),
                'Fu': (n_f, m)}
    for key, shape in expected.items():
        if shapes[key] != shape:
            msg = f'{name}: {key} has shape {shapes[key]}, expected {shape}'
            raise ModelError(msg)
