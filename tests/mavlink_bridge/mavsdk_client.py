"""MAVSDK-Python client run as a child process by the client tests.

Usage: mavsdk_client.py CONNECTION_URL. Prints key=value lines and exits 0 when the
system was discovered and position and attitude telemetry arrived.
"""

from __future__ import annotations

import asyncio
import sys

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync


async def main(url: str) -> int:
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        await mavsdk.add_any_connection(url)
        system = await mavsdk.first_autopilot(timeout_s=30.0)
        if system is None:
            print("error=no autopilot discovered")
            return 1
        print(f"system_id={await system.get_system_id()}")
        telemetry = TelemetryAsync(system)
        # Like ArduPlane SITL, the endpoint streams only what a client asks for.
        await telemetry.set_rate_position(5.0)
        await telemetry.set_rate_attitude_euler(5.0)
        await telemetry.set_rate_in_air(1.0)
        position = await asyncio.wait_for(anext(telemetry.subscribe_position()), 30.0)
        attitude = await asyncio.wait_for(anext(telemetry.subscribe_attitude_euler()), 30.0)
        mode = await asyncio.wait_for(anext(telemetry.subscribe_flight_mode()), 30.0)
        print(f"latitude_deg={position.latitude_deg}")
        print(f"longitude_deg={position.longitude_deg}")
        print(f"absolute_altitude_m={position.absolute_altitude_m}")
        print(f"roll_deg={attitude.roll_deg}")
        print(f"yaw_deg={attitude.yaw_deg}")
        in_air = await asyncio.wait_for(anext(telemetry.subscribe_in_air()), 30.0)
        armed = await asyncio.wait_for(anext(telemetry.subscribe_armed()), 30.0)
        print(f"flight_mode={mode}")
        print(f"in_air={in_air}")
        print(f"armed={armed}")
    return 0


if __name__ == "__main__":
    sys.exit(asyncio.run(main(sys.argv[1])))
