"""A node whose neighbours go silent, over real UDP: `formation guide` against the SITL.

With no ADS-B traffic in range the node flies along p at c with the formation term off
and warns; when traffic returns the formation term comes back. STAND-IN fleet
(mavlink_bridge.autopilot.standin_fleet) in a SitlThread; the node is a real subprocess.
"""

from __future__ import annotations

import math
import signal
from pathlib import Path

import pytest
from sitl_thread import SitlThread

from mavlink_bridge.autopilot.adsb import AdsbConfig
from mavlink_bridge.autopilot.sitl import SitlConfig
from mavlink_bridge.autopilot.standin_fleet import line_abreast
from mavlink_bridge.wire.modes import PlaneMode
from tests.guide_process import guide_argv, start_guide
from tests.polling import wait_until


@pytest.mark.slow
@pytest.mark.network
def test_no_neighbour_data_flies_along_p_at_c_then_resumes(tmp_path: Path) -> None:
    """Stand-in aircraft; ADS-B radius 0 hides the neighbours, then 3 km shows them."""
    fleet = line_abreast(3, spacing_m=100.0, airspeed_m_s=26.0)
    config = SitlConfig(base_port=0, speedup=5.0, adsb=AdsbConfig(radius_m=0.0, rate_hz=5.0))
    log_path = tmp_path / "guide.log"
    with SitlThread(fleet, config) as sitl:
        endpoint = sitl.runner.endpoints[0]
        with log_path.open("wb") as log:
            process = start_guide(guide_argv(sitl.ports[0]), log, log)
            try:
                wait_until(
                    lambda: "formation term off" in log_path.read_text(), 30.0, "the warning"
                )
                wait_until(lambda: endpoint.mode == PlaneMode.GUIDED, 10.0, "GUIDED")

                # Along p (east, compass 90 deg) at c (30 m/s, the stand-in's AIRSPEED_MAX).
                def along_p() -> bool:
                    command = endpoint.command(sitl.runner.fleet.time_s)
                    state = sitl.runner.fleet.state()
                    heading = math.degrees(float(state.attitude_rad[0, 2])) % 360.0
                    speed_ok = abs(command.airspeed_m_s - 30.0) <= 0.5  # the speed threshold
                    return speed_ok and abs(heading - 90.0) < 3.0

                wait_until(along_p, 30.0, "flying east at c")
                assert not endpoint.failsafe_active
                sitl.call(lambda: endpoint.params.set("ADSB_LIST_RADIUS", 3000.0))
                wait_until(lambda: "formation term on" in log_path.read_text(), 30.0, "the resume")
            finally:
                process.send_signal(signal.SIGINT)
                assert process.wait(timeout=15) == 0
    text = log_path.read_text()
    assert "flying along p at c with the formation term off" in text
