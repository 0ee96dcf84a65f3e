"""Step-response measures against closed-form answers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fdm.autopilot import AutopilotCommand
from fdm.response import overshoot_fraction, settling_time_s


def test_first_order_settling_time_is_tau_ln_one_over_band() -> None:
    # y = 1 - exp(-(t - 1) / tau) after a unit step at t = 1 s enters the 2 %
    # band at tau ln(50)
    tau = 0.7
    t = np.linspace(0.0, 10.0, 100_001)
    y = np.where(t >= 1.0, 1.0 - np.exp(-(t - 1.0) / tau), 0.0)
    assert math.isclose(settling_time_s(t, y, 1.0, 0.02, 1.0), tau * math.log(50.0), abs_tol=1e-3)
    assert overshoot_fraction(t, y, 0.0, 1.0, 1.0) == 0.0


def test_second_order_overshoot_is_closed_form() -> None:
    # underdamped unit step: peak overshoot exp(-zeta pi / sqrt(1 - zeta^2))
    zeta, wn = 0.4, 2.0
    wd = wn * math.sqrt(1.0 - zeta**2)
    t = np.linspace(0.0, 20.0, 200_001)
    y = 1.0 - np.exp(-zeta * wn * t) * (
        np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t)
    )
    expected = math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta**2))
    assert math.isclose(overshoot_fraction(t, y, 0.0, 1.0, 0.0), expected, rel_tol=1e-6)
    # a negative step overshoots downwards by the same fraction
    assert math.isclose(overshoot_fraction(t, -y, 0.0, -1.0, 0.0), expected, rel_tol=1e-6)


def test_never_settling_is_infinite_and_bad_input_rejected() -> None:
    t = np.linspace(0.0, 5.0, 51)
    assert settling_time_s(t, t, 0.0, 0.1, 0.0) == math.inf
    with pytest.raises(ValueError):
        settling_time_s(t, t[:-1], 0.0, 0.1, 0.0)
    with pytest.raises(ValueError):
        settling_time_s(t, t, 0.0, 0.1, 6.0)
    with pytest.raises(ValueError):
        overshoot_fraction(t, t, 1.0, 1.0, 0.0)


finite = st.floats(allow_nan=False, allow_infinity=False, min_value=-1e6, max_value=1e6)
non_finite = st.sampled_from([math.nan, math.inf, -math.inf])


@given(st.floats(min_value=1e-3, max_value=1e3), finite, finite)
def test_any_finite_command_is_accepted(v: float, h: float, omega: float) -> None:
    command = AutopilotCommand(v, h, turn_rate_ned_rad_s=omega)
    assert command.bank_rad is None and command.turn_rate_ned_rad_s == omega


@given(non_finite, st.integers(min_value=0, max_value=3))
def test_any_non_finite_field_is_rejected(bad: float, which: int) -> None:
    fields = [30.0, 400.0, 0.1]
    fields[min(which, 2)] = bad
    with pytest.raises(ValueError):
        if which == 3:
            AutopilotCommand(30.0, 400.0, bank_rad=bad)
        else:
            AutopilotCommand(fields[0], fields[1], turn_rate_ned_rad_s=fields[2])
