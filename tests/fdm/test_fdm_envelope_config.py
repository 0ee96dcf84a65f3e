"""Envelope files and the wind configuration."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import pytest

from fdm.autopilot import AutopilotGains
from fdm.config import WindConfig
from fdm.envelope import load_envelope
from fdm.errors import ConfigError, ModelNotFoundError
from fdm.gains import load_gains


def test_j3cub_envelope_matches_measured_limits() -> None:
    env = load_envelope("J3Cub")
    assert (env.v_min_m_s, env.v_max_m_s) == (24.0, 38.0)
    assert env.omega_max_rad_s == 0.15
    assert math.radians(30.0) <= env.bank_limit_rad <= math.radians(35.0)
    # 0.15 rad/s at the top speed must fit inside the bank limit
    assert math.atan(0.15 * env.v_max_m_s / 9.80665) <= env.bank_limit_rad
    assert env.omega_max_at_rad_s(30.0) == 0.15
    assert math.isclose(
        env.omega_max_at_rad_s(100.0), 9.80665 * math.tan(env.bank_limit_rad) / 100.0
    )


def test_unknown_key_is_rejected_naming_file_and_key(tmp_path: Path) -> None:
    path = tmp_path / "Foo.yaml"
    path.write_text(
        "model: Foo\nv_min_m_s: 20\nv_max_m_s: 30\nomega_max_rad_s: 0.1\n"
        "bank_limit_deg: 30\nbank_rate_limit_deg_s: 20\nclimb_rate_limit_m_s: 2\n"
        "acceleration_limit_m_s2: 0.5\nv_max_ms: 31\n"
    )
    with pytest.raises(ConfigError, match=r"Foo\.yaml.*'v_max_ms'"):
        load_envelope("Foo", (tmp_path,))


def test_inverted_speed_range_is_rejected(tmp_path: Path) -> None:
    path = tmp_path / "Foo.yaml"
    path.write_text(
        "model: Foo\nv_min_m_s: 30\nv_max_m_s: 20\nomega_max_rad_s: 0.1\n"
        "bank_limit_deg: 30\nbank_rate_limit_deg_s: 20\nclimb_rate_limit_m_s: 2\n"
        "acceleration_limit_m_s2: 0.5\n"
    )
    with pytest.raises(ConfigError, match="v_min_m_s"):
        load_envelope("Foo", (tmp_path,))


def test_missing_envelope_names_model() -> None:
    with pytest.raises(ModelNotFoundError, match="NoSuchPlane"):
        load_envelope("NoSuchPlane")


@pytest.mark.parametrize(
    "kwargs",
    [
        {"wind_north_m_s": math.nan},
        {"wind_east_m_s": math.inf},
        {"turbulence_severity": 8},
        {"turbulence_severity": -1},
        {"turbulence_windspeed_20ft_m_s": -1.0},
    ],
)
def test_wind_config_rejects_bad_values(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        WindConfig(**kwargs)  # type: ignore[arg-type]


@dataclass(frozen=True)
class _Turbulence:
    severity: int
    windspeed_20ft_m_s: float


@dataclass(frozen=True)
class _MissionWind:
    north_m_s: float
    east_m_s: float
    down_m_s: float
    turbulence: _Turbulence | None


def test_wind_from_mission_shape() -> None:
    wind = WindConfig.from_mission(_MissionWind(1.0, -2.0, 0.5, _Turbulence(3, 7.7)))
    assert wind == WindConfig(1.0, -2.0, 0.5, 3, 7.7)
    assert wind.has_turbulence
    assert not WindConfig.from_mission(None).has_turbulence
    assert WindConfig.from_mission(_MissionWind(1.0, 0.0, 0.0, None)).turbulence_severity == 0


_FOO = (
    "model: Foo\nv_min_m_s: 20\nv_max_m_s: 30\nomega_max_rad_s: 0.1\n"
    "bank_limit_deg: 30\nbank_rate_limit_deg_s: 20\nclimb_rate_limit_m_s: 2\n"
    "acceleration_limit_m_s2: 0.5\n"
)


def test_gains_section_overrides_defaults(tmp_path: Path) -> None:
    (tmp_path / "Foo.yaml").write_text(
        _FOO + "autopilot_gains:\n  roll_kp: 2.5\n  yaw_rate_kd: 1\n"
    )
    gains = load_gains("Foo", (tmp_path,))
    assert (gains.roll_kp, gains.yaw_rate_kd) == (2.5, 1.0)
    assert gains.pitch_kp == AutopilotGains().pitch_kp
    assert load_envelope("Foo", (tmp_path,)).v_max_m_s == 30.0  # the section does not upset it
    assert load_gains("J3Cub") == AutopilotGains()  # J3Cub flies the defaults


def test_unknown_gain_is_rejected_naming_file_and_key(tmp_path: Path) -> None:
    (tmp_path / "Foo.yaml").write_text(_FOO + "autopilot_gains:\n  roll_kpp: 2.5\n")
    with pytest.raises(ConfigError, match=r"Foo\.yaml.*autopilot_gains\.roll_kpp"):
        load_gains("Foo", (tmp_path,))
