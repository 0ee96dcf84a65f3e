"""The companion side runs without the flight-dynamics model, the SDP stack or plotting.

A companion computer installs only the ``companion`` extra (numpy, pyyaml, pymavlink and a
serial library). Each check runs in a fresh interpreter in which jsbsim, cvxpy, its
solvers, scipy and matplotlib cannot be imported at all, as on such a machine.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from guidance.gain_cache import designed_gains
from guidance.gain_file import save_design
from guidance.mission import load_mission

REPO = Path(__file__).resolve().parents[2]
HEAVY = ("jsbsim", "cvxpy", "clarabel", "scs", "scipy", "matplotlib")

BLOCKER = textwrap.dedent(
    f"""
    import importlib.abc, sys

    HEAVY = {HEAVY!r}

    class _NotInstalled(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path, target=None):
            if name.partition(".")[0] in HEAVY:
                raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
            return None

    sys.meta_path.insert(0, _NotInstalled())
    """
)


def run_without_heavy(code: str, tmp_path: Path) -> subprocess.CompletedProcess[str]:
    """Run ``code`` after the blocker, from the repository root; return the finished process."""
    script = tmp_path / "companion_check.py"
    script.write_text(BLOCKER + textwrap.dedent(code), encoding="utf-8")
    return subprocess.run(
        [sys.executable, str(script)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
        env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"},
        check=False,
    )


def test_the_blocker_really_blocks(tmp_path: Path) -> None:
    done = run_without_heavy("import cvxpy\n", tmp_path)
    assert done.returncode != 0
    assert "No module named 'cvxpy'" in done.stderr


def test_companion_room_and_guide_command_import_nothing_heavy(tmp_path: Path) -> None:
    done = run_without_heavy(
        """
        import formation_cli.guide_command
        import formation_cli.replay_command
        import mavlink_bridge.companion.link, mavlink_bridge.companion.transport
        import mavlink_bridge.companion.replay, mavlink_bridge.companion.profiles
        import mavlink_bridge.wire.messages
        loaded = sorted(
            m for m in sys.modules
            if m.partition(".")[0] in HEAVY + ("fdm", "closed_loop")
            or m.startswith("mavlink_bridge.autopilot")
        )
        print("loaded:", loaded)
        """,
        tmp_path,
    )
    assert done.returncode == 0, done.stderr
    assert "loaded: []" in done.stdout


def test_a_safety_mission_reads_its_aircraft_envelope_without_jsbsim(tmp_path: Path) -> None:
    # On an aircraft the filter needs the envelope's roll and acceleration limits (fdm's
    # envelope file): read without the flight-dynamics model installed.
    mission_path = REPO / "missions" / "j3cub-triangle-safety.yaml"
    done = run_without_heavy(
        f"""
        from guidance.mission import load_mission
        from mavlink_bridge.companion.mission_config import safety_entry_rates
        print("entry:", safety_entry_rates(load_mission({str(mission_path)!r})))
        print("heavy:", sorted(m for m in sys.modules if m.partition(".")[0] in HEAVY))
        """,
        tmp_path,
    )
    assert done.returncode == 0, done.stderr
    assert "entry: EntryRates(acceleration_m_s2=0.6" in done.stdout
    assert "heavy: []" in done.stdout


@pytest.mark.network
def test_guide_flies_an_exported_gain_file_without_the_design_stack(tmp_path: Path) -> None:
    mission_path = REPO / "missions" / "j3cub-triangle.yaml"
    mission = load_mission(mission_path)
    gains = tmp_path / "gains.json"
    save_design(mission, designed_gains(mission, tmp_path / "cache"), gains)
    # No autopilot answers on this port: the node must get as far as looking for one,
    # which needs the mission, the gain file, the link and the profile, then exit 3.
    done = run_without_heavy(
        f"""
        from formation_cli.main import main
        status = main([
            "guide", "--mission", {str(mission_path)!r}, "--agent", "1",
            "--gains", {str(gains)!r}, "--cache-dir", {str(tmp_path / "empty")!r},
            "--link", "udpout:127.0.0.1:9", "--heartbeat-timeout-s", "0.3",
        ])
        print("status:", status)
        print("heavy:", sorted(m for m in sys.modules if m.partition(".")[0] in HEAVY))
        """,
        tmp_path,
    )
    assert "status: 3" in done.stdout, done.stderr
    assert "heavy: []" in done.stdout
    assert "no HEARTBEAT" in done.stderr


def test_guide_without_gains_says_what_to_install(tmp_path: Path) -> None:
    mission_path = REPO / "missions" / "j3cub-triangle.yaml"
    done = run_without_heavy(
        f"""
        from formation_cli.main import main
        print("status:", main([
            "guide", "--mission", {str(mission_path)!r}, "--agent", "0",
            "--cache-dir", {str(tmp_path / "empty")!r}, "--link", "udpout:127.0.0.1:9",
        ]))
        """,
        tmp_path,
    )
    assert "status: 2" in done.stdout, done.stderr
    assert "formation-guidance[sim]" in done.stderr
    assert "--export" in done.stderr


def test_help_names_the_extra_of_an_unavailable_command(tmp_path: Path) -> None:
    done = run_without_heavy(
        """
        from formation_cli.main import build_parser
        build_parser().print_help()
        """,
        tmp_path,
    )
    assert done.returncode == 0, done.stderr
    assert "unavailable: needs" in done.stdout
    assert "guide" in done.stdout
