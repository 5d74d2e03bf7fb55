"""What `auvemu run` tells its operator: a start banner naming the parameter file and mission
store in use and what they changed, a status line within 100 columns (every field explained in
docs/ground-stations.md), and the loop's real-time record when it stops."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

from conftest import ROOT


def run(tmp_path, *args):
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "run", "--lockstep", "--duration", "12",
                        "--mavlink", "tcpin:127.0.0.1:0", *map(str, args)],
                       capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr
    return r.stdout.splitlines()


def test_the_banner_names_the_parameter_file_and_the_values_it_changes(tmp_path):
    """Regression: a stored parameter file in the working directory silently changed the
    controller and its gains at start-up."""
    lines = run(tmp_path)
    assert lines[1] == "auvemu: parameters: none stored in auvemu.parm; values set from a ground station will be kept there"
    assert lines[2] == "auvemu: mission: none loaded; uploads are kept in auvemu-mission.plan"
    (tmp_path / "auvemu.parm").write_text("CTL_TYPE 1\nHSM_K_SW 0.3\nHSP_SWITCH 1\n")  # HSM_K_SW: its default
    lines = run(tmp_path)
    assert lines[1] == ("auvemu: parameters: auvemu.parm changes 2 from the configuration: CTL_TYPE hosmc_paper, "
                        "HSP_SWITCH sat (1 more stored at the configuration's value)")
    many = "".join(f"SR_{s} 2\n" for s in ("ATTITUDE", "ATT_QUAT", "GLOBAL_POS", "LOCAL_POS", "VFR_HUD", "SERVO_OUT",
                                           "NAV_CTRL"))
    (tmp_path / "auvemu.parm").write_text(many)
    lines = run(tmp_path)
    assert lines[1] == ("auvemu: parameters: auvemu.parm changes 7 from the configuration; "
                        "auvemu params list --params auvemu.parm shows them")
    lines = run(tmp_path, "--params", "none", "--mission-store", "none")
    assert lines[1:3] == ["auvemu: parameters: not kept (--params none); the configuration's values",
                          "auvemu: mission: none loaded; uploads are not kept (--mission-store none)"]


def test_the_banner_names_the_mission_and_where_uploads_go(tmp_path):
    lines = run(tmp_path, "--mission", "paper_step", "--mission-store", tmp_path / "m.plan")
    # the shipped mission where the vehicle's own install keeps it (.ci/run: site-packages, not this clone)
    found = re.fullmatch(r"auvemu: mission: (\S+) \(1 item\); uploads are kept in (\S+)", lines[2])
    assert found and found.group(2) == str(tmp_path / "m.plan"), lines[2]
    named = Path(found.group(1))
    assert named.parts[-2:] == ("missions", "paper_step.yaml") and named.is_absolute()
    assert named.read_bytes() == (ROOT / "config" / "missions" / "paper_step.yaml").read_bytes()
    subprocess.run([sys.executable, "-m", "bridge.cli", "mission", "convert", "heading_steps", tmp_path / "m.plan"],
                   check=True, capture_output=True, cwd=ROOT)
    lines = run(tmp_path, "--mission-store", tmp_path / "m.plan")
    assert lines[2].startswith(f"auvemu: mission: {tmp_path / 'm.plan'}, the stored mission (")


def test_every_status_line_fits_100_columns():
    """Regression: the status line was 176 characters, with unexplained `links ... (1)` counts.
    The widest it can be: the longest mode, every node lost, overruns, the longest times."""
    from bridge.cli.console import STATUS_WIDTH, status_line

    assert STATUS_WIDTH == 100
    worst = []
    for now_s in (0.0, 12.04, 99999.9, 9_999_999.0):
        for mode in ("HEADING_HOLD", "FAILSAFE", "AUTO"):
            for lost in ([], ["rudder"], ["rudder", "nav"], ["rudder", "esc", "nav"]):
                for overruns, p99 in ((0, None), (0, 0.00019), (0, 0.0123), (0, 5.0), (7, 0.001), (123456, 0.2)):
                    for gcs in (None, 0.04, 9.96, 123.4, 1e6):
                        for hdg, sp, rud in ((None, None, 0.0), (math.radians(359.96), 0.1, math.radians(-90))):
                            line = status_line(now_s, mode, True, hdg, sp, rud, lost, overruns, p99, gcs)
                            worst.append(line)
                            assert len(line) <= STATUS_WIDTH, line
    assert max(map(len, worst)) >= 95  # the worst case is near the limit, so the test measures it
    line = status_line(12.04, "GUIDED", True, math.radians(45.2), math.radians(45), math.radians(-0.3), [], 0, 0.00019,
                       0.4)
    assert line == "   12.0s GUIDED       ARMED    hdg 045.2° sp 045.0° rud  -0.3° nodes ok loop ok 0.19ms gcs 0.4s"
    line = status_line(3.0, "HEADING_HOLD", False, None, None, 0.0, ["rudder", "nav"], 3, 0.002, None)
    assert line == "    3.0s HEADING_HOLD disarmed hdg ---.-° sp ---.-° rud  +0.0° LOST rud,nav loop 3 over gcs none"


def test_the_live_status_line_follows_the_vehicle():
    from bridge.api import Emulator
    from bridge.cli.console import STATUS_WIDTH, _status_line
    from bridge.harness.fixtures import MavClient
    from bridge.mavlink.dialect import mavlink as M

    with Emulator(mavlink=["tcpin:127.0.0.1:0"], params_file=None) as emu:
        emu.step(1.0)
        assert _status_line(emu).endswith(" nodes ok loop ok gcs none")
        c = MavClient(emu)
        c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        c.step(0.5)
        line = _status_line(emu)
        assert line.endswith(" gcs 0.5s") and len(line) <= STATUS_WIDTH
        emu.inject({"node": {"name": "nav", "silent": True}})
        emu.step(5.0)
        assert " LOST nav " in _status_line(emu)
        c.close()


def test_a_paced_run_ends_with_its_real_time_record(tmp_path):
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "run", "--speedup", "10", "--duration", "2", "--params",
                        "none", "--mission-store", "none", "--mavlink", "tcpin:127.0.0.1:0"],
                       capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert r.returncode == 0, r.stderr
    last = r.stdout.splitlines()[-1]
    assert re.match(r"auvemu: loop 100 ticks, \d+ overruns? \(\d+ late ticks?\), worst tick start ", last), last
    assert "of a 2 ms period; control at most " in last and " of its 1 ms budget (wall time at 10x)" in last


def test_a_mission_files_autopilot_value_wins_over_the_stored_file(tmp_path):
    """The mission asks for hosmc and a stored CTL_TYPE 1 (hosmc_paper) flew: the file's explicit
    autopilot: values (and the command line's) win; a warning names the stored value not used, the
    banner lists only what the stored file does change, and the stored file is left as it was."""
    import json

    (tmp_path / "auvemu.parm").write_text("CTL_TYPE 1\nHSM_BETA 2\n")
    mission = tmp_path / "m.yaml"
    mission.write_text("autopilot: {controller: hosmc}\nitems:\n  - heading: {heading_deg: 10, hold_s: 5}\n")
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "run", "--lockstep", "--mission", mission, "--start",
                        "--mission-store", "none", "--mavlink", "udpout:127.0.0.1:9", "--json"],
                       capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["controller"] == "hosmc"
    err = r.stderr.splitlines()
    assert err[0] == f"auvemu: warning: auvemu.parm: CTL_TYPE hosmc_paper is not used: {mission}: autopilot: sets hosmc"
    assert ("auvemu: parameters: auvemu.parm changes 1 from the configuration: HSM_BETA 2 (CTL_TYPE not used: the "
            "mission or the command line sets it)") in err
    assert (tmp_path / "auvemu.parm").read_text() == "CTL_TYPE 1\nHSM_BETA 2\n"
    lines = run(tmp_path, "--controller", "smc_paper")  # the command line wins as well
    assert lines[1] == ("auvemu: parameters: auvemu.parm changes 1 from the configuration: HSM_BETA 2 (CTL_TYPE not "
                        "used: the mission or the command line sets it)")
