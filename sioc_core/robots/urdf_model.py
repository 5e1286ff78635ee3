"""The URDF model: Pinocchio dynamics, exact Jacobians, joint features (:mod:`sioc_core.robots`)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sioc_core.errors import ModelError
from sioc_core.models import Model
from sioc_core.robots.optional import (
    EXAMPLE_PREFIX,
    INTEGRATORS,
    as_vector,
    example_rotors,
    load_urdf,
    pinocchio,
    resolve_urdf,
)
from sioc_core.robots.slopes import urdf_slopes

if TYPE_CHECKING:
    from numpy.typing import ArrayLike, NDArray

    Array = NDArray[np.float64]

__all__ = ['URDFModel', 'semi_implicit_condition_bounds', 'urdf_model']


class URDFModel(Model):
    """A fixed-base robot from its URDF, with joint features (see the module docstring).

    Parameters
    ----------
    urdf : str or Path
        The URDF file, or ``'example-robot-data:NAME'`` for a robot shipped by
        example-robot-data (:func:`resolve_urdf`). Joints must have as many
        configuration as velocity coordinates (revolute, prismatic; see below); fixed
        joints are merged by Pinocchio.
    dt : float
        Time step (s), positive.
    integrator : {'euler'}
        Semi-implicit Euler, as Crocoddyl's ``IntegratedActionModelEuler``.
    q_ref : array_like, shape (nv,), optional
        Reference positions of the ``q:`` features (default 0).
    frame : str, optional
        A frame of the URDF (link or joint name) whose origin enters the end-effector
        feature; needs ``target``.
    target : array_like, shape (3,), optional
        World position the frame is drawn to.

    Attributes
    ----------
    n, m, n_f : int
        ``2 nv``, ``nv`` and ``3 nv`` (``+ 1`` with a frame).
    nv : int
        Number of joints (degrees of freedom).
    joints : list of str
        Joint names in the model's order: the order of ``q``, ``v`` and ``τ``.
    labels : list of str
        Feature names (see the module docstring).
    dt : float
    q_ref : ndarray (nv,)
    frame : str or None
    target : ndarray (3,) or None
    gravity : ndarray (3,)
        Gravity of the model (Pinocchio's default ``[0, 0, -9.81]``: a URDF has no
        gravity element).
    pin_model : pinocchio.Model
        The Pinocchio model (``Any``: Pinocchio has no stubs).
    frame_id : int or None
        Pinocchio's index of ``frame``.

    Raises
    ------
    ModelError
        Pinocchio missing, URDF missing or unreadable, a joint with ``nq ≠ nv``, bad
        ``dt``, ``q_ref``, ``frame`` or ``target``.

    Notes
    -----
    Continuous joints (``nq = 2``: cos, sin), planar and floating joints are refused
    rather than handled on their manifold: SIOC's state and costate live in a vector
    space of dimension ``n``, and ``/joint_states`` reports one number per joint. The
    URDF's joint damping and friction are ignored, as by Pinocchio's ABA and Crocoddyl's
    free forward dynamics. An ``example-robot-data:NAME`` model also reads the robot's
    SRDF rotor parameters (rotor inertia, gear ratio, ``armature``) as
    ``example_robot_data.load(NAME)`` does, so its dynamics are the loaded robot's.
    """

    def __init__(self, urdf: str | Path, dt: float, integrator: str = 'euler',
                 q_ref: ArrayLike | None = None, frame: str | None = None,
                 target: ArrayLike | None = None) -> None:
        pin = pinocchio()
        self.urdf = resolve_urdf(urdf)
        model = load_urdf(pin, self.urdf)
        if str(urdf).startswith(EXAMPLE_PREFIX):
            example_rotors(pin, model, str(urdf)[len(EXAMPLE_PREFIX):])
        _check_step(dt, integrator)
        nv = int(model.nv)
        self.pin_model: Any = model
        self._data: Any = model.createData()  # dynamics
        self._kin: Any = model.createData()  # kinematics of the end-effector term
        self._mass: Any = model.createData()  # CRBA of condition_bounds
        self._hess: Any = model.createData()  # jacobian_slopes
        self._eye: Array = np.eye(int(model.nv))
        self._pin = pin
        self._lwa: Any = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        self.nv = nv
        self.dt = float(dt)
        self.integrator = integrator
        self.joints: list[str] = [str(model.names[j]) for j in range(1, model.njoints)]
        self.gravity: Array = np.array(model.gravity.linear, dtype=float)
        self.q_ref: Array = as_vector(q_ref, nv, 'q_ref', f'one per joint, nv={nv}')
        self._set_frame(frame, target)
        self.n, self.m = 2 * nv, nv
        self.n_f = 3 * nv + (frame is not None)
        self.labels = _labels(self.joints, frame)
        self._build_templates()

    def _set_frame(self, frame: str | None, target: ArrayLike | None) -> None:
        """``frame``, ``frame_id`` and ``target`` of the end-effector term (or ``None``)."""
        if (frame is None) != (target is None):
            msg = 'the end-effector term needs both frame and target'
            raise ModelError(msg)
        self.frame = frame
        self.frame_id: int | None = None
        self.target: Array | None = None
        if frame is None:
            return
        model = self.pin_model
        if not model.existFrame(frame):
            names = sorted({str(f.name) for f in model.frames})
            msg = f"URDF {self.urdf.name}: no frame {frame!r}; frames: {', '.join(names)}"
            raise ModelError(msg)
        self.frame_id = int(model.getFrameId(frame))
        self.target = as_vector(target, 3, 'target', 'a point x, y, z')

    # ------------------------------------------------------------------ dynamics
    def _split(self, x: Array) -> tuple[Array, Array]:
        return x[:self.nv], x[self.nv:]

    def acceleration(self, x: Array, u: Array) -> Array:
        """Joint accelerations ``a = ABA(q, v, τ)``, shape ``(nv,)``."""
        q, v = self._split(x)
        return np.array(self._pin.aba(self.pin_model, self._data, q, v, u), dtype=float)

    def f(self, x: Array, u: Array) -> Array:
        """``[q + dt·v⁺; v⁺]`` with ``v⁺ = v + dt·ABA(q, v, τ)``."""
        q, v = self._split(x)
        v_next = v + self.dt * self.acceleration(x, u)
        return np.concatenate((q + self.dt * v_next, v_next))

    def aba_derivatives(self, x: Array, u: Array) -> tuple[Array, Array, Array, Array]:
        """``(a, ∂a/∂q, ∂a/∂v, ∂a/∂τ = M⁻¹)`` from one ``computeABADerivatives`` call.

        Copies: Pinocchio returns views of its data, overwritten by the next call.
        """
        q, v = self._split(x)
        a_q, a_v, minv = self._pin.computeABADerivatives(self.pin_model, self._data, q, v, u)
        return (np.array(self._data.ddq, dtype=float), np.array(a_q, dtype=float),
                np.array(a_v, dtype=float), np.array(minv, dtype=float))

    def _dynamics_jacobians(self, x: Array, u: Array) -> tuple[Array, Array]:
        """``fx`` (n, n) and ``fu`` (n, m) of the semi-implicit step."""
        _a, a_q, a_v, minv = self.aba_derivatives(x, u)
        nv, dt = self.nv, self.dt
        eye = np.eye(nv)
        fx = np.empty((self.n, self.n))
        fx[nv:, :nv] = dt * a_q  # ∂v⁺/∂q
        fx[nv:, nv:] = eye + dt * a_v  # ∂v⁺/∂v
        fx[:nv, :nv] = eye + dt * fx[nv:, :nv]  # ∂q⁺/∂q = I + dt ∂v⁺/∂q
        fx[:nv, nv:] = dt * fx[nv:, nv:]  # ∂q⁺/∂v = dt ∂v⁺/∂v
        fu = np.empty((self.n, self.m))
        fu[nv:] = dt * minv
        fu[:nv] = dt * fu[nv:]
        return fx, fu

    # ------------------------------------------------------------------ features
    def frame_position(self, q: Array) -> Array:
        """World position of ``frame``'s origin at ``q``, shape ``(3,)``."""
        if self.frame_id is None:
            msg = 'this model has no end-effector frame'
            raise ModelError(msg)
        pin = self._pin
        pin.forwardKinematics(self.pin_model, self._kin, q)
        return np.array(pin.updateFramePlacement(self.pin_model, self._kin,
                                                 self.frame_id).translation, dtype=float)

    def frame_jacobian(self, q: Array) -> tuple[Array, Array]:
        """``(p, J)``: the frame's position (3,) and ``∂p/∂q`` (3, nv).

        ``J`` is the translation part of the frame Jacobian in ``LOCAL_WORLD_ALIGNED``
        (origin velocity in world axes), which is exactly ``∂p/∂q`` for these joints.
        ``computeFrameJacobian`` also places the frame (``oMf``), so one call gives both.
        """
        if self.frame_id is None:
            msg = 'this model has no end-effector frame'
            raise ModelError(msg)
        jac = self._pin.computeFrameJacobian(self.pin_model, self._kin, q, self.frame_id,
                                             self._lwa)
        p = self._kin.oMf[self.frame_id].translation
        return np.array(p, dtype=float), np.array(jac[:3], dtype=float)

    def F(self, x: Array, u: Array) -> Array:
        """``½[(q − q_ref)², v², τ²(, ‖p − target‖²)]``, shape ``(n_f,)``."""
        q, v = self._split(x)
        out = np.empty(self.n_f)
        nv = self.nv
        out[:nv] = 0.5 * (q - self.q_ref) ** 2
        out[nv:2 * nv] = 0.5 * v ** 2
        out[2 * nv:3 * nv] = 0.5 * np.asarray(u, dtype=float) ** 2
        if self.target is not None:
            e = self.frame_position(q) - self.target
            out[3 * nv] = 0.5 * float(e @ e)
        return out

    def _feature_gradient(self, x: Array) -> Array:
        """``Fxᵀ`` (n, n_f): diagonal blocks plus the end-effector column ``Jᵀ(p − t)``."""
        q, v = self._split(x)
        nv = self.nv
        out = np.zeros((self.n, self.n_f))
        idx = np.arange(nv)
        out[idx, idx] = q - self.q_ref
        out[nv + idx, nv + idx] = v
        if self.target is not None:
            p, jac = self.frame_jacobian(q)
            out[:nv, 3 * nv] = jac.T @ (p - self.target)
        return out

    def Fx(self, x: Array, u: Array) -> Array:
        """``∂F/∂x`` (n_f, n), analytic."""
        return self._feature_gradient(x).T.copy()

    def Fu(self, x: Array, u: Array) -> Array:
        """``∂F/∂u`` (n_f, m): ``τ_i`` on the ``tau:`` rows."""
        out = np.zeros((self.n_f, self.m))
        idx = np.arange(self.nv)
        out[2 * self.nv + idx, idx] = u
        return out

    # ------------------------------------------------------------------ estimator blocks
    def fx(self, x: Array, u: Array) -> Array:
        """``∂f/∂x`` (n, n), exact (ABA derivatives)."""
        return self._dynamics_jacobians(x, u)[0]

    def fu(self, x: Array, u: Array) -> Array:
        """``∂f/∂u`` (n, m), exact: ``[dt²; dt] ⊗ M(q)⁻¹``."""
        return self._dynamics_jacobians(x, u)[1]

    def jacobians(self, x: Array, u: Array) -> tuple[Array, Array, Array, Array]:
        """``(fx, fu, Fx, Fu)`` from one ABA-derivatives call."""
        fx, fu = self._dynamics_jacobians(x, u)
        return fx, fu, self.Fx(x, u), self.Fu(x, u)

    def jacobian_slopes(self, x: Array, u: Array) -> tuple[Array, Array, Array, Array]:
        """``(Jf, JF, DJf, DJF)`` of :func:`sioc_core.hamiltonian.slopes`, from the structure.

        See :func:`sioc_core.robots.slopes.urdf_slopes`.
        """
        return urdf_slopes(self, x, u)

    def _build_templates(self) -> None:
        nv, n, size = self.nv, self.n, self.n + self.n_f
        idx = np.arange(nv)
        # flat indices in Mt (n, N) and S (m, N): the diagonal feature entries ...
        self._iq = idx * size + n + idx  # Mt[i, n + i] = q_i − q_ref,i
        self._iv = (nv + idx) * size + n + nv + idx  # Mt[nv + i, n + nv + i] = v_i
        self._iu = idx * size + n + 2 * nv + idx  # S[i, n + 2nv + i] = τ_i
        # ... and the identities of fxᵀ's diagonal blocks (top left, bottom right)
        self._itl = idx * size + idx
        self._ibr = (nv + idx) * size + nv + idx
        self._size = size

    def stage_rows(self, x: Array, u: Array) -> tuple[Array, Array]:
        """``([fxᵀ Fxᵀ], [fuᵀ Fuᵀ])`` (eqs. 7 and 9), written straight into two arrays.

        With ``fx = [[I + dt²a_q, dt(I + dt a_v)], [dt a_q, I + dt a_v]]`` and
        ``fu = [dt² M⁻¹; dt M⁻¹]`` (``M⁻¹`` symmetric). Pinocchio's output is read in
        place (its views stay valid until the next call on the same data).
        """
        nv, n, dt = self.nv, self.n, self.dt
        q, v = x[:nv], x[nv:]
        a_q, a_v, minv = self._pin.computeABADerivatives(self.pin_model, self._data, q, v, u)
        Mt = np.zeros((n, self._size))
        flat = Mt.reshape(-1)  # a view
        top, bottom = Mt[:nv], Mt[nv:]
        np.multiply(a_q.T, dt, out=top[:, nv:n])  # (∂v⁺/∂q)ᵀ = dt a_qᵀ
        np.multiply(a_v.T, dt, out=bottom[:, nv:n])
        flat[self._ibr] += 1.0  # (∂v⁺/∂v)ᵀ = I + dt a_vᵀ
        np.multiply(top[:, nv:n], dt, out=top[:, :nv])
        flat[self._itl] += 1.0  # (∂q⁺/∂q)ᵀ = I + dt (∂v⁺/∂q)ᵀ
        np.multiply(bottom[:, nv:n], dt, out=bottom[:, :nv])  # (∂q⁺/∂v)ᵀ = dt (∂v⁺/∂v)ᵀ
        Mt.put(self._iq, q - self.q_ref)
        Mt.put(self._iv, v)
        if self.target is not None:
            jac = self._pin.computeFrameJacobian(self.pin_model, self._kin, q,
                                                 self.frame_id, self._lwa)
            e = self._kin.oMf[self.frame_id].translation - self.target
            np.matmul(jac[:3].T, e, out=top[:, n + 3 * nv])
        S = np.zeros((self.m, self._size))
        np.multiply(minv, dt, out=S[:, nv:n])
        np.multiply(minv, dt * dt, out=S[:, :nv])
        S.put(self._iu, u)
        return Mt, S

    def condition_bounds(self, x: Array, Mt: Array, S: Array) -> tuple[float, float]:
        """Upper bounds on ``cond₂ fx`` and ``cond₂ fu`` at ``x``, from its stage rows.

        Cheap (a few norms and one CRBA) where an SVD would be needed otherwise; the
        certificate uses them to skip the per-pair rank checks of Theorem 1. The bounds
        are derived in :func:`semi_implicit_condition_bounds`.

        Parameters
        ----------
        x : ndarray (n,)
        Mt, S : ndarray
            :meth:`stage_rows` at ``x`` (``Mt[:, :n] = fxᵀ``, ``S[:, :n] = fuᵀ``).
        """
        mass = self._pin.crba(self.pin_model, self._mass, x[:self.nv])  # upper triangle
        return semi_implicit_condition_bounds(Mt, S, np.asarray(mass, dtype=float), self.dt,
                                              self._eye)

    def state(self, q: ArrayLike, v: ArrayLike | None = None) -> Array:
        """``x = [q; v]`` (``v`` default 0), checked for length."""
        qa = as_vector(q, self.nv, 'q', f'one per joint, nv={self.nv}')
        va = as_vector(v, self.nv, 'v', f'one per joint, nv={self.nv}')
        return np.concatenate((qa, va))


def _check_step(dt: float, integrator: str) -> None:
    """Refuse a ``dt`` that is not a positive number, or an unknown integrator."""
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
        msg = f'dt must be a positive number, got {dt!r}'
        raise ModelError(msg)
    if integrator not in INTEGRATORS:
        msg = f"unknown integrator {integrator!r}; expected one of {', '.join(INTEGRATORS)}"
        raise ModelError(msg)


def _labels(joints: list[str], frame: str | None) -> list[str]:
    """The feature labels: ``q:``, ``v:``, ``tau:`` per joint, then ``ee:<frame>``."""
    labels = ([f'q:{j}^2' for j in joints] + [f'v:{j}^2' for j in joints]
              + [f'tau:{j}^2' for j in joints])
    if frame is not None:
        labels.append(f'ee:{frame}^2')
    return labels


def semi_implicit_condition_bounds(Mt: Array, S: Array, mass: Array, dt: float,
                                   eye: Array) -> tuple[float, float]:
    """Upper bounds on ``cond₂ fx`` and ``cond₂ fu`` of a semi-implicit Euler step.

    - ``fx = E G`` with ``E = [[I, dt I], [0, I]]``, ``G = [[I, 0], [B, C]]``,
      ``B = dt a_q``, ``C = I + dt a_v`` (semi-implicit Euler). With
      ``δ = ‖C − I‖_F < 1``, ``‖C⁻¹‖ ≤ 1/(1 − δ)``, ``‖G⁻¹‖ ≤ 1 + ‖C⁻¹‖(‖B‖ + 1)`` and
      ``‖E⁻¹‖ ≤ 1 + dt``, so
      ``cond fx ≤ ‖fx‖_F (1 + dt) (1 + (‖B‖_F + 1)/(1 − δ))`` (``inf`` if ``δ ≥ 1``).
    - ``fu = [dt²; dt] ⊗ M⁻¹`` has the singular values ``dt √(1 + dt²) λ(M⁻¹)``
      (``M`` symmetric positive definite), so
      ``cond fu = cond M ≤ tr(M) tr(M⁻¹)``, ``M`` from CRBA and ``M⁻¹ = S[:, nv:n]/dt``.

    Parameters
    ----------
    Mt, S : ndarray
        :meth:`URDFModel.stage_rows` (``Mt[:, :n] = fxᵀ``, ``S[:, :n] = fuᵀ``, ``n = 2 nv``).
    mass : ndarray (nv, nv)
        The joint-space inertia ``M(q)`` (CRBA: the diagonal and upper triangle suffice).
    dt : float
        The time step.
    eye : ndarray (nv, nv)
        The identity (the caller's, made once: these bounds are computed per pair).
    """
    nv = eye.shape[0]
    n = 2 * nv
    sq = np.square(Mt[:, :n])  # fxᵀ squared
    fro = math.sqrt(float(sq.sum()))
    b = math.sqrt(float(sq[:nv, nv:].sum()))  # ‖Bᵀ‖_F = ‖B‖_F
    d = Mt[nv:, nv:n] - eye  # Cᵀ − I
    delta = math.sqrt(float(np.vdot(d, d)))
    cond_fx = (fro * (1.0 + dt) * (1.0 + (b + 1.0) / (1.0 - delta)) if delta < 1.0
               else math.inf)
    cond_fu = float(mass.trace()) * float(S[:, nv:n].trace()) / dt
    return cond_fx, cond_fu


def urdf_model(urdf: str | Path, dt: float, integrator: str = 'euler',
               q_ref: ArrayLike | None = None, frame: str | None = None,
               target: ArrayLike | None = None, n: int | None = None,
               m: int | None = None) -> URDFModel:
    """Build a :class:`URDFModel` and check the declared ``n`` and ``m`` against it.

    Raises
    ------
    ModelError
        As :class:`URDFModel`, or when a given ``n``/``m`` differs from ``2 nv``/``nv``
        (the message names ``n`` or ``m``).
    """
    model = URDFModel(urdf, dt, integrator, q_ref=q_ref, frame=frame, target=target)
    for name, given, derived in (('n', n, model.n), ('m', m, model.m)):
        if given is not None and int(given) != derived:
            what = '2 nv, x = [q; v]' if name == 'n' else 'nv, u = τ'
            msg = (f'{name}={given} does not match the URDF {model.urdf.name}: '
                   f'{name}={derived} ({what}, nv={model.nv})')
            raise ModelError(msg)
    return model
