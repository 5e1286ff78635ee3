"""The demo data, without rclpy: optimal runs whose weights may switch, noise, the LQR stream.

- :func:`measurement_stds`: the noise added to observed pairs (the ``noise`` section's
  stds, else ``demo.noise_std`` on every coordinate);
- :func:`relative_stds`: a relative level σ as absolute stds, σ × the per-coordinate std
  of a clean demo episode (the convention of ``docs/noise.md``);
- :func:`clean_run`: the optimal pairs ``sioc simulate`` writes, switching to
  ``demo.q_switch`` at pair ``demo.switch_step`` when the file says so;
- :class:`LqrStream`: the pairs of the ``demo_lqr`` publisher, one sample time at a time
  (the node publishes them; tests and benchmarks take the same stream offline).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from scipy import special

from sioc_core.crb import relative_noise
from sioc_core.errors import ConfigError, NotApplicableError
from sioc_core.robots import URDFModel, plan_episode
from sioc_core.simulate import dlqr_gain, lqr_step, optimal_trajectory, simulate_lqr

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from sioc_core.models import LinearModel, Model
    from sioc_core.problem import Demo, Problem

    Array = NDArray[np.float64]

__all__ = ['CONSISTENCY_LEVEL', 'LqrStream', 'clean_run', 'consistency', 'demo_gain',
           'episode_length', 'hole_ticks', 'mahalanobis', 'measurement_stds', 'relative_stds']

#: False-alarm level of the consistency test of an estimate with its covariance.
CONSISTENCY_LEVEL = 1e-3


def hole_ticks(gap_factor: float) -> int:
    """Silent sample times before a re-excitation: the stamp gap exceeds ``gap_factor``."""
    return max(2, math.ceil(gap_factor))


def measurement_stds(problem: Problem) -> tuple[Array, Array]:
    """Stds of the noise added to the observed x (n,) and u (m,).

    The ``noise`` section's, so that the data carry the noise the noisy-data estimator
    is told about; without one ``demo.noise_std`` on every coordinate.
    """
    if problem.noise is not None:
        return problem.noise.state_std.copy(), problem.noise.control_std.copy()
    std = float(problem.params['demo.noise_std'])
    return np.full(problem.model.n, std), np.full(problem.model.m, std)


def demo_gain(model: LinearModel, q: Array, key: str = 'demo.q_true') -> Array:
    """The LQR gain of the weights the problem file gives under ``key`` (``dlqr_gain``).

    Raises
    ------
    ConfigError
        Naming ``key``, when the weights give no stabilising Riccati solution.
    """
    try:
        return dlqr_gain(model, q)
    except NotApplicableError as exc:
        raise ConfigError(key, str(exc)) from None


def episode_length(problem: Problem) -> int:
    """Pairs of one demo episode: ``demo.episode_steps``, or ``demo.steps`` when 0."""
    return int(problem.params['demo.episode_steps']) or int(problem.params['demo.steps'])


def optimal_segment(model: Model, q: Array, x0: Array, steps: int,
                    ) -> tuple[Array, Array, Array]:
    """Optimal pairs of a nonlinear model from ``x0`` and the state after the last one.

    FDDP for a URDF model (:func:`sioc_core.robots.plan_episode`), else the
    finite-horizon optimum by shooting (:func:`sioc_core.simulate.optimal_trajectory`).

    Raises
    ------
    ValueError
        When the solver does not converge.
    """
    if isinstance(model, URDFModel):
        episode = plan_episode(model, q, x0, steps)
        if not episode.converged:
            msg = (f'Crocoddyl FDDP did not converge in {episode.iterations} iterations '
                   f'(stop {episode.stop:.1e}) from x0 = {x0.tolist()}')
            raise ValueError(msg)
        return episode.xs, episode.us, episode.x_end
    xs, us = optimal_trajectory(model, q, x0, steps)
    return xs, us, np.asarray(model.f(xs[-1], us[-1]), dtype=float)


def clean_run(problem: Problem, x0: Array, steps: int) -> tuple[Array, Array, Array]:
    """Noise-free optimal pairs on ``demo.q_true`` (``demo.q_switch`` from its step on).

    A linear system runs the closed loop ``u = clip(−K x)``, ``K`` from the Riccati
    equation (:func:`demo_gain`), and at ``demo.switch_step`` changes to the gain of
    ``demo.q_switch``, from the state reached. A nonlinear model's run is optimal in
    segments: pairs ``0 … N−1`` for ``q_true`` (horizon ``N``), then from the state
    reached for ``q_switch``.
    Returns the ``steps`` states and controls and the state after the last pair.

    Raises
    ------
    ConfigError
        ``demo.switch_step`` not before the end of the run.
    ValueError
        A nonlinear solver that does not converge.
    """
    demo = problem.demo()
    at = demo.switch_step
    if at is not None and at >= steps:
        raise ConfigError('demo.switch_step', f'{at} is not before the end of the run '
                                              f'({steps} pairs)')
    if problem.linear is not None:
        model = problem.linear
        K = demo_gain(model, demo.q_true)
        switch = (None if at is None or demo.q_switch is None
                  else (at, demo_gain(model, demo.q_switch, 'demo.q_switch')))
        xs, us = simulate_lqr(model, K, x0, steps + 1, problem.box, switch=switch)
        return xs[:steps], us[:steps], xs[steps]
    if at is None or demo.q_switch is None:
        return optimal_segment(problem.model, demo.q_true, x0, steps)
    xa, ua, xm = optimal_segment(problem.model, demo.q_true, x0, at)
    xb, ub, end = optimal_segment(problem.model, demo.q_switch, xm, steps - at)
    return np.vstack((xa, xb)), np.vstack((ua, ub)), end


def relative_stds(problem: Problem, sigma: float) -> tuple[Array, Array]:
    """Absolute stds for a relative noise level ``sigma``: σ × the std of a clean episode.

    The episode is the demo's first one (``demo.x0``, :func:`episode_length` pairs, on
    ``demo.q_true``); the stds are taken per coordinate over its ``K + 1`` states and
    ``K`` controls (:func:`sioc_core.crb.relative_noise`).

    Raises
    ------
    SiocError
        ``sigma`` not positive, or a coordinate that does not move in the episode.
    """
    demo = problem.demo()
    steps = episode_length(problem)
    if problem.linear is not None:
        xs, us = simulate_lqr(problem.linear, demo_gain(problem.linear, demo.q_true),
                              demo.x0, steps + 1, problem.box)
        return relative_noise(xs, us[:steps], sigma)
    xs, us, end = optimal_segment(problem.model, demo.q_true, demo.x0, steps)
    return relative_noise(np.vstack((xs, end)), us, sigma)


def mahalanobis(error: Array, C: Array) -> tuple[float, int]:
    """``d² = eᵀ C⁺ e`` and the rank of ``C`` (the degrees of freedom of ``d²``).

    ``C⁺`` is the pseudo-inverse on the eigenvalues above ``1e-12`` of the largest (a
    known element has variance 0; a known norm leaves one direction without variance).
    """
    sym = 0.5 * (C + C.T)
    w, V = np.linalg.eigh(sym)
    top = float(w.max()) if w.size else 0.0
    keep = w > 1e-12 * top if top > 0.0 else np.zeros(w.shape, dtype=bool)
    z = V[:, keep].T @ np.asarray(error, dtype=float)
    return float(np.sum(z * z / w[keep])), int(np.count_nonzero(keep))


def consistency(estimate: Array, truth: Array, C: Array,
                level: float = CONSISTENCY_LEVEL) -> tuple[bool, float, int, float]:
    """Is ``estimate − truth`` consistent with the covariance ``C``? A χ² test.

    Under ``e ~ N(0, C)``, ``d² = eᵀC⁺e`` is ``χ²`` with ``rank C`` degrees of freedom;
    the test fails with probability ``level`` when the uncertainty is right. Returns
    ``(consistent, d², dof, the 1 − level quantile)``.
    """
    d2, dof = mahalanobis(np.asarray(estimate, dtype=float) - np.asarray(truth, dtype=float),
                          C)
    if dof == 0:
        return False, d2, dof, 0.0
    limit = float(special.chdtri(dof, level))
    return bool(d2 <= limit), d2, dof, limit


class LqrStream:
    """The ``demo_lqr`` publisher's pairs, one sample time at a time.

    ``x⁺ = A x + B u`` with ``u = clip(−K x)``, ``K`` of :func:`demo_gain` on
    ``demo.q_true``, from pair ``demo.switch_step`` on the gain of ``demo.q_switch``
    (from the state reached). It re-excites from a new random ``x0`` (norm
    ``‖demo.x0‖``, seed ``demo.seed``) when ``‖x‖ < demo.min_norm`` or every
    ``demo.episode_steps`` pairs, after a hole of ``hole`` silent sample times. The
    observed pair carries Gaussian noise of :func:`measurement_stds` (the true state
    evolves noise-free).

    Attributes
    ----------
    K : ndarray (m, n)
        Gain of the current weights.
    x : ndarray (n,)
        True state of the next pair.
    published : int
        Pairs produced so far.
    episodes : int
        Initial states used so far (1 + re-excitations).
    x_std, u_std : ndarray (n,), (m,)
        The noise stds.
    """

    def __init__(self, problem: Problem, hole: int) -> None:
        model = problem.linear
        if model is None:
            raise ConfigError('system.model', 'the demo publisher needs a linear system '
                                              '(system.n, m, A, B), not a user model')
        self.model, self.box = model, problem.box
        self.demo: Demo = problem.demo()
        p = problem.params
        self._K_start = demo_gain(model, self.demo.q_true)
        self._K_switch = (None if self.demo.q_switch is None
                          else demo_gain(model, self.demo.q_switch, 'demo.q_switch'))
        self.x_std, self.u_std = measurement_stds(problem)
        self._noisy = bool(np.any(self.x_std > 0.0) or np.any(self.u_std > 0.0))
        self.episode_steps = int(p['demo.episode_steps'])
        self.min_norm = float(p['demo.min_norm'])
        self.hole = int(hole)
        self.x0_norm = float(np.linalg.norm(self.demo.x0)) or 1.0
        self.restart()

    def restart(self, seed: int | None = None) -> None:
        """Start the stream afresh from ``demo.x0``, with ``seed`` (default ``demo.seed``)."""
        seed = int(self.demo.seed) if seed is None else int(seed)
        self.K = self._K_start
        self.rng = np.random.default_rng(seed)
        self.noise_rng = np.random.default_rng([seed, 1])
        self.x: Array = np.array(self.demo.x0, dtype=float)
        self.published = 0
        self.episodes = 1
        self._in_episode = 0
        self._silent = 0

    @property
    def q(self) -> Array:
        """The true weights of the next pair."""
        return self.demo.weights_at(self.published)

    def tick(self) -> tuple[Array, Array] | None:
        """One sample time: the observed pair ``(x, u)``, or ``None`` in a hole."""
        if self._silent:
            self._silent -= 1
            return None
        if self._K_switch is not None and self.published == self.demo.switch_step:
            self.K = self._K_switch
        x = self.x
        u, self.x = lqr_step(self.model, self.K, x, self.box)
        x_obs, u_obs = x, u
        if self._noisy:
            x_obs = x + self.noise_rng.normal(0.0, self.x_std)
            u_obs = u + self.noise_rng.normal(0.0, self.u_std)
        self.published += 1
        self._in_episode += 1
        if ((self.episode_steps and self._in_episode >= self.episode_steps)
                or float(np.linalg.norm(self.x)) < self.min_norm):
            self._reexcite()
        return x_obs, u_obs

    def _reexcite(self) -> None:
        direction = self.rng.normal(size=self.model.n)
        self.x = direction * (self.x0_norm / float(np.linalg.norm(direction)))
        self._in_episode = 0
        self._silent = self.hole  # a stamp hole: the estimator starts a new cycle
        self.episodes += 1

    def take(self, pairs: int) -> tuple[list[int], Array, Array]:
        """The next ``pairs`` pairs offline: their sample-time indices (holes skipped), x, u.

        The indices are the ``step`` labels a batch run needs to break at the holes,
        as the live estimator does from the stamps.
        """
        ticks: list[int] = []
        xs, us = [], []
        tick = 0
        while len(ticks) < pairs:
            pair = self.tick()
            if pair is not None:
                ticks.append(tick)
                xs.append(pair[0])
                us.append(pair[1])
            tick += 1
        return ticks, np.array(xs), np.array(us)
