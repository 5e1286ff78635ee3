"""An independent family of LQR systems for the noisy-data estimator (issue 18).

Not :func:`sioc_core.simulate.random_system`: the systems here are built to be harder in
the ways a new user's would be.

- ``n`` in 5-8, ``m`` in 2-3 (both uniform per seed);
- ``A = T D T⁻¹``: ``D`` block diagonal with lightly damped complex pairs (radius
  0.85-0.98, angle 0.15-1.2 rad) and, for odd ``n``, one real mode (0.3-0.9, either sign);
  ``T`` a random basis of condition number ≤ 4;
- ``B`` normal with column scales ``10^U(-1, 1)``: inputs of unequal scale;
- diagonal quadratic features, ``q`` uniform in [0.5, 5]; the known element
  (``normalization.index``, value the true weight) is a state weight or a control weight
  with equal chance;
- data: LQR episodes (infinite-horizon gain, :func:`sioc_core.crb.lqr_gain`) of
  :data:`EPISODE` pairs, each from a new ``x0 = 2 · normal``; the episodes follow each other
  either with *continuous* step labels (as the demo publisher's pairs arrive: the jump of
  the state is the only sign of a new episode) or *gapped* (one step label missing between
  episodes: the estimator is told, :meth:`NoisyPMP.break_sequence`).

Noise: Gaussian (or Student-t with 3 degrees of freedom, scaled to the same std), std
``σ · (per-coordinate std of the clean states and controls of the stream)``; with
:func:`sigma_for_bound` the relative level ``σ`` is chosen per seed so that the PMP-model
Cramér–Rao bound (:func:`sioc_core.crb.crb_pmp`, what ``sioc crb`` computes) of the
stream's clean pairs, split at the episodes, has a given relative rms
``sqrt(tr C_q)/‖q‖``. Every draw is seeded (``numpy.random.default_rng``) from the seed
and a fixed tag per purpose, so a case is reproducible on its own.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from sioc_core import crb
from sioc_core.constraints import Normalization
from sioc_core.models import LinearModel

#: pairs per LQR episode
EPISODE = 40
#: tags of the random streams (one per purpose)
_SYSTEM, _X0, _NOISE, _SWITCH = 18_000, 18_001, 18_002, 18_003
#: reference relative noise level of :func:`sigma_for_bound` (the bound is linear in σ)
_SIGMA_REF = 1e-3


@dataclass(frozen=True)
class FamilySystem:
    """One system of the family: model, true weights and the known element."""

    seed: int
    model: LinearModel
    q: np.ndarray
    normalization: Normalization

    @property
    def n(self) -> int:
        return self.model.n

    @property
    def m(self) -> int:
        return self.model.m

    def params(self) -> dict[str, Any]:
        """Flat problem parameters (``sioc_core.problem.problem_from_params``)."""
        A, B = self.model.A, self.model.B
        return {'system.n': self.n, 'system.m': self.m, 'system.A': A.ravel().tolist(),
                'system.B': B.ravel().tolist(),
                'normalization.index': self.normalization.index,
                'normalization.value': self.normalization.value,
                'demo.q_true': self.q.tolist()}


def _modes(rng: np.random.Generator, n: int) -> np.ndarray:
    """Block-diagonal ``D``: lightly damped complex pairs, one real mode for odd ``n``."""
    D = np.zeros((n, n))
    for i in range(0, n - 1, 2):
        r, th = rng.uniform(0.85, 0.98), rng.uniform(0.15, 1.2)
        D[i:i + 2, i:i + 2] = r * np.array([[np.cos(th), -np.sin(th)],
                                            [np.sin(th), np.cos(th)]])
    if n % 2:
        D[-1, -1] = rng.choice([-1.0, 1.0]) * rng.uniform(0.3, 0.9)
    return D


def family_system(seed: int) -> FamilySystem:
    """System ``seed`` of the family (see the module docstring)."""
    rng = np.random.default_rng([_SYSTEM, seed])
    n = int(rng.integers(5, 9))
    m = int(rng.integers(2, 4))
    while True:
        T = rng.normal(size=(n, n))
        s = np.linalg.svd(T, compute_uv=False)
        if s[0] <= 4.0 * s[-1]:
            break
    A = T @ _modes(rng, n) @ np.linalg.inv(T)
    B = rng.normal(size=(n, m)) * 10.0 ** rng.uniform(-1.0, 1.0, m)
    q = rng.uniform(0.5, 5.0, n + m)
    known = int(rng.integers(0, n)) if rng.random() < 0.5 else n + int(rng.integers(0, m))
    return FamilySystem(seed, LinearModel(A, B), q,
                        Normalization(index=known, value=float(q[known])))


def switched_weights(system: FamilySystem) -> np.ndarray:
    """Weights after a switch: a new draw, the known element unchanged."""
    rng = np.random.default_rng([_SWITCH, system.seed])
    q = rng.uniform(0.5, 5.0, system.q.shape[0])
    index = system.normalization.index
    assert index is not None
    q[index] = system.q[index]
    return q


@dataclass
class Stream:
    """Clean pairs of LQR episodes, their labels and the truth per pair."""

    xs: np.ndarray  # (K, n)
    us: np.ndarray  # (K, m)
    labels: np.ndarray  # (K,) int: the steps as the estimator receives them
    segments: np.ndarray  # (K,) int: labels with one missing between episodes (the CRB's)
    q_true: np.ndarray  # (K, n_f): the weights that generated each pair
    gapped: bool

    @property
    def K(self) -> int:
        return int(self.xs.shape[0])


def stream(system: FamilySystem, episodes: int, *, gapped: bool, x0_seed: int | None = None,
           switch_episode: int | None = None) -> Stream:
    """``episodes`` LQR episodes of :data:`EPISODE` pairs (clean).

    ``switch_episode``: from that episode on the weights are :func:`switched_weights`.
    ``x0_seed``: seed of the initial states (default the system's).
    """
    model = system.model
    rng = np.random.default_rng([_X0, system.seed if x0_seed is None else x0_seed])
    K_a = crb.lqr_gain(model, system.q)[0]
    q_b = None if switch_episode is None else switched_weights(system)
    K_b = None if q_b is None else crb.lqr_gain(model, q_b)[0]
    xs, us, labels, segs, qs = [], [], [], [], []
    for ep in range(episodes):
        switched = switch_episode is not None and ep >= switch_episode
        gain = K_b if switched else K_a
        q = q_b if switched else system.q
        assert gain is not None and q is not None
        x = 2.0 * rng.normal(size=system.n)
        for k in range(EPISODE):
            u = -gain @ x
            xs.append(x)
            us.append(u)
            labels.append(ep * (EPISODE + 1) + k if gapped else ep * EPISODE + k)
            segs.append(ep * (EPISODE + 1) + k)
            qs.append(q)
            x = model.A @ x + model.B @ u
    return Stream(np.array(xs), np.array(us), np.array(labels), np.array(segs),
                  np.array(qs), gapped)


def bound(system: FamilySystem, s: Stream, sx: np.ndarray, su: np.ndarray,
          q: np.ndarray | None = None) -> crb.CramerRaoBound:
    """PMP-model Cramér–Rao bound of the clean stream at absolute stds ``sx``, ``su``."""
    return crb.crb_pmp(system.model, system.q if q is None else q, s.xs, s.us, sx, su,
                       system.normalization, None, steps=s.segments)


def relative_stds(s: Stream, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Absolute stds ``σ ·`` the per-coordinate std of the stream's clean pairs."""
    return crb.relative_noise(s.xs, s.us, sigma)


def sigma_for_bound(system: FamilySystem, s: Stream, target: float) -> float:
    """Relative noise level ``σ`` at which the bound's relative rms is ``target``."""
    sx, su = relative_stds(s, _SIGMA_REF)
    return _SIGMA_REF * target / bound(system, s, sx, su).rms


def noisy_pairs(system: FamilySystem, s: Stream, sx: np.ndarray, su: np.ndarray, *,
                noise_seed: int, dist: str = 'gauss') -> tuple[np.ndarray, np.ndarray]:
    """Measured pairs: ``xs + v``, ``us + e`` of std ``sx``, ``su``.

    ``dist``: ``gauss``, or ``t3`` (Student-t, 3 dof, scaled to unit variance). The state
    noise ``(K, n)`` is drawn first, then the control noise ``(K, m)``.
    """
    rng = np.random.default_rng([_NOISE, system.seed, noise_seed])
    if dist == 'gauss':
        vx, vu = rng.normal(size=s.xs.shape), rng.normal(size=s.us.shape)
    elif dist == 't3':
        vx = rng.standard_t(3, size=s.xs.shape) / np.sqrt(3.0)
        vu = rng.standard_t(3, size=s.us.shape) / np.sqrt(3.0)
    else:
        msg = f"dist must be 'gauss' or 't3', got {dist!r}"
        raise ValueError(msg)
    return s.xs + vx * sx, s.us + vu * su
