"""The fixed-lag window: the last raw pairs on the prior of everything older.

The window keeps its pairs raw, so they can be re-linearised (one Gauss–Newton pass:
:meth:`Window.relinearise`); the oldest is marginalised into the :class:`Prior` when the
window is full (GTSAM's fixed-lag smoother). ``runs`` records at which ``q̂`` the pairs
were linearised (consecutive pairs share one).
"""

from __future__ import annotations

import operator
from collections import deque
from typing import TYPE_CHECKING, Any

import numpy as np

from sioc_core.noisy.srif import back_substitute, conditional

if TYPE_CHECKING:
    from collections.abc import Callable

    from numpy.typing import NDArray

    from sioc_core.noisy.factor import PairFactor
    from sioc_core.noisy.layout import Layout
    from sioc_core.noisy.pair import Pair

    Array = NDArray[np.float64]

__all__ = ['Prior', 'Run', 'Snapshot', 'Window']


class Prior:
    """The factor at the start of the window (everything older, marginalised)."""

    __slots__ = ('Rb', 'e2', 'f', 'hi', 'lo')

    def copy(self) -> Prior:
        """An independent copy (the arrays of the box copied)."""
        out = Prior(0)
        out.Rb, out.f, out.e2 = self.Rb, self.f, self.e2
        out.lo = None if self.lo is None else self.lo.copy()
        out.hi = None if self.hi is None else self.hi.copy()
        return out

    def __init__(self, c: int) -> None:
        self.Rb = np.zeros((0, c + 1))
        self.f: Array | None = None  # f at the last marginalised pair: x of the first
        self.e2 = 0.0  # innovations of the marginalised pairs
        # the box of the q at which the marginalised pairs were linearised
        self.lo: Array | None = None
        self.hi: Array | None = None

    def add(self, q: Array) -> None:
        """A pair linearised at ``q`` is marginalised."""
        self.lo = q.copy() if self.lo is None else np.minimum(self.lo, q)
        self.hi = q.copy() if self.hi is None else np.maximum(self.hi, q)

    def distance(self, q: Array) -> float:
        """Largest relative distance from ``q`` to the box of linearisation points."""
        if self.lo is None or self.hi is None:
            return 0.0
        far = np.maximum(np.abs(q - self.lo), np.abs(self.hi - q))
        return float(np.linalg.norm(far) / np.linalg.norm(q))


class Run:
    """``count`` consecutive window pairs linearised at ``q``."""

    __slots__ = ('count', 'q')

    def __init__(self, q: Array, count: int) -> None:
        self.q, self.count = q, count


_SAVED = ('dz', 'meas', 'q', 'lam', 'point', 'f', 'elim', 'Rb', 'e2', 'dof', 'wt')
_TINY_W = 1e-300
_saved = operator.attrgetter(*_SAVED)


class Snapshot:
    """The window's linearisation, kept to undo a re-filter."""

    __slots__ = ('Rb', 'fields', 'runs')

    def __init__(self, fields: list[tuple[Any, ...]], Rb: Array, runs: deque[Run]) -> None:
        self.fields, self.Rb, self.runs = fields, Rb, runs


class Window:
    """The window's pairs, its prior, the current factor ``Rb`` and the runs.

    The marginalised pairs stay in ``history`` (at most ``history`` of them, with their
    factors) so the prior can be re-linearised (:meth:`rebuild`); older ones are in
    ``base`` for good. ``prior`` is ``base`` and ``history`` marginalised.
    """

    def __init__(self, layout: Layout, factor: PairFactor, history: int = 0) -> None:
        self.lay, self.factor, self.lin = layout, factor, factor.lin
        self.prior = Prior(layout.c)
        self.base = Prior(layout.c)
        self.cap = history
        self.history: deque[Pair] = deque()
        self.drift = Prior(0)  # the box of the history's linearisation points (lo, hi)
        self.pairs: deque[Pair] = deque()
        self.huber: float | None = None  # the Huber loss's threshold (whitened), or None
        self.runs: deque[Run] = deque()
        self.Rb = np.zeros((0, layout.c + 1))

    def __len__(self) -> int:
        return len(self.pairs)

    def set_point(self, e: Pair, dz: Array, q: Array, lam: Array, meas: bool = False) -> None:
        """Linearise ``e`` at ``(y, w) + dz``, ``q̂``, ``λ̂`` (``meas``: ``dz`` is 0)."""
        e.dz, e.q, e.lam, e.meas = dz, q, lam, meas
        if self.huber is not None:  # IRLS weights of the Huber loss at this point
            eps = np.abs(dz / self.lay.sxu)
            e.wt = None if meas else np.sqrt(np.minimum(1.0, self.huber
                                                        / np.maximum(eps, _TINY_W)))
        self.lin.evaluate(e)

    def last_f(self) -> Array | None:
        """``f`` of the newest pair (or of the prior's last): the next pair's prediction."""
        return self.pairs[-1].f if self.pairs else self.prior.f

    def append(self, e: Pair, q: Array) -> None:
        """``e`` (already stepped) joins the window, linearised at ``q``."""
        self.pairs.append(e)
        runs = self.runs
        if runs and runs[-1].q is q:
            runs[-1].count += 1
        else:
            runs.append(Run(q, 1))
        self.Rb = e.Rb

    def marginalise_oldest(self, keep: int) -> None:
        """Move the oldest pairs into the prior until ``keep`` remain."""
        prior, runs = self.prior, self.runs
        while len(self.pairs) > keep:
            old = self.pairs.popleft()
            prior.add(runs[0].q)
            runs[0].count -= 1
            if runs[0].count == 0:
                runs.popleft()
            prior.Rb, prior.f = old.Rb, old.f
            prior.e2 += old.e2
            if self.cap:
                self.drift.add(old.q)
                self.history.append(old)
                if len(self.history) > self.cap:
                    gone = self.history.popleft()
                    base = self.base
                    base.add(gone.q)
                    base.Rb, base.f = gone.Rb, gone.f
                    base.e2 += gone.e2

    def drift_of(self, theta: Array, s: float) -> float:
        """Largest distance in stds of ``θ̂`` from the history's linearisation points.

        The box of those points, measured by the current information of ``θ``: an upper
        bound on the Mahalanobis distance of any of them.
        """
        lo, hi = self.drift.lo, self.drift.hi
        n, R = self.lay.n, self.Rb[:, :-1]
        if lo is None or hi is None or R.shape[0] < R.shape[1]:
            return 0.0
        free = self.lay.free
        far = np.maximum(np.abs(theta - lo[free]), np.abs(hi[free] - theta))
        return float(np.linalg.norm(R[2 * n:, 2 * n:] @ far)) / s

    def rebuild(self, z: Array, keep: int) -> None:
        """Re-linearise the history with the window at the separator ``z`` (settled).

        One Gauss–Newton pass over every kept pair (back substitution through all their
        factors, then one forward pass from ``base``); the window is then cut back to
        ``keep`` pairs.
        """
        self.pairs.extendleft(reversed(self.history))
        self.history.clear()
        self.drift = Prior(0)
        self.prior = self.base.copy()
        self.relinearise(z, settled=True)
        self.marginalise_oldest(keep)

    def chain(self) -> None:
        """Re-run every window pair from the prior at its linearisation point."""
        Rb, f = self.prior.Rb, self.prior.f
        for e in self.pairs:
            self.factor.step(Rb, f, e)
            Rb, f = e.Rb, e.f
        self.Rb = Rb

    def smooth(self, z: Array) -> list[tuple[Array, Array]]:
        """Smoothed ``(Δz, λ̂_{k+1})`` of every window pair given the separator ``z``.

        Back substitution through the pairs' first ``n + m`` triangle rows; the costate
        one step back follows from eq. (6) at the pair's linearisation.
        """
        lay = self.lay
        n, m = lay.n, lay.m
        out: list[tuple[Array, Array]] = []
        entries = list(self.pairs)
        sep = z
        for j in range(len(entries) - 1, -1, -1):
            e = entries[j]
            eps = back_substitute(e.elim, n + m, sep)
            dz = lay.sxu * eps
            out.append((dz, sep[n:2 * n].copy()))
            if j == 0:
                break
            before = entries[j - 1]
            prev = sep.copy()
            if e.start:  # not linked: the earlier pairs' own estimate given θ
                prev[:2 * n] = conditional(before.R, before.b, prev, 0, 2 * n)
            else:
                prev[:n] = eps[:n] + (e.y - before.f) / lay.sigma_x
                if e.interior:  # eq. (6) at the pair's linearisation
                    prev[n:2 * n] = self.lin.costate(e, lay.q_of(sep), sep[n:2 * n], dz - e.dz)
                else:  # active pair: λ_k given (ξ_k, θ) from the earlier pairs
                    prev[n:2 * n] = conditional(before.R, before.b, prev, n, 2 * n)
            sep = prev
        out.reverse()
        return out

    def refit(self, pairs: list[Pair], solve: Callable[[Array, Array], Array],
              passes: int) -> Array:
        """Refill the (new) window with ``pairs`` at their measurements, Gauss–Newton.

        The pairs are linearised at ``q0`` and re-linearised ``passes`` times at the
        estimate ``solve`` gives; returns the last.
        """
        lay = self.lay
        zero = np.zeros(lay.n + lay.m)
        for e in pairs:
            self.set_point(e, zero, lay.q0, np.zeros(lay.n), meas=True)
            self.append(e, lay.q0)
        self.chain()
        z = solve(self.Rb[:, :-1], self.Rb[:, -1])
        for _ in range(passes):
            self.relinearise(z, settled=False)
            z = solve(self.Rb[:, :-1], self.Rb[:, -1])
        return z

    def relinearise(self, z: Array, settled: bool) -> None:
        """One Gauss–Newton pass: every window pair at its smoothed values and ``q̂(z)``.

        Unsettled, the pairs stay at their measurements (only ``q̂`` and ``λ̂`` move);
        when the rows there do not depend on ``λ̂`` the smoothing is skipped.
        """
        q = self.lay.q_of(z)
        self.runs = deque([Run(q, len(self.pairs))])
        if not settled and self.lin.lambda_free:
            zero = np.zeros(self.lay.n + self.lay.m)
            for e in self.pairs:
                self.set_point(e, zero, q, e.lam, meas=True)
        else:
            for e, (dz, lam) in zip(self.pairs, self.smooth(z), strict=True):
                self.set_point(e, dz if settled else np.zeros_like(dz), q, lam,
                               meas=not settled)
        self.chain()

    def profile(self, q_lin: Array) -> float:
        """Residual of the window at its own linearisation point.

        For a linear model this is the exact profile (``q`` fixed, the pairs and costates
        optimal): the merit of a Gauss–Newton pass.
        """
        n = self.lay.n
        theta = self.runs[0].q[self.lay.free] if self.runs else q_lin[self.lay.free]
        R, b = self.Rb[:, :-1], self.Rb[:, -1]
        resid = R[2 * n:, 2 * n:] @ theta - b[2 * n:]
        return sum(e.e2 for e in self.pairs) + float(resid @ resid)

    def dof(self) -> int:
        """Degrees of freedom of the window's innovations (at least 1)."""
        return max(sum(e.dof for e in self.pairs), 1)

    def snapshot(self) -> Snapshot:
        """The linearisation of every pair, to undo a re-filter."""
        return Snapshot([_saved(e) for e in self.pairs], self.Rb,
                        deque(Run(r.q, r.count) for r in self.runs))

    def restore(self, kept: Snapshot) -> None:
        """Undo to a :meth:`snapshot`."""
        self.Rb, self.runs = kept.Rb, kept.runs
        for e, vals in zip(self.pairs, kept.fields, strict=True):
            for a, v in zip(_SAVED, vals, strict=True):
                setattr(e, a, v)
