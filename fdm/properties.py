"""Every JSBSim property name used by :mod:`fdm`, as a constant.

Reading an unknown property raises ``KeyError`` in JSBSim, but writing a
misspelled one silently creates a new, unused node; so no property string is
written anywhere else, and ``tests/fdm/test_properties.py`` checks that each
name here exists on the loaded model.  Units are JSBSim's own (the suffix of
each name); :mod:`fdm.units` converts them.
"""

from __future__ import annotations

import enum

# --- initial conditions ----------------------------------------------------
IC_LATITUDE_GEOD_RAD = "ic/lat-geod-rad"
IC_LONGITUDE_RAD = "ic/long-gc-rad"
IC_ALTITUDE_MSL_FT = "ic/h-sl-ft"
IC_HEADING_TRUE_RAD = "ic/psi-true-rad"
IC_TRUE_AIRSPEED_FPS = "ic/vt-fps"
IC_FLIGHT_PATH_RAD = "ic/gamma-rad"
IC_ROLL_RAD = "ic/phi-rad"
IC_PITCH_RAD = "ic/theta-rad"
IC_ALPHA_RAD = "ic/alpha-rad"
IC_V_NORTH_FPS = "ic/vn-fps"
IC_V_EAST_FPS = "ic/ve-fps"
IC_V_DOWN_FPS = "ic/vd-fps"
IC_WIND_SPEED_FPS = "ic/vw-mag-fps"
"""Horizontal wind speed of the initial conditions."""
IC_WIND_DIRECTION_DEG = "ic/vw-dir-deg"
"""Direction the initial wind blows *towards*, clockwise from north (measured:
90 deg gives a positive ``atmosphere/wind-east-fps``)."""
IC_ROLL_RATE_RAD_S = "ic/p-rad_sec"
IC_PITCH_RATE_RAD_S = "ic/q-rad_sec"
IC_YAW_RATE_RAD_S = "ic/r-rad_sec"

# --- flight controls (normalised, -1..1; throttle and mixture 0..1) ---------
AILERON_CMD_NORM = "fcs/aileron-cmd-norm"
"""Positive rolls right."""
ELEVATOR_CMD_NORM = "fcs/elevator-cmd-norm"
"""Positive pitches nose down."""
RUDDER_CMD_NORM = "fcs/rudder-cmd-norm"
"""Positive yaws nose left."""
THROTTLE_CMD_NORM = "fcs/throttle-cmd-norm"
MIXTURE_CMD_NORM = "fcs/mixture-cmd-norm"
PITCH_TRIM_CMD_NORM = "fcs/pitch-trim-cmd-norm"
ROLL_TRIM_CMD_NORM = "fcs/roll-trim-cmd-norm"
YAW_TRIM_CMD_NORM = "fcs/yaw-trim-cmd-norm"
THROTTLE_POS_NORM = "fcs/throttle-pos-norm"
ELEVATOR_POS_NORM = "fcs/elevator-pos-norm"

# --- propulsion -----------------------------------------------------------
MAGNETO_CMD = "propulsion/magneto_cmd"
SET_RUNNING = "propulsion/set-running"
ENGINE_SET_RUNNING = "propulsion/engine/set-running"
ENGINE_RPM = "propulsion/engine/engine-rpm"

# --- position -------------------------------------------------------------
LATITUDE_GEOD_RAD = "position/lat-geod-rad"
LONGITUDE_RAD = "position/long-gc-rad"
ALTITUDE_MSL_FT = "position/h-sl-ft"

# --- velocities -----------------------------------------------------------
V_NORTH_FPS = "velocities/v-north-fps"
V_EAST_FPS = "velocities/v-east-fps"
V_DOWN_FPS = "velocities/v-down-fps"
TRUE_AIRSPEED_FPS = "velocities/vt-fps"
GROUNDSPEED_FPS = "velocities/vg-fps"
CLIMB_RATE_FPS = "velocities/h-dot-fps"
HEADING_RATE_RAD_S = "velocities/psidot-rad_sec"
"""Rate of the Euler yaw angle: the heading rate, not the ground-track rate."""
ROLL_RATE_RAD_S = "velocities/p-rad_sec"
PITCH_RATE_RAD_S = "velocities/q-rad_sec"
YAW_RATE_RAD_S = "velocities/r-rad_sec"

# --- attitude and aerodynamic angles --------------------------------------
ROLL_RAD = "attitude/phi-rad"
PITCH_RAD = "attitude/theta-rad"
HEADING_RAD = "attitude/psi-rad"
ALPHA_RAD = "aero/alpha-rad"
BETA_RAD = "aero/beta-rad"

# --- atmosphere: wind and turbulence --------------------------------------
WIND_NORTH_FPS = "atmosphere/wind-north-fps"
WIND_EAST_FPS = "atmosphere/wind-east-fps"
WIND_DOWN_FPS = "atmosphere/wind-down-fps"
TOTAL_WIND_NORTH_FPS = "atmosphere/total-wind-north-fps"
"""Steady wind plus turbulence and gusts."""
TOTAL_WIND_EAST_FPS = "atmosphere/total-wind-east-fps"
TOTAL_WIND_DOWN_FPS = "atmosphere/total-wind-down-fps"
TURBULENCE_TYPE = "atmosphere/turb-type"
TURBULENCE_WINDSPEED_20FT_FPS = "atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"
TURBULENCE_SEVERITY = "atmosphere/turbulence/milspec/severity"

# --- simulation -----------------------------------------------------------
SIM_TIME_S = "simulation/sim-time-sec"
DO_SIMPLE_TRIM = "simulation/do_simple_trim"
RANDOM_SEED = "simulation/randomseed"


class TurbulenceType(enum.IntEnum):
    """Values of :data:`TURBULENCE_TYPE` (JSBSim ``FGWinds::tType``)."""

    NONE = 0
    STANDARD = 1
    CULP = 2
    MILSPEC = 3
    """Dryden spectra per MIL-F-8785C / MIL-HDBK-1797, discretised by JSBSim."""
    TUSTIN = 4


class TrimMode(enum.IntEnum):
    """Values written to :data:`DO_SIMPLE_TRIM` (JSBSim ``TrimMode``)."""

    LONGITUDINAL = 0
    FULL = 1
    GROUND = 2


ALL_PROPERTIES: tuple[str, ...] = tuple(
    value
    for name, value in sorted(globals().items())
    if name.isupper() and isinstance(value, str) and "/" in value
)
"""Every property constant above, for the existence test."""
