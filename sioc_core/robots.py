"""Robots from their URDF: Pinocchio dynamics with exact derivatives and joint features.

:class:`URDFModel` is a :class:`~sioc_core.models.Model` built from a URDF file with
Pinocchio (an optional dependency, imported on first use: ``pip install
'sioc_ros[robots]'`` or ``bash scripts/setup.sh``). State, control and step::

    x = [q; v] ∈ R^{2 nv}        u = τ ∈ R^{nv}        (every joint actuated)
    a  = ABA(q, v, τ)                                   (Pinocchio, the URDF's inertias)
    v⁺ = v + dt·a
    q⁺ = q + dt·v⁺                                      (semi-implicit Euler)

which is Crocoddyl's ``IntegratedActionModelEuler`` on a fixed-base arm (it integrates
``dx = [dt·v + dt²·a; dt·a]`` on the state manifold, a plain sum for these joints). The
Jacobians are exact: ``computeABADerivatives`` gives ``∂a/∂q``, ``∂a/∂v`` and
``∂a/∂τ = M(q)⁻¹``, composed through the update above; nothing is differenced.

Features (``joint_quadratic``), in this order, ``nv`` joints in the model's order::

    F = ½ [(q_1 − q_ref,1)², …, (q_nv − q_ref,nv)²,    labels q:<joint>^2
           v_1², …, v_nv²,                             labels v:<joint>^2
           τ_1², …, τ_nv²,                             labels tau:<joint>^2
           ‖p_frame(q) − target‖²]                     label  ee:<frame>^2 (optional)

i.e. the diagonal quadratic features of :class:`~sioc_core.models.LinearModel` on
``[x; u]`` with the positions shifted by ``q_ref``, then the end-effector term (last,
only when a frame is given). ``p_frame`` is the frame's origin in the world frame; its
gradient is ``J(q)ᵀ(p − target)`` with ``J`` the translation rows of the frame Jacobian
in ``LOCAL_WORLD_ALIGNED``.

Pinocchio and Crocoddyl have no type stubs: their objects are typed ``Any`` here, at the
boundary, and every array that leaves this module is a numpy ``float64`` copy.
"""

from __future__ import annotations

import importlib
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from sioc_core.errors import ModelError
from sioc_core.models import Model

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import ArrayLike, NDArray

    Array = NDArray[np.float64]

__all__ = [
    'INSTALL_HINT',
    'Episode',
    'URDFModel',
    'example_urdf',
    'plan_episode',
    'resolve_urdf',
    'urdf_model',
]

#: What to run when Pinocchio (or Crocoddyl) is missing.
INSTALL_HINT = ("install the robots extra: pip install 'sioc_ros[robots]' (Pinocchio, "
                "Crocoddyl, example-robot-data), or run bash scripts/setup.sh")

INTEGRATORS = ('euler',)

#: A URDF named ``example-robot-data:NAME`` is example-robot-data's robot ``NAME``.
EXAMPLE_PREFIX = 'example-robot-data:'


def _import(name: str, what: str) -> Any:
    """Import an optional module (``pinocchio``, ``crocoddyl``) or say what to install."""
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        msg = f'{what} needs the Python module {name!r} ({exc}); {INSTALL_HINT}'
        raise ModelError(msg) from None


def pinocchio() -> Any:
    """The ``pinocchio`` module (typed ``Any``: it has no stubs)."""
    return _import('pinocchio', 'a URDF model')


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
        model = _load_urdf(pin, self.urdf)
        if str(urdf).startswith(EXAMPLE_PREFIX):
            _example_rotors(pin, model, str(urdf)[len(EXAMPLE_PREFIX):])
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
            msg = f'dt must be a positive number, got {dt!r}'
            raise ModelError(msg)
        if integrator not in INTEGRATORS:
            msg = f"unknown integrator {integrator!r}; expected one of {', '.join(INTEGRATORS)}"
            raise ModelError(msg)
        nv = int(model.nv)
        self.pin_model: Any = model
        self._data: Any = model.createData()  # dynamics
        self._kin: Any = model.createData()  # kinematics of the end-effector term
        self._mass: Any = model.createData()  # CRBA of condition_bounds
        self._eye: Array = np.eye(int(model.nv))
        self._pin = pin
        self._lwa: Any = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        self.nv = nv
        self.dt = float(dt)
        self.integrator = integrator
        self.joints: list[str] = [str(model.names[j]) for j in range(1, model.njoints)]
        self.gravity: Array = np.array(model.gravity.linear, dtype=float)
        self.q_ref: Array = _vector(q_ref, nv, 'q_ref', f'one per joint, nv={nv}')
        self._set_frame(frame, target)
        self.n, self.m = 2 * nv, nv
        self.n_f = 3 * nv + (frame is not None)
        self.labels = ([f'q:{j}^2' for j in self.joints] + [f'v:{j}^2' for j in self.joints]
                       + [f'tau:{j}^2' for j in self.joints])
        if frame is not None:
            self.labels.append(f'ee:{frame}^2')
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
        self.target = _vector(target, 3, 'target', 'a point x, y, z')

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
        certificate uses them to skip the per-pair rank checks of Theorem 1.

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
        x : ndarray (n,)
        Mt, S : ndarray
            :meth:`stage_rows` at ``x`` (``Mt[:, :n] = fxᵀ``, ``S[:, :n] = fuᵀ``).
        """
        nv, n, dt = self.nv, self.n, self.dt
        sq = np.square(Mt[:, :n])  # fxᵀ squared
        fro = math.sqrt(float(sq.sum()))
        b = math.sqrt(float(sq[:nv, nv:].sum()))  # ‖Bᵀ‖_F = ‖B‖_F
        d = Mt[nv:, nv:n] - self._eye  # Cᵀ − I
        delta = math.sqrt(float(np.vdot(d, d)))
        cond_fx = (fro * (1.0 + dt) * (1.0 + (b + 1.0) / (1.0 - delta)) if delta < 1.0
                   else math.inf)
        mass = self._pin.crba(self.pin_model, self._mass, x[:nv])  # upper triangle; diagonal
        cond_fu = float(mass.trace()) * float(S[:, nv:n].trace()) / dt
        return cond_fx, cond_fu

    def state(self, q: ArrayLike, v: ArrayLike | None = None) -> Array:
        """``x = [q; v]`` (``v`` default 0), checked for length."""
        qa = _vector(q, self.nv, 'q', f'one per joint, nv={self.nv}')
        va = _vector(v, self.nv, 'v', f'one per joint, nv={self.nv}')
        return np.concatenate((qa, va))


def _load_urdf(pin: Any, path: Path) -> Any:
    """Pinocchio's model of the URDF at ``path``; refuses joints with ``nq ≠ nv``."""
    if not path.is_file():
        msg = f'URDF file {str(path)!r} not found'
        raise ModelError(msg)
    try:
        model = pin.buildModelFromUrdf(str(path))
    except Exception as exc:  # noqa: BLE001 - Pinocchio raises ValueError, RuntimeError...
        msg = f'URDF file {str(path)!r} cannot be read by Pinocchio: {exc}'
        raise ModelError(msg) from None
    for j in range(1, model.njoints):
        joint = model.joints[j]
        if joint.nq != joint.nv:
            msg = (f'URDF {path.name}: joint {model.names[j]!r} ({joint.shortname()}) has '
                   f'{joint.nq} configuration but {joint.nv} velocity coordinates; only '
                   f'joints with nq = nv (revolute, prismatic) are supported, not '
                   f'continuous, planar or floating ones')
            raise ModelError(msg)
    if model.nv == 0:
        msg = f'URDF {path.name}: the robot has no movable joint'
        raise ModelError(msg)
    return model


def _example_rotors(pin: Any, model: Any, name: str) -> None:
    """Rotor inertias, gear ratios and armature from example-robot-data's SRDF.

    Read as ``example_robot_data.load(name)`` reads them (``armature = rotorInertia ·
    ratio²``), so the model's ABA is the loaded robot's (talos_arm: armature 0.1).
    """
    loaders = _import('example_robot_data.robots_loader', 'example_urdf')
    cls = loaders.ROBOTS[name]
    if not getattr(cls, 'srdf_filename', ''):
        return
    rel = f'{cls.path}/{cls.srdf_subpath}/{cls.srdf_filename}'
    srdf = Path(loaders.getModelPath(rel)) / rel
    if getattr(cls, 'has_rotor_parameters', False):
        pin.loadRotorParameters(model, str(srdf), False)
    model.armature = np.multiply(np.asarray(model.rotorInertia).ravel(),
                                 np.square(np.asarray(model.rotorGearRatio).ravel()))


def _vector(value: ArrayLike | None, size: int, name: str, what: str) -> Array:
    """A finite float vector of length ``size`` (zeros for ``None``)."""
    if value is None:
        return np.zeros(size)
    out = np.asarray(value, dtype=float).reshape(-1)
    if out.shape[0] != size:
        msg = f'{name} must have {size} values ({what}), got {out.shape[0]}'
        raise ModelError(msg)
    if not np.all(np.isfinite(out)):
        msg = f'{name} must be finite, got {out.tolist()}'
        raise ModelError(msg)
    return out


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


def resolve_urdf(urdf: str | Path) -> Path:
    """The file of ``urdf``: ``'example-robot-data:NAME'`` via :func:`example_urdf`, else a path.

    The example name keeps a problem file portable (no absolute path to a venv); a
    plain path is returned unchanged (relative to the working directory; the problem
    file loader makes it relative to the file's directory first).
    """
    text = str(urdf)
    if text.startswith(EXAMPLE_PREFIX):
        return example_urdf(text[len(EXAMPLE_PREFIX):])
    return Path(urdf)


def example_urdf(name: str) -> Path:
    """Path of a URDF shipped by example-robot-data (``'ur5'``, ``'xarm7'``, ...).

    Only the file's path is resolved: no model is built and no mesh is loaded.
    """
    loaders = _import('example_robot_data.robots_loader', 'example_urdf')
    robots = loaders.ROBOTS
    if name not in robots:
        msg = f"example-robot-data has no robot {name!r}; known: {', '.join(sorted(robots))}"
        raise ModelError(msg)
    cls = robots[name]
    rel = f'{cls.path}/{cls.urdf_subpath}/{cls.urdf_filename}'
    return Path(loaders.getModelPath(rel)) / rel


# ---------------------------------------------------------------------- data: Crocoddyl
class Episode(NamedTuple):
    """One optimal episode from :func:`plan_episode`.

    Attributes
    ----------
    xs : ndarray (K, n)
        States ``x_0 … x_{K-1}`` of the pairs.
    us : ndarray (K, m)
        Torques ``u_0 … u_{K-1}``.
    x_end : ndarray (n,)
        Final state ``x_K = f(x_{K-1}, u_{K-1})`` (the terminal cost's argument).
    Vx : ndarray (K + 1, n)
        FDDP's value-function gradients ``V_x(x_k)``; at the optimum they are the
        costates ``λ_k`` of the PMP (eq. 6).
    iterations : int
        FDDP iterations.
    stop : float
        Crocoddyl's stopping criterion at the solution.
    converged : bool
        FDDP's own verdict.
    """

    xs: Array
    us: Array
    x_end: Array
    Vx: Array
    iterations: int
    stop: float
    converged: bool


def plan_episode(model: URDFModel, q_true: ArrayLike, x0: ArrayLike, steps: int, *,
                 terminal_weight: float = 1.0, maxiter: int = 1000, tol: float = 1e-22,
                 us_init: Sequence[ArrayLike] | None = None, nthreads: int = 1) -> Episode:
    """Optimal pairs of ``min Σ_{k<K} q_trueᵀF(x_k, u_k) + w_T·q_trueᵀF(x_K, 0)`` by FDDP.

    The problem is built in Crocoddyl on the model's own Pinocchio model, with
    ``IntegratedActionModelEuler`` at the model's ``dt`` (the same discrete dynamics as
    :meth:`URDFModel.f`) and full actuation. Weight mapping: a running Euler node costs
    ``dt · Σ_c w_c · ½ Σ_i a_ci r_ci²`` (cost weight ``w_c``, activation weights
    ``a_ci``), so with ``w_c = 1``:

    - ``ResidualModelState`` (``r = [q − q_ref; v]``), ``ActivationModelWeightedQuad``
      with ``a = q_true[:2nv] / dt``;
    - ``ResidualModelControl`` (``r = τ``), weighted with ``a = q_true[2nv:3nv] / dt``;
    - ``ResidualModelFrameTranslation`` (``r = p − target``), cost weight
      ``w = q_true[3nv] / dt`` (plain ``½‖r‖²``);

    and each feature's weight is ``dt·w_c·a_ci = q_true_i`` exactly. The terminal node
    (no ``dt``, no torque term) weighs the state and frame residuals by
    ``terminal_weight · q_true``, so ``λ_K = terminal_weight · Fx(x_K, 0)ᵀ q_true``.

    Parameters
    ----------
    model : URDFModel
    q_true : array_like, shape (n_f,)
        Weights in the model's feature order.
    x0 : array_like, shape (n,)
    steps : int
        Number of pairs ``K``.
    terminal_weight : float
        Scale of the terminal cost (0: none).
    maxiter, tol : int, float
        FDDP's iteration limit and ``th_stop``.
    us_init : sequence of array_like, optional
        Initial torques (default: quasi-static, gravity compensation at ``x0``).
    nthreads : int
        Crocoddyl's threads for the nodes' ``calc``/``calcDiff`` (its default is every
        core). One by default: its OpenMP threads spin, and on a machine shared with
        other work that made FDDP several times slower (benchmarks/RESULTS.md).

    Returns
    -------
    Episode

    Raises
    ------
    ModelError
        Crocoddyl missing, or ``q_true``/``x0`` of the wrong length.
    """
    croc = _import('crocoddyl', 'plan_episode')
    q = _vector(q_true, model.n_f, 'q_true', f'one per feature, n_f={model.n_f}')
    x_start = _vector(x0, model.n, 'x0', f'the state dimension n={model.n}')
    if steps < 1:
        msg = f'steps must be 1 or more, got {steps}'
        raise ModelError(msg)
    nv, dt = model.nv, model.dt
    state = croc.StateMultibody(model.pin_model)
    actuation = croc.ActuationModelFull(state)
    x_ref = np.concatenate((model.q_ref, np.zeros(nv)))

    def costs(scale: float, with_control: bool) -> Any:
        total = croc.CostModelSum(state, nv)
        total.addCost('state', croc.CostModelResidual(
            state, croc.ActivationModelWeightedQuad(q[:2 * nv] * scale),
            croc.ResidualModelState(state, x_ref, nv)), 1.0)
        if with_control:
            total.addCost('control', croc.CostModelResidual(
                state, croc.ActivationModelWeightedQuad(q[2 * nv:3 * nv] * scale),
                croc.ResidualModelControl(state, nv)), 1.0)
        if model.frame_id is not None:
            total.addCost('frame', croc.CostModelResidual(
                state, croc.ResidualModelFrameTranslation(state, model.frame_id,
                                                          model.target, nv)),
                float(q[3 * nv]) * scale)
        return total

    running = croc.IntegratedActionModelEuler(
        croc.DifferentialActionModelFreeFwdDynamics(state, actuation, costs(1.0 / dt, True)),
        dt)
    terminal = croc.IntegratedActionModelEuler(
        croc.DifferentialActionModelFreeFwdDynamics(
            state, actuation, costs(float(terminal_weight), False)), 0.0)
    problem = croc.ShootingProblem(x_start, [running] * steps, terminal)
    problem.nthreads = max(1, int(nthreads))
    solver = croc.SolverFDDP(problem)
    solver.th_stop = float(tol)
    xs_init = [x_start.copy() for _ in range(steps + 1)]
    init = (problem.quasiStatic(xs_init[:-1]) if us_init is None
            else [np.asarray(u, dtype=float) for u in us_init])
    _check_binaries(croc, running, model, x_start, np.asarray(init[0], dtype=float))
    converged = bool(solver.solve(xs_init, init, int(maxiter), False))
    xs = np.array(solver.xs, dtype=float)
    us = np.array(solver.us, dtype=float)
    return Episode(xs[:-1], us, xs[-1], np.array(solver.Vx, dtype=float), int(solver.iter),
                   float(solver.stop), converged)


def _check_binaries(croc: Any, running: Any, model: URDFModel, x: Array, u: Array) -> None:
    """Refuse a Crocoddyl whose compiled Pinocchio differs from the one imported.

    Crocoddyl's wheels link the libpinocchio they were built with; beside another one
    they read its models wrongly (measured: crocoddyl 3.2.1 with pin 4.1.0 gives other
    accelerations than Pinocchio's own ABA, or crashes), so one step is compared first.
    """
    data = running.createData()
    running.calc(data, x, u)
    mine = model.f(x, u)
    if not np.allclose(np.asarray(data.xnext, dtype=float), mine, rtol=1e-9, atol=1e-12):
        pin = model._pin
        msg = (f'crocoddyl {getattr(croc, "__version__", "?")} and pinocchio '
               f'{getattr(pin, "__version__", "?")} disagree on the dynamics (binary '
               f'mismatch); {INSTALL_HINT} (it pins compatible versions)')
        raise ModelError(msg)
