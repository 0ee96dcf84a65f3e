"""Mission files are bounded before they are parsed: size, text, aliases, quoted values.

Each case is a file a user (or an attacker) could hand to any command that takes a
mission; each must end in a MissionError that names the file, quickly and in little
memory, never in a traceback or a multi-megabyte message.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from guidance import mission as mission_module
from guidance.errors import MissionError
from guidance.mission import MAX_MISSION_BYTES, load_mission
from tests.conftest import MISSIONS_DIR

TRIANGLE = (MISSIONS_DIR / "triangle.yaml").read_text(encoding="utf-8")


def test_an_oversized_file_is_refused_unread(tmp_path: Path) -> None:
    path = tmp_path / "huge.yaml"
    path.write_text(TRIANGLE + "# " + "x" * MAX_MISSION_BYTES + "\n", encoding="utf-8")
    with pytest.raises(MissionError, match=r"huge\.yaml: larger than 4096 KiB"):
        load_mission(path)


def test_an_alias_bomb_is_refused_before_anything_walks_it(tmp_path: Path) -> None:
    # "Billion laughs": nine levels of ten aliases each expand to 10**9 values.
    lines = ["a0: &a0 [lol, lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    for level in range(1, 10):
        refs = ", ".join([f"*a{level - 1}"] * 10)
        lines.append(f"a{level}: &a{level} [{refs}]")
    path = tmp_path / "bomb.yaml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(MissionError, match=r"bomb\.yaml: more than 1000000 values"):
        load_mission(path)


def test_a_long_bad_value_is_quoted_short(tmp_path: Path) -> None:
    # Within every limit, but a bad value of 60,000 characters: the message stays short.
    path = tmp_path / "long.yaml"
    text = TRIANGLE.replace("name: triangle", "name: [" + ", ".join(["1234567890"] * 5000) + "]")
    path.write_text(text, encoding="utf-8")
    with pytest.raises(MissionError) as caught:
        load_mission(path)
    message = str(caught.value)
    assert "long.yaml: name: expected a string" in message
    assert len(message) < 300, len(message)
    assert "characters)" in message


def test_anchors_and_aliases_of_reasonable_size_still_work(tmp_path: Path) -> None:
    data = yaml.safe_load(TRIANGLE)
    limits = data["limits"]
    text = TRIANGLE.replace("limits:", "limits: &limits", 1)
    assert "&limits" in text
    path = tmp_path / "anchored.yaml"
    path.write_text(text, encoding="utf-8")
    assert load_mission(path).law.limits.v_max_m_s == limits["v_max_m_s"]


@pytest.mark.parametrize(
    "payload",
    [
        b"\x00\x01\x02\x03binary\xff\xfe",  # NUL bytes: an executable, an image
        b"name: \xff\xfe\xfa not utf-8\n",  # no NUL, but not UTF-8 text
    ],
)
def test_a_binary_file_is_reported_as_such(tmp_path: Path, payload: bytes) -> None:
    path = tmp_path / "mission.bin"
    path.write_bytes(payload)
    with pytest.raises(MissionError, match=r"mission\.bin: .*binary file"):
        load_mission(path)


def test_a_misspelled_key_is_named_where_the_real_one_is_missing(tmp_path: Path) -> None:
    path = tmp_path / "typo.yaml"
    path.write_text(TRIANGLE.replace("gain_scale:", "gain_scael:"), encoding="utf-8")
    with pytest.raises(MissionError) as caught:
        load_mission(path)
    message = str(caught.value)
    assert "typo.yaml: guidance.gain_scale: missing" in message
    assert "gain_scael" in message


def test_an_unknown_optional_key_suggests_the_known_one(tmp_path: Path) -> None:
    path = tmp_path / "typo.yaml"
    path.write_text(TRIANGLE.replace("law:", "lwa:", 1), encoding="utf-8")
    with pytest.raises(MissionError, match=r"lwa"):
        load_mission(path)


def test_libyaml_is_used_when_pyyaml_has_it() -> None:
    if not hasattr(yaml, "CSafeLoader"):
        pytest.skip("this PyYAML was built without libyaml")
    assert mission_module._SAFE_LOADER is yaml.CSafeLoader
