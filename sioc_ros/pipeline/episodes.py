"""Optimal robot episodes planned ahead in a worker process (no rclpy).

:class:`EpisodeSource` feeds the ``robot_planner`` node: episode ``k`` starts at
``demo.x0`` (``k = 0``) or at a random state of the same norm (a random direction,
seeded), and is planned with Crocoddyl's FDDP (:func:`sioc_core.robots.plan_episode`)
on the problem's URDF model and the true weights. Planning runs in a separate process
(``multiprocessing``, *spawn*): Crocoddyl's solver holds the GIL for its whole solve
(tens to hundreds of ms for 100 UR5 steps), which in a thread would stall the node's
publishing timer as much. ``ahead`` episodes are kept planned or in planning, so the
next one is normally ready when the current one ends.
"""

from __future__ import annotations

import multiprocessing
import os
import queue
import signal
import time
from collections import deque
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from sioc_core.robots import Episode, URDFModel, plan_episode

if TYPE_CHECKING:
    from numpy.typing import NDArray

    Array = NDArray[np.float64]

__all__ = ['EpisodeSource', 'Planned', 'model_spec', 'random_start']

#: Seconds between the worker's checks that its parent is still alive.
POLL = 0.5


class Planned(NamedTuple):
    """One planned episode: its index, start, FDDP result and planning time (s)."""

    index: int  # type: ignore[assignment]  # the field shadows tuple.index; read as .index
    x0: Array
    episode: Episode
    seconds: float


def model_spec(model: URDFModel) -> dict[str, Any]:
    """The constructor arguments that rebuild ``model`` in another process."""
    return {'urdf': str(model.urdf), 'dt': model.dt, 'integrator': model.integrator,
            'q_ref': model.q_ref.tolist(), 'frame': model.frame,
            'target': None if model.target is None else model.target.tolist()}


def random_start(x0: Array, rng: np.random.Generator) -> Array:
    """A random state of norm ``‖x0‖`` (1 for a zero ``x0``): a uniformly random direction."""
    norm = float(np.linalg.norm(x0)) or 1.0
    direction = rng.normal(size=int(x0.shape[0]))
    return direction * (norm / float(np.linalg.norm(direction)))


def _worker(spec: dict[str, Any], q_true: list[float], steps: int, jobs: Any,
            results: Any, parent: int) -> None:
    """Worker loop: build the model, then plan each ``(index, x0)`` job until ``None``.

    SIGINT is ignored (the parent stops the worker); the loop also ends when the parent
    is gone (re-parented), so a killed node leaves no planner behind.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        model = URDFModel(**spec)
    except Exception as exc:  # noqa: BLE001 - reported to the parent, which exits
        results.put(('error', f'{type(exc).__name__}: {exc}'))
        return
    q = np.asarray(q_true, dtype=float)
    while os.getppid() == parent:
        try:
            job = jobs.get(timeout=POLL)
        except queue.Empty:
            continue
        if job is None:
            return
        index, x0 = job
        start = time.perf_counter()
        try:
            episode = plan_episode(model, q, np.asarray(x0, dtype=float), steps)
        except Exception as exc:  # noqa: BLE001 - reported to the parent
            results.put(('error', f'{type(exc).__name__}: {exc}'))
            return
        results.put(('ok', Planned(index, np.asarray(x0, dtype=float), episode,
                                   time.perf_counter() - start)))


class EpisodeSource:
    """Episodes of ``steps`` optimal pairs, planned ``ahead`` in a worker process.

    Parameters
    ----------
    model : URDFModel
        The problem's model (rebuilt in the worker from :func:`model_spec`).
    q_true : array_like, shape (n_f,)
        Weights the episodes are optimal for.
    x0 : array_like, shape (n,)
        Start of episode 0; later starts are :func:`random_start` of the same norm.
    steps : int
        Pairs per episode.
    seed : int
        Seed of the random starts.
    ahead : int
        Episodes kept planned or in planning.

    Attributes
    ----------
    submitted : int
        Episodes handed to the worker so far.
    plan_seconds : list of float
        Planning time of each episode received, in the worker (s).
    """

    def __init__(self, model: URDFModel, q_true: Array, x0: Array, steps: int,
                 seed: int = 0, ahead: int = 2) -> None:
        self.x0 = np.asarray(x0, dtype=float)
        self.steps = int(steps)
        self.ahead = max(1, int(ahead))
        self.rng = np.random.default_rng(int(seed))
        self.submitted = 0
        self.plan_seconds: list[float] = []
        self._pending: deque[int] = deque()
        ctx = multiprocessing.get_context('spawn')
        self._jobs: Any = ctx.Queue()
        self._results: Any = ctx.Queue()
        self._proc = ctx.Process(
            target=_worker, name='sioc-episode-planner', daemon=True,
            args=(model_spec(model), [float(v) for v in q_true], self.steps, self._jobs,
                  self._results, os.getpid()))
        self._proc.start()
        self._fill()

    def _fill(self) -> None:
        while len(self._pending) < self.ahead:
            index = self.submitted
            x0 = self.x0 if index == 0 else random_start(self.x0, self.rng)
            self._jobs.put((index, x0.tolist()))
            self._pending.append(index)
            self.submitted += 1

    def poll(self) -> Planned | None:
        """The next planned episode if ready (never blocks), and one more is submitted.

        Raises
        ------
        RuntimeError
            The worker failed (its message), or ended unexpectedly.
        """
        try:
            kind, value = self._results.get_nowait()
        except queue.Empty:
            if not self._proc.is_alive():
                msg = f'the planning process ended (exit code {self._proc.exitcode})'
                raise RuntimeError(msg) from None
            return None
        if kind == 'error':
            raise RuntimeError(str(value))
        planned: Planned = value
        self._pending.popleft()
        self.plan_seconds.append(planned.seconds)
        self._fill()
        return planned

    def close(self, timeout: float = 2.0) -> None:
        """Stop the worker (after its current solve; killed if it takes over ``timeout``)."""
        if self._proc.is_alive():
            self._jobs.put(None)
            self._proc.join(timeout)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(timeout)
        self._jobs.close()
        self._results.close()
