"""The change detector: a run of innovations inconsistent with the noise model.

Each pair's innovation is kept as it arrived (the whitened residual of the pair given all
earlier pairs: ``χ²`` with its degrees of freedom under the noise model). For every start
``j`` among the window's pairs that arrived settled, the innovations ``S_j`` (``D_j``
degrees of freedom) from ``j`` to now are tested: ``P(χ²_D ≥ S/ŝ²)``, or the ``F`` test
against the other pairs' scale when it is estimated; an alarm when the smallest is below
``alpha`` over the number of starts, so under the model the chance that a pair raises a
false alarm is at most ``alpha``. The change point is the start with the largest
likelihood ratio of a larger noise from there on (``S − D − D ln(S/D)``), moved back over
the untested first pairs of its sequence.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy import special

if TYPE_CHECKING:
    from collections.abc import Sequence

    from sioc_core.noisy.pair import Pair

__all__ = ['change_point', 'misdeclared']

_TINY = float(np.finfo(float).tiny)


def change_point(window: Sequence[Pair], *, alpha: float, scale: str, s: float, rss: float,
                 dof: int, arrival: bool = True) -> int | None:
    """Label of the most significant start of an inconsistent run, or ``None``.

    Parameters
    ----------
    window : sequence of Pair
        The window's pairs, oldest first.
    alpha : float
        False-alarm probability per pair.
    scale : {'given', 'estimate'}
        ``estimate``: an ``F`` test against the scale of the other pairs (``rss``, ``dof``
        of the whole segment).
    s : float
        The noise scale (``given``).
    arrival : bool
        Test the innovations as the pairs arrived (default), or as they are now, in the
        window's current linearisation (the confirmation after a refit).
    """
    stats = [(e.a2, e.adof) if arrival else (e.e2, e.dof) for e in window if e.ident]
    entries = [e for e, (_, d) in zip([e for e in window if e.ident], stats, strict=True) if d > 0]
    stats = [st for st in stats if st[1] > 0]
    if not entries:
        return None
    e2 = np.array([st[0] for st in stats])[::-1].cumsum()[::-1]
    dofs = np.array([st[1] for st in stats], dtype=float)[::-1].cumsum()[::-1]
    if scale == 'given':
        scaled = e2 / (s * s)
        pvals = special.chdtrc(dofs, scaled)
    else:
        rest = rss - e2
        rest_dof = dof - dofs
        ok = (rest_dof >= 1) & (rest > 0.0)
        if not np.any(ok):
            return None
        s2 = np.where(ok, rest / np.maximum(rest_dof, 1.0), 1.0)
        scaled = e2 / s2
        pvals = np.where(ok, special.fdtrc(dofs, np.maximum(rest_dof, 1.0), scaled / dofs),
                         1.0)
    if not float(pvals.min()) < alpha / len(entries):
        return None
    # the change point: the start with the largest likelihood ratio of a larger noise
    # from there on, S − D − D·ln(S/D) (S: scaled innovations, D: their dof)
    excess = np.where(scaled > dofs,
                      scaled - dofs - dofs * np.log(np.maximum(scaled, _TINY) / dofs), 0.0)
    start = entries[int(np.argmax(excess))]
    pairs = list(window)
    i = pairs.index(start)
    while i > 0 and not pairs[i].start and not (pairs[i - 1].ident and pairs[i - 1].adof):
        i -= 1  # back over the untested pairs that begin its sequence
    return pairs[i].label


def misdeclared(window: Sequence[Pair], start: int, *, a2: float, adof: int, s: float,
                level: float, factor: float) -> float | None:
    """The noise factor ``sqrt(RSS/dof)`` if the pairs before ``start`` disagree already.

    ``None`` unless the residuals before ``start`` (``a2``, ``adof``: every innovation of
    the segment as it arrived, and their dof) have a ``χ²`` p-value below
    ``level`` and a noise factor of at least ``factor``.

    A change of the weights leaves the pairs before it consistent; a misdeclared noise
    makes every pair inconsistent, so the alarm is the wrong diagnosis.
    """
    after = [e for e in window if e.label >= start]
    rest = a2 - sum(e.a2 for e in after)  # the innovations as they arrived
    rest_dof = adof - sum(e.adof for e in after)
    if rest_dof < 1 or special.chdtrc(rest_dof, rest / (s * s)) >= level:
        return None
    found = float(np.sqrt(rest / rest_dof)) / s
    return found if found >= factor else None
