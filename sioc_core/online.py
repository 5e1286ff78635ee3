"""What the pipeline needs of an online estimator: :class:`OnlineEstimator` and :func:`batch`.

The CLI, the nodes and the bag code drive every method (SIOC, the peers, the robust and
the noisy-data estimators) through this protocol only; :func:`batch` feeds whole arrays to
one, calling ``break_sequence`` at a missing step.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Iterable, Sequence

    from numpy.typing import ArrayLike, NDArray

    from sioc_core.certificate import Verdict
    from sioc_core.models import Model
    from sioc_core.records import Estimate

    Array = NDArray[np.float64]

__all__ = ['OnlineEstimator', 'batch']


@runtime_checkable
class OnlineEstimator(Protocol):
    """What the pipeline (CLI, nodes, bags) needs of an estimator."""

    method: str
    model: Model
    n: int
    m: int
    n_f: int
    N: int
    q: Array | None
    certificate: Verdict

    @property
    def stats_keys(self) -> tuple[str, ...]:
        """The keys of ``Estimate.stats`` the method fills (docs/comparison.md)."""
        ...

    def update(self, x: ArrayLike, u: ArrayLike, step: int | None = None) -> Estimate:
        """Process one pair ``(x_k, u_k)``."""
        ...

    def reset(self) -> None:
        """Forget everything."""
        ...

    def break_sequence(self) -> None:
        """The next pair does not follow the last one."""
        ...

    def batch(self, xs: ArrayLike, us: ArrayLike,
              steps: Sequence[int] | None = None) -> list[Estimate]:
        """Run :meth:`update` over whole arrays."""
        ...


def batch(estimator: OnlineEstimator, xs: ArrayLike, us: ArrayLike,
          steps: Iterable[int] | None = None) -> list[Estimate]:
    """Feed every row of ``xs`` (K, n) and ``us`` (K, m) to ``estimator.update``.

    Parameters
    ----------
    estimator : OnlineEstimator
    xs, us : array_like
        States and controls, one row per step.
    steps : iterable of int, optional
        Step labels; a jump of more than one between consecutive labels is a missing
        step and calls ``estimator.break_sequence()`` first.

    Returns
    -------
    list of Estimate
        One record per row, as the online updates produced them.
    """
    xa = np.asarray(xs, dtype=float)
    ua = np.asarray(us, dtype=float)
    if xa.ndim != 2 or ua.ndim != 2 or xa.shape[0] != ua.shape[0]:
        msg = f'xs and us must be 2-D with the same number of rows; got {xa.shape}, {ua.shape}'
        raise ValueError(msg)
    labels = list(range(xa.shape[0])) if steps is None else [int(s) for s in steps]
    out = []
    last: int | None = None
    for x, u, k in zip(xa, ua, labels, strict=True):
        if last is not None and k != last + 1:
            estimator.break_sequence()
        out.append(estimator.update(x, u, step=k))
        last = k
    return out
