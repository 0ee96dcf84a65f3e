"""`formation guide` without the signing key of a signing autopilot says why it never
steered (issue 15: it logged only "limits not reported" and exited 0, silently refused).

A stand-in SITL with a signing key on 127.0.0.1 (free port) in this process; the guide a
real process without the key, stopped with SIGINT once it has given up on the limits.
"""

from __future__ import annotations

import signal
import subprocess
from pathlib import Path

import pytest

from mavlink_bridge.autopilot.sitl import SitlConfig
from mavlink_bridge.autopilot.standin_fleet import line_abreast
from tests.guide_process import TRIANGLE, guide_argv, start_guide
from tests.mavlink_bridge.sitl_thread import SitlThread
from tests.polling import wait_until


@pytest.mark.network
def test_a_guide_without_the_key_says_why_it_never_steered(tmp_path: Path) -> None:
    key = tmp_path / "signing.key"
    key.write_text("a passphrase the guide does not know\n", encoding="utf-8")
    stderr_path = tmp_path / "guide.err"
    config = SitlConfig(base_port=0, speedup=2.0, signing_key_file=key)
    with SitlThread(line_abreast(1), config) as sitl, stderr_path.open("w") as stderr:
        guide = start_guide(guide_argv(sitl.ports[0]), subprocess.DEVNULL, stderr)
        try:
            wait_until(
                lambda: (
                    "limits not reported" in stderr_path.read_text() or guide.poll() is not None
                ),
                60.0,
                "the guide to give up on the limits",
            )
            guide.send_signal(signal.SIGINT)
            guide.wait(timeout=30)
        finally:
            if guide.poll() is None:
                guide.kill()
                guide.wait()
    text = stderr_path.read_text()
    assert guide.returncode == 4, text[-2000:]  # not 0, as if all went well
    line = next((x for x in text.splitlines() if "never steered:" in x), None)
    assert line is not None, text[-2000:]
    assert "signed packets while this node has no signing key" in line
    assert "pass --signing-key" in line
    assert "mode not engaged: the autopilot is in CRUISE, not GUIDED" in line


@pytest.mark.network
def test_a_guide_signs_with_the_missions_key_file(tmp_path: Path) -> None:
    # formation sitl signs with the mission's links.signing_key_file; formation run starts
    # its guides without --signing-key, so they must read the same file (they did not).
    key = tmp_path / "signing.key"
    key.write_text("the mission's passphrase\n", encoding="utf-8")
    mission = tmp_path / "mission.yaml"
    mission.write_text(
        TRIANGLE.read_text(encoding="utf-8") + f"links:\n  signing_key_file: {key}\n",
        encoding="utf-8",
    )
    stdout_path = tmp_path / "guide.out"
    config = SitlConfig(base_port=0, speedup=2.0, signing_key_file=key)
    with (
        SitlThread(line_abreast(1), config) as sitl,
        stdout_path.open("w") as stdout,
        (tmp_path / "guide.err").open("w") as stderr,
    ):
        guide = start_guide(guide_argv(sitl.ports[0], mission=mission), stdout, stderr)
        try:
            wait_until(
                lambda: "agent 0 steering" in stdout_path.read_text() or guide.poll() is not None,
                60.0,
                "the guide to steer",
            )
            assert guide.poll() is None, (tmp_path / "guide.err").read_text()[-2000:]
            guide.send_signal(signal.SIGINT)
            guide.wait(timeout=30)
        finally:
            if guide.poll() is None:
                guide.kill()
                guide.wait()
    assert "agent 0 steering" in stdout_path.read_text()
    assert guide.returncode == 0
