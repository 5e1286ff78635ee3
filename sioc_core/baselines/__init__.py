"""Peer IOC methods behind the SIOC interface: ``molloy2020``, ``jin2021``, ``batch``.

Each is a :class:`sioc_core.base.CycleEstimator` (``update``, ``reset``,
``break_sequence``, ``batch``, ``from_params``), so the CLI, the nodes and the comparison
suite run them as they run SIOC. All use the paper's
per-pair blocks (Cao, Luo, Quan 2023, eqs. 7-9), in the unknowns ``s_k = [λ_{k+1}; q]``::

    S_k = [fu(k)ᵀ  Fu(k)ᵀ]                  (m, N)  stationarity at k (needs u_k interior)
    M_k = [[fx(k)ᵀ, Fx(k)ᵀ], [0, I]]        (N, N)  M_k s_k = s_{k-1} (costate, always)

Constraints (the eq. 18 analogue of each method): stationarity rows enter only at
inactive times. ``molloy2020`` propagates its costate map through active times, as its
paper does (valid for trajectories that are optimal *with* the constraint).
``jin2021`` and ``batch`` end their segment / window at an active time and start afresh
at the next inactive one, as SIOC's eq. (18) does: on data from a clipped controller
(the paper's simulation 2) the costate equation does not hold at clipped steps, so no
constraint may be carried across them.

- :class:`Molloy2020`: Molloy, Ford, Perez, "Online inverse optimal control for
  control-constrained discrete-time systems on finite and infinite horizons",
  Automatica 120 (2020) 109109. Costate map propagated forward (needs ``∂f/∂x``
  invertible), Gram matrix of the stationarity rows, identified when the reduced Gram
  matrix is positive definite.
- :class:`Jin2021`: Jin, Kulić, Mou, Hirche, "Inverse optimal control from incomplete
  trajectory observations", IJRR 40 (2021). Recovery matrix
  ``H(t, l+1) = [H(t, l); S_{t+l-1}] M_{t+l}``, stop on ``κ = σ_{N-1}/σ_N ≥ γ``.
- :class:`BatchPMP`: Molloy, Ford, Perez, "Finite-horizon inverse optimal control for
  discrete-time nonlinear systems", Automatica 87 (2018) 442-446, over a sliding window:
  stack the stationarity rows of the last ``W`` pairs, minimise ``‖R s‖`` under the
  normalisation.

The cycles of ``molloy2020`` and ``jin2021`` restart after each identification, as the
SIOC paper's comparison does (its Fig. 2 plots the steps per cycle of Molloy's method);
the restart keeps the information SIOC keeps (its ``H_k``: the stationarity rows of the
last two pairs), so steps per cycle are compared on equal terms.

Record fields: ``dim`` is the method's own null-space dimension (documented per class);
``stats`` holds the method's own decision statistic and residual (``kappa``,
``margin``, ``sigma_ratio``; ``rel_residual``: docs/comparison.md). ``certified``
follows the one documented rule (:mod:`sioc_core.certificate`): the peers supply no
error bound, so it is false, with that reason in ``certificate``.
"""

from __future__ import annotations

from sioc_core.baselines.batch import BatchPMP
from sioc_core.baselines.jin2021 import Jin2021
from sioc_core.baselines.molloy2020 import Molloy2020
from sioc_core.baselines.rows import solve_rows

__all__ = ['BatchPMP', 'Jin2021', 'Molloy2020', 'solve_rows']
