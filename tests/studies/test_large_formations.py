"""The shipped jittered-grid missions are what studies/large_formations.py generates."""

from __future__ import annotations

import pytest
import yaml

from studies.large_formations import MISSIONS_DIR, mission_data


@pytest.mark.parametrize(("n", "duration_s"), [(20, 300.0), (100, 600.0)])
def test_shipped_mission_equals_generated(n: int, duration_s: float) -> None:
    shipped = yaml.safe_load((MISSIONS_DIR / f"grid-jittered-{n}.yaml").read_text("utf-8"))
    # Round-tripped through YAML as the generator writes it, so floats compare exactly.
    generated = yaml.safe_load(yaml.safe_dump(mission_data(n, 11, duration_s), sort_keys=False))
    assert generated == shipped
