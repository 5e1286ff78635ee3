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

from sioc_core.robots.episodes import Episode, plan_episode
from sioc_core.robots.optional import (
    EXAMPLE_PREFIX,
    INSTALL_HINT,
    INTEGRATORS,
    example_urdf,
    pinocchio,
    resolve_urdf,
)
from sioc_core.robots.urdf_model import URDFModel, urdf_model

__all__ = [
    'EXAMPLE_PREFIX',
    'INSTALL_HINT',
    'INTEGRATORS',
    'Episode',
    'URDFModel',
    'example_urdf',
    'pinocchio',
    'plan_episode',
    'resolve_urdf',
    'urdf_model',
]
