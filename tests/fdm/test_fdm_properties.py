"""Every property name in fdm.properties exists on the loaded model.

JSBSim silently creates a node for a misspelled property that is written, so
a typo would otherwise go unnoticed (the command would simply do nothing).
"""

from __future__ import annotations

import pytest

from fdm import properties as prop
from fdm.aircraft import Aircraft


def test_all_properties_collected() -> None:
    # the list the existence test runs over really holds the constants
    assert prop.THROTTLE_CMD_NORM in prop.ALL_PROPERTIES
    assert prop.TURBULENCE_SEVERITY in prop.ALL_PROPERTIES
    assert len(prop.ALL_PROPERTIES) == len(set(prop.ALL_PROPERTIES)) >= 50


@pytest.mark.parametrize("name", prop.ALL_PROPERTIES)
def test_property_exists_on_j3cub(j3cub: Aircraft, name: str) -> None:
    assert j3cub.has_property(name), f"{name} is not a property of J3Cub"


def test_misspelled_property_is_detected(j3cub: Aircraft) -> None:
    # the check above can fail: a near-miss spelling is not found
    assert not j3cub.has_property("fcs/throttle-cmd-norml")
    assert not j3cub.has_property("atmosphere/wind-north-fsp")


def test_every_state_column_has_one_property() -> None:
    from fdm.aircraft import _STATE_PROPS, Col

    assert sorted(_STATE_PROPS) == list(range(Col.COUNT))
    assert set(_STATE_PROPS.values()) <= set(prop.ALL_PROPERTIES)
