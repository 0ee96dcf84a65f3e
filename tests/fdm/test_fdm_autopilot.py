"""The autopilot as pure logic: commands, limits and closed-form references.

No JSBSim here: the autopilot is fed synthetic states and a fake clock.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fdm.aircraft import TrimTable
from fdm.autopilot import Autopilot, AutopilotCommand, AutopilotInput
from fdm.envelope import Envelope

G = 9.80665

ENVELOPE = Envelope(
    model="Test",
    v_min_m_s=24.0,
    v_max_m_s=38.0,
    omega_max_rad_s=0.15,
    bank_limit_rad=math.radians(30.0),
    bank_rate_limit_rad_s=math.radians(20.0),
    climb_rate_limit_m_s=3.0,
    acceleration_limit_m_s2=0.6,
)
TRIM = TrimTable(
    model="Test",
    altitude_msl_m=400.0,
    airspeed_m_s=np.array([20.0, 30.0, 40.0]),
    throttle=np.array([0.5, 0.6, 0.8]),
    elevator=np.array([-0.4, 0.1, 0.4]),
    pitch_rad=np.array([0.08, 0.0, -0.05]),
)
RATE_HZ = 30.0


def level_state(n: int, airspeed_m_s: float = 30.0, roll_rad: float = 0.0) -> AutopilotInput:
    zeros = np.zeros(n)
    return AutopilotInput(
        airspeed_m_s=np.full(n, airspeed_m_s),
        altitude_msl_m=np.full(n, 400.0),
        climb_rate_m_s=zeros,
        roll_rad=np.full(n, roll_rad),
        pitch_rad=zeros,
        roll_rate_rad_s=zeros,
        pitch_rate_rad_s=zeros,
        yaw_rate_rad_s=zeros,
        heading_rate_rad_s=zeros,
        sideslip_rad=zeros,
    )


def make_autopilot(n: int = 2) -> Autopilot:
    ap = Autopilot(n, ENVELOPE, TRIM, rate_hz=RATE_HZ)
    ap.reset(np.full(n, 30.0), np.full(n, 0.6), 0.0)
    for i in range(n):
        ap.set_command(i, AutopilotCommand(30.0, 400.0, turn_rate_ned_rad_s=0.0))
    return ap


# ---- the command type ------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs",
    [
        {"airspeed_m_s": math.nan, "altitude_msl_m": 400.0, "turn_rate_ned_rad_s": 0.0},
        {"airspeed_m_s": 30.0, "altitude_msl_m": math.inf, "turn_rate_ned_rad_s": 0.0},
        {"airspeed_m_s": 30.0, "altitude_msl_m": 400.0, "turn_rate_ned_rad_s": math.nan},
        {"airspeed_m_s": 30.0, "altitude_msl_m": 400.0, "bank_rad": -math.inf},
        {"airspeed_m_s": 30.0, "altitude_msl_m": 400.0},  # neither form
        {
            "airspeed_m_s": 30.0,
            "altitude_msl_m": 400.0,
            "turn_rate_ned_rad_s": 0.1,
            "bank_rad": 0.2,
        },
        {"airspeed_m_s": -5.0, "altitude_msl_m": 400.0, "turn_rate_ned_rad_s": 0.0},
    ],
)
def test_bad_command_is_a_value_error(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        AutopilotCommand(**kwargs)


def test_command_is_frozen() -> None:
    command = AutopilotCommand(30.0, 400.0, bank_rad=0.2)
    with pytest.raises(AttributeError):
        command.bank_rad = 0.3  # type: ignore[misc]


# ---- references ---------------------------------------------------------------------
def run_cycles(ap: Autopilot, state: AutopilotInput, cycles: int, t0: float = 0.0) -> float:
    """Update at t0, t0 + 1/rate, ...; returns the time of the next cycle."""
    for k in range(cycles):
        ap.update(state, t0 + k / RATE_HZ)
    return t0 + cycles / RATE_HZ


def test_bank_from_turn_rate_is_coordinated_turn_formula() -> None:
    ap = make_autopilot(2)
    ap.set_command(0, AutopilotCommand(30.0, 400.0, turn_rate_ned_rad_s=0.1))
    ap.set_command(1, AutopilotCommand(30.0, 400.0, turn_rate_ned_rad_s=-0.05))
    # heading rate measured equal to the command, so no integral correction
    state = level_state(2)
    state = AutopilotInput(**{**state.__dict__, "heading_rate_rad_s": np.array([0.1, -0.05])})
    run_cycles(ap, state, 90)
    assert ap.targets is not None
    expected = np.arctan(np.array([0.1, -0.05]) * 30.0 / G)
    assert np.allclose(ap.targets.bank_ref_rad, expected, atol=1e-9)


def test_bank_reference_is_rate_limited_then_angle_limited() -> None:
    ap = make_autopilot(1)
    ap.set_command(0, AutopilotCommand(30.0, 400.0, bank_rad=math.radians(60.0)))
    state = level_state(1)
    run_cycles(ap, state, 15)  # 0.5 s
    assert ap.targets is not None
    assert math.isclose(ap.targets.bank_ref_rad[0], math.radians(20.0) * 0.5, rel_tol=1e-9)
    run_cycles(ap, state, 90, t0=0.5)
    assert ap.targets is not None
    assert math.isclose(ap.targets.bank_ref_rad[0], math.radians(30.0), rel_tol=1e-12)


def test_turn_rate_is_clamped_to_envelope() -> None:
    ap = make_autopilot(1)
    ap.set_command(0, AutopilotCommand(30.0, 400.0, turn_rate_ned_rad_s=1.0))
    state = level_state(1)
    state = AutopilotInput(**{**state.__dict__, "heading_rate_rad_s": np.array([0.15])})
    run_cycles(ap, state, 120)
    assert ap.targets is not None
    assert math.isclose(ap.targets.bank_ref_rad[0], math.atan(0.15 * 30.0 / G), rel_tol=1e-9)


def test_airspeed_reference_ramps_and_is_clamped() -> None:
    ap = make_autopilot(1)
    ap.set_command(0, AutopilotCommand(50.0, 400.0, turn_rate_ned_rad_s=0.0))  # above v_max
    state = level_state(1)
    run_cycles(ap, state, 30)  # 1 s at 0.6 m/s^2
    assert ap.targets is not None
    assert math.isclose(ap.targets.airspeed_ref_m_s[0], 30.6, rel_tol=1e-9)
    run_cycles(ap, state, 30 * 30, t0=1.0)
    assert ap.targets is not None
    assert ap.targets.airspeed_ref_m_s[0] == 38.0


def test_outputs_saturate_and_stay_in_range() -> None:
    ap = make_autopilot(1)
    ap.reset(np.array([24.0]), np.array([0.5]), 0.0)
    ap.set_command(0, AutopilotCommand(24.0, 2000.0, bank_rad=0.5))
    state = level_state(1, airspeed_m_s=24.0, roll_rad=-0.5)
    for k in range(300):
        out = ap.update(state, k / RATE_HZ)
        for value in (out.aileron, out.elevator, out.rudder):
            assert np.all(np.abs(value) <= 1.0)
        assert np.all((out.throttle >= 0.0) & (out.throttle <= 1.0))
    # far below the commanded altitude and rolled left: full climb rate, nose
    # up to the pitch limit, full right aileron
    assert ap.targets is not None
    assert math.isclose(ap.targets.climb_rate_cmd_m_s[0], 3.0)
    assert math.isclose(ap.targets.pitch_cmd_rad[0], ap.gains.pitch_limit_rad)
    assert out.elevator[0] < 0.0
    assert out.aileron[0] == 1.0


@pytest.mark.parametrize(
    ("airspeed_m_s", "target_m", "expected_m_s"),
    [
        (30.0, 500.0, 3.0),  # on speed: the full climb rate
        (28.5, 500.0, 1.5),  # 1.5 m/s slow: half of it
        (27.0, 500.0, 0.0),  # 3 m/s slow: no climb (height is traded for speed)
        (33.0, 300.0, 0.0),  # 3 m/s fast: no descent
        (27.0, 300.0, -3.0),  # slow while descending: unrestricted
    ],
)
def test_energy_protection_limits_climb_and_descent(
    airspeed_m_s: float, target_m: float, expected_m_s: float
) -> None:
    ap = make_autopilot(1)
    ap.set_command(0, AutopilotCommand(30.0, target_m, turn_rate_ned_rad_s=0.0))
    ap.update(level_state(1, airspeed_m_s=airspeed_m_s), 0.0)
    assert ap.targets is not None
    assert math.isclose(ap.targets.climb_rate_cmd_m_s[0], expected_m_s, abs_tol=1e-9)


def test_anti_windup_recovers_quickly() -> None:
    # after 10 s of saturated aileron, the aileron leaves saturation at once
    # when the error reverses, instead of unwinding a large integral
    ap = make_autopilot(1)
    ap.set_command(0, AutopilotCommand(30.0, 400.0, bank_rad=0.5))
    t = run_cycles(ap, level_state(1, roll_rad=-0.5), 300)
    out = ap.update(level_state(1, roll_rad=0.6), t)
    assert out.aileron[0] < 0.0


def test_throttle_is_rate_limited() -> None:
    ap = make_autopilot(1)
    ap.set_command(0, AutopilotCommand(38.0, 400.0, turn_rate_ned_rad_s=0.0))
    out = ap.update(level_state(1, airspeed_m_s=24.0), 0.0)
    assert out.throttle[0] <= 0.6 + 1.0 / RATE_HZ + 1e-12


def test_time_must_increase_and_shapes_are_checked() -> None:
    ap = make_autopilot(2)
    ap.update(level_state(2), 1.0)
    with pytest.raises(ValueError, match="increase"):
        ap.update(level_state(2), 1.0)
    with pytest.raises(ValueError, match=r"\(2,\)"):
        ap.update(level_state(3), 2.0)
    with pytest.raises(IndexError):
        ap.set_command(2, AutopilotCommand(30.0, 400.0, turn_rate_ned_rad_s=0.0))


def test_trim_table_is_validated_and_read_only() -> None:
    with pytest.raises(ValueError, match="increasing"):
        TrimTable("T", 0.0, np.array([30.0, 20.0]), np.ones(2), np.ones(2), np.ones(2))
    with pytest.raises(ValueError, match="elevator"):
        TrimTable("T", 0.0, np.array([20.0, 30.0]), np.ones(2), np.ones(3), np.ones(2))
    with pytest.raises(ValueError):
        TRIM.throttle[0] = 0.9
