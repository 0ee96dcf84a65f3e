"""The J3Cub triangle in memory under the faults of issue 15, scored from the endpoint tlogs
as benchmarks/bench_faults.py scores its table (fixed seeds: the same numbers every run).

Before the fixes of issue 15 neither row converged: at 50 % loss the speed commands waited
for ACKs that were lost, at 1 s delay with jitter the node decided on states 1 s old and
dated late ADS-B reports by the newest position received; and at 1 s delay the gains as
designed then held the error at 2.2-2.5 %, until the node scaled its formation gain by the
measured latency.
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
    """Issue 15's target: it first reaches 1 % at 63.2 s and stays within 1.60 % after
    (54.5 s and 1.64 % on an earlier install; before the fixes it swung between 3.7 and
    9 %)."""
    row = fly_row("loss-50", 150.0)
    assert row.error is None
    assert row.first_below_s is not None and row.first_below_s < 110.0
    assert row.worst_after_percent is not None and row.worst_after_percent < 2.0
    assert row.failsafe_s == 0.0
    assert row.missing == row.dropped > 0


@pytest.mark.slow
def test_the_triangle_converges_at_1_s_delay_with_20_percent_jitter() -> None:
    """Issue 15's target: with the command latency (about 2.05 s round trip) beyond the
    mission's 1 s reference, each node flies its formation term at about half the gain
    (guidance.node.GuidanceNode.formation_gain): it first reaches 1 % at 86.0 s and stays
    within 1.02 % after (1.03-1.44 % on seeds 1-5). With the gains as designed the error
    settled at 2.2-2.5 % and on some seeds never reached 1 %; before the fixes of issue 15
    it stayed at 12-24 %."""
    row = fly_row("delay-1000", 150.0)
    assert row.error is None
    assert row.first_below_s is not None and row.first_below_s < 120.0
    assert row.worst_after_percent is not None and row.worst_after_percent < 2.0
    assert row.failsafe_s == 0.0 and row.missing == 0


@pytest.mark.slow
def test_every_corrupted_datagram_is_found_missing() -> None:
    """The accounting of the corruption row: each flipped datagram is rejected by CRC and
    nothing else is lost (one of them is still in flight when the run ends)."""
    row = fly_row("corrupt-5", 150.0)
    assert row.error is None and row.failsafe_s == 0.0
    assert row.dropped == 0 and row.missing == row.corrupted > 0
