"""Study files: bad input is a StudyError naming the file and the key, before any flight."""

from __future__ import annotations

import socket
from pathlib import Path
from typing import Any

import pytest
from study_files import study_data, write_study

from studies.engine import DaskExecutor, check_mission
from studies.errors import StudyError
from studies.flights import draw_inputs
from studies.spec import load_study
from tests.conftest import MISSIONS_DIR


@pytest.fixture
def tiny_study(tmp_path: Path) -> Path:
    """The study file of study_data()."""
    return write_study(tmp_path, study_data())


def _parameters(**changes: Any) -> dict[str, Any]:
    parameters = dict(study_data()["parameters"])
    parameters.update(changes)
    return parameters


@pytest.mark.parametrize(
    ("changes", "key", "words"),
    [
        # A misspelled parameter is refused with the nearest known name.
        (
            {"parameters": _parameters(gain_scal={"values": [1.0]})},
            "parameters.gain_scal",
            "gain_scale",
        ),
        # An empty range and an empty list of values.
        (
            {"parameters": _parameters(gain_scale={"range": [1.0, 1.0]})},
            "parameters.gain_scale.range",
            "empty range",
        ),
        (
            {"parameters": _parameters(speed_m_s={"values": []})},
            "parameters.speed_m_s.values",
            "empty range",
        ),
        # The unicycle has no air mass: wind needs jsbsim or memory.
        (
            {"parameters": _parameters(wind_east_m_s={"range": [0.0, 5.0]})},
            "parameters.wind_east_m_s",
            "cannot vary",
        ),
        ({"model": "xplane"}, "model", "unicycle"),
        ({"flights": 0}, "flights", ">= 1"),
        ({"mission": "nowhere.yaml"}, "mission", "no mission file"),
    ],
)
def test_bad_study_names_file_and_key(
    tmp_path: Path, changes: dict[str, Any], key: str, words: str
) -> None:
    path = write_study(tmp_path, study_data(**changes))
    with pytest.raises(StudyError) as caught:
        load_study(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: {key}:")
    assert words in message


def test_jsbsim_study_of_a_kinematic_mission_is_refused(tmp_path: Path) -> None:
    spec = load_study(write_study(tmp_path, study_data(model="jsbsim", parameters={})))
    with pytest.raises(StudyError, match=r"study\.yaml: model: .*has no aircraft section"):
        check_mission(spec)


def test_unreachable_scheduler_names_the_address() -> None:
    with socket.socket() as s:  # a free port with nothing listening on it
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    with pytest.raises(StudyError, match=f"cannot reach the Dask scheduler at {address}"):
        DaskExecutor(address, timeout_s=1.0)


def test_flight_inputs_depend_on_seed_and_index_only(tiny_study: Path) -> None:
    spec = load_study(tiny_study)
    a = draw_inputs(spec, 6, 3)
    assert a == draw_inputs(spec, 6, 3)
    assert a != draw_inputs(spec, 6, 4)
    assert a.initial_poses is not None and len(a.initial_poses) == 6
    assert 0.5 <= a.values["gain_scale"] < 2.0
    assert a.values["speed_m_s"] in (3.5, 4.5)


def test_shipped_studies_load() -> None:
    for path in sorted((MISSIONS_DIR / "studies").glob("*.yaml")):
        spec = load_study(path)
        check_mission(spec)
