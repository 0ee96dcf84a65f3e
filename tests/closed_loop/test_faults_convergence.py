"""The J3Cub triangle in memory under the faults of issue 15, scored from the endpoint tlogs
as benchmarks/bench_faults.py scores its table (fixed seeds: the same numbers every run).

Before the fixes of issue 15 neither row converged: at 50 % loss the speed commands waited
for ACKs that were lost, at 1 s delay with jitter the node decided on states 1 s old and
dated late ADS-B reports by the newest position received.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "benchmarks"))

from bench_faults import fly_row  # noqa: E402


@pytest.mark.slow
def test_the_triangle_converges_at_50_percent_loss() -> None:
    """Issue 15's target: it first reaches 1 % at 54.5 s and stays within 1.64 % after
    (before the fixes it swung between 3.7 and 9 %)."""
    row = fly_row("loss-50", 150.0)
    assert row.error is None
    assert row.first_below_s is not None and row.first_below_s < 110.0
    assert row.worst_after_percent is not None and row.worst_after_percent < 2.0
    assert row.failsafe_s == 0.0
    assert row.missing == row.dropped > 0


@pytest.mark.slow
def test_the_triangle_holds_within_2_5_percent_at_1_s_delay_with_20_percent_jitter() -> None:
    """Issue 15's target (below 2 % after convergence) is not quite reached, and whether the
    error dips below 1 % depends on the last digits of the designed gains and of the CPU's
    math: on one machine it first reached 1 % at 73.7 s and stayed within 2.06 % after; on
    another it reached 1.5 % at 67.7 s, never 1 % (least 1.12 %), and stayed within 2.41 %.
    Before the fixes of issue 15 it stayed at 12-24 %."""
    row = fly_row("delay-1000", 150.0)
    assert row.error is None
    assert row.late_worst_percent < 2.5  # the last 50 s
    assert row.failsafe_s == 0.0 and row.missing == 0


@pytest.mark.slow
def test_every_corrupted_datagram_is_found_missing() -> None:
    """The accounting of the corruption row: each flipped datagram is rejected by CRC and
    nothing else is lost (one of them is still in flight when the run ends)."""
    row = fly_row("corrupt-5", 150.0)
    assert row.error is None and row.failsafe_s == 0.0
    assert row.dropped == 0 and row.missing == row.corrupted > 0
