"""Losing a member, end to end over MAVLink in memory: agent 3 falls silent (its telemetry
no longer reaches the shared network: a links.faults cut window), the other five switch to
the gains of the formation without it and form that sub-formation; when it is heard again
the full gains come back and the full formation re-forms."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from closed_loop.mavlink_memory import memory_network
from closed_loop.mission_fleet import enu_state
from guidance.gain_cache import designed_gains
from guidance.member_loss import reduced_problem
from guidance.metrics import fit_formation
from guidance.mission import LinkFault, LinksConfig, load_mission
from mavlink_bridge.companion.link import LinkPhase
from tests.conftest import MISSIONS_DIR

LOST = 3
CUT_S = (20.0, 140.0)
"""Agent 3's shared-network uplink is cut in this window of simulated time, s."""


@pytest.mark.slow
def test_the_rest_form_the_sub_formation_and_the_full_one_re_forms(tmp_path: Path) -> None:
    mission = load_mission(MISSIONS_DIR / "j3cub-triangle-member-loss.yaml")
    cut = LinkFault(link="shared", direction="up", agents=(LOST,), cuts_s=(CUT_S,))
    mission = dataclasses.replace(mission, links=LinksConfig(faults=(cut,)))
    design = designed_gains(mission, tmp_path / "gains")
    network = memory_network(mission, design, link_settings={"neighbours": "telemetry"})
    assert mission.aircraft is not None
    origin = mission.aircraft.origin
    sub_formation, _, kept = reduced_problem(mission.formation, mission.graph, LOST)

    def positions() -> np.ndarray:
        return enu_state(network.fleet.state(), origin).position_m[:, :2]

    network.run(CUT_S[0] + 5.0)
    assert all(link.phase is LinkPhase.STEERING for link in network.links)
    assert all(link.node.flying_without is None for link in network.links)
    network.run(CUT_S[1] - network.time_s - 0.5)
    others = [network.links[i].node for i in kept]
    assert all(node.flying_without == LOST for node in others)
    assert network.links[LOST].node.flying_without is None  # it still hears everyone
    sub_error = float(fit_formation(positions()[list(kept)], sub_formation, True).relative_error[0])
    assert sub_error < 0.01
    network.run(130.0)
    assert all(link.node.flying_without is None for link in network.links)
    full_error = float(fit_formation(positions(), mission.formation, True).relative_error[0])
    assert full_error < 0.01
