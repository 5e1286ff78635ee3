"""The estimator node under a flood of 5,000 pairs/s stays answerable (domain 228).

``benchmarks/overload.py`` runs the node with its default executor, floods it over DDS,
calls ``~/reset`` every second and listens to ``/diagnostics`` (period 1 s). The bounds
are the issue's: no /diagnostics pause above 2.5 s (2.5 periods), every ``~/reset``
answered within 2 s, RSS below twice its value before the flood; and the pairs the node
did not estimate are reported lost (from the stamps' gaps) in its diagnostics.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[3]


def test_diagnostics_and_reset_stay_responsive_at_5000_pairs_per_s(tmp_path: Path) -> None:
    out = tmp_path / 'overload.json'
    proc = subprocess.run([sys.executable, str(ROOT / 'benchmarks' / 'overload.py'),
                           '--executors', 'default', '--duration', '6', '--domain', '228',
                           '--json', str(out)], capture_output=True, text=True, timeout=240,
                          cwd=str(ROOT), check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (row,) = json.loads(out.read_text())['rows']
    assert row['rate'] >= 4000, row  # the flood really came
    assert row['diag_max_gap_s'] <= 2.5, row
    assert row['reset_max_s'] <= 2.0 and row['resets'] >= 4, row
    assert row['rss_ratio'] < 2.0, row
    # overload: most pairs cannot be estimated; each one is either estimated or counted
    # lost (a few are unpaired halves, or across a reset, which starts a new sequence)
    assert row['processed'] < row['sent']
    accounted = row['processed'] + row['pairs_lost']
    assert 0.95 * row['sent'] <= accounted <= row['sent'], row
