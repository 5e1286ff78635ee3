"""The figure of ``sioc fleet --plot``: each recording's weights against the pooled band."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Sequence

    from sioc_ros.pipeline.pool import Pooled

__all__ = ['plot_fleet']


def plot_fleet(path: str | Path, rows: Sequence[dict[str, Any]], pooled: Pooled,
               labels: Sequence[str]) -> Path:
    """One panel per free weight: ``q̂ ± 2 std`` per recording tested, the pooled band.

    The recordings that differ are drawn in red; the band is the pooled estimate ± 2
    of its std, the dashed lines ± 2 std of one recording's median std (the spread a
    recording of the fleet is expected to show). Returns the file written.
    """
    import matplotlib as mpl  # noqa: PLC0415

    mpl.use('Agg')
    import matplotlib.pyplot as plt  # noqa: PLC0415

    good = [r for r in rows if not r.get('error')]
    used = [i for i in range(len(good)) if np.isfinite(pooled.distance[i])]  # tested
    free = [j for j in range(len(labels)) if pooled.std[j] > 0.0]
    q = np.array([good[i]['weights'] for i in used])
    s = np.array([good[i]['std'] for i in used])
    odd = np.array([bool(pooled.differs[i]) for i in used])
    x = np.arange(len(used))
    fig, axes = plt.subplots(len(free), 1, figsize=(9, 1.9 * len(free) + 0.8), sharex=True,
                             squeeze=False)
    for ax, j in zip(axes[:, 0], free, strict=True):
        centre, band = pooled.weights[j], 2 * pooled.std[j]
        ax.axhspan(centre - band, centre + band, color='tab:green', alpha=0.35,
                   label='pooled ± 2 std')
        spread = 2 * float(np.median(s[:, j]))
        ax.axhline(centre + spread, color='tab:green', ls='--', lw=0.8)
        ax.axhline(centre - spread, color='tab:green', ls='--', lw=0.8,
                   label='± 2 std of one recording (median)')
        for mask, colour, name in ((~odd, 'tab:blue', 'recording ± 2 std'),
                                   (odd, 'tab:red', 'differs')):
            if mask.any():
                ax.errorbar(x[mask], q[mask, j], yerr=2 * s[mask, j], fmt='o', ms=2.5,
                            lw=0.8, color=colour, label=name)
        ax.set_ylabel(labels[j])
    axes[0, 0].legend(loc='upper right', fontsize='small', ncol=2)
    axes[0, 0].set_title(f'{len(used)} recordings: weights ± 2 std and the pooled estimate '
                         f"(one cost for all {'not rejected' if pooled.homogeneous else 'rejected'}"
                         f', p = {pooled.p_value:.2g})', fontsize='medium')
    axes[-1, 0].set_xlabel('recording (results order)')
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out
