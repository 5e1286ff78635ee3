"""Check 4 of the certificate: an estimate agrees with the sequence's earlier ones.

A solver's error drifts slowly along a run, so an estimate is compared with the last
:data:`AGREEMENT_WINDOW` estimates of its sequence that were precise enough to be
certified, not only with the previous one (docs/numerics.md, the certificate rule).
"""

from __future__ import annotations

import math
from collections import deque
from typing import TYPE_CHECKING

import numpy as np

from sioc_core.linalg import TINY

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from sioc_core.certificate import CertificateRule

    Array = NDArray[np.float64]

__all__ = ['AGREEMENT_WINDOW', 'Agreement']

#: Check 4 compares an estimate with this many earlier ones of its sequence.
AGREEMENT_WINDOW = 8


class Agreement:
    """The sequence's latest estimates precise enough to be certified, and the check.

    Attributes
    ----------
    earlier : deque of (ndarray, float)
        Up to :data:`AGREEMENT_WINDOW` estimates ``q̂`` with their error bounds.
    compared : bool
        The latest :meth:`factor` had an earlier estimate to compare with.
    """

    def __init__(self) -> None:
        self.earlier: deque[tuple[Array, float]] = deque(maxlen=AGREEMENT_WINDOW)
        self.compared = False

    def forget(self) -> None:
        """A new sequence: nothing earlier to agree with."""
        self.earlier.clear()

    def factor(self, q: Array, bound: float, rule: CertificateRule) -> float:
        """How far the spread to the sequence's earlier estimates exceeds the bounds.

        Returns the largest factor (at least 1) by which the spread to one of the
        :attr:`earlier` estimates exceeds the sum of the two bounds: the data's precision
        is that much worse than assumed. Only an estimate precise enough to be certified
        (bound at most ``rule.tolerance / rule.safety``) can contradict this one (on
        talos_arm FDDP data at ``th_stop`` 1e-12 an estimate 1.4e-6 off agreed with one
        of bound 1.1e-6), and a solver's error drifts slowly along a run, so the next
        estimate alone agrees (double pendulum: 35 × the bound). ``q`` joins them if it
        is precise enough.
        """
        earlier = self.earlier
        self.compared = bool(earlier)
        if not math.isfinite(bound):
            return 1.0
        size = max(float(np.linalg.norm(q)), TINY)
        factor = max((float(np.linalg.norm(q - p)) / size / max(bound + b, TINY)
                      for p, b in earlier), default=1.0)
        if bound <= rule.tolerance / rule.safety:
            earlier.append((q.copy(), bound))
        return max(1.0, factor)
