"""What a newcomer meets first (issue 22, 'Output and help'): `--version`, SITL's `--home` and
`--sysid`, options neither abbreviated nor empty, the checks made before a run (matplotlib for
--plot, endpoints), the banner's endpoints, counted nouns and whole-number bounds, and `auvemu
plant` until Ctrl-C. Each line checked is the exact one a user reads."""

from __future__ import annotations

import json
import signal
import subprocess
import sys

import pytest

from conftest import ROOT

from bridge.cli import main
from bridge.cli.common import EXIT_ONE
from bridge.cli.registry import COMMANDS

QUIET_RUN = ("run", "--lockstep", "--duration", "1", "--params", "none", "--mission-store", "none")


def auvemu(*args, cwd):
    return subprocess.run([sys.executable, "-m", "bridge.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=300)


def usage_error(r, message: str, command: str = "run", usage: str = "auvemu run [options]") -> None:
    assert (r.returncode, r.stdout) == (2, "")
    assert r.stderr == f"auvemu: error: {command}: {message}; usage: {usage} (auvemu {command} --help says more)\n"


def test_version_is_the_package_metadata_and_the_commit(tmp_path):
    from importlib.metadata import version

    from autopilot.build import git_hash

    r = auvemu("--version", cwd=tmp_path)
    commit = git_hash()
    assert r.returncode == 0 and r.stdout == f"auvemu {version('auvemu')} (git {commit[:12]})\n"
    banner = auvemu(*QUIET_RUN, "--mavlink", "tcpin:127.0.0.1:0", cwd=tmp_path).stdout.splitlines()[0]
    assert banner.endswith(f"; lockstep; auvemu {version('auvemu')} (git {commit[:12]}); Ctrl-C stops")


def test_home_and_sysid_as_sitl_takes_them(tmp_path):
    """`--home -35.363,149.165` (a negative value after the option, as SITL's) and `--sysid 7`: the
    vehicle starts there and says so over MAVLink (GLOBAL_POSITION_INT, HEARTBEAT's system)."""
    from bridge.harness.emulator import Emulator

    r = auvemu(*QUIET_RUN, "--mavlink", "tcpin:127.0.0.1:0", "--home", "-35.363,149.165", "--sysid", "7", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("auvemu: vehicle: system 7, component 1, on tcpin:127.0.0.1:")
    from bridge.cli.run import _run_overrides

    class A:
        home, sysid = "-35.363,149.165", 7
    assert _run_overrides(A) == {"home.lat_deg": -35.363, "home.lon_deg": 149.165, "autopilot.mavlink.system_id": 7}
    with Emulator(overrides=_run_overrides(A), mavlink=[]) as emu:
        emu.step(1.0)
        assert emu.vehicle.sysid == 7
        lat, lon = emu.sim.frame.to_geodetic(0.0, 0.0)
        assert (round(lat, 6), round(lon, 6)) == (-35.363, 149.165)


def test_sysid_wins_over_a_stored_one_and_says_so(tmp_path):
    (tmp_path / "auvemu.parm").write_text("MAV_SYS_ID 9\n")
    r = auvemu("run", "--lockstep", "--duration", "1", "--mission-store", "none", "--mavlink", "tcpin:127.0.0.1:0",
               "--sysid", "7", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stderr == "auvemu: warning: auvemu.parm: MAV_SYS_ID 9 is not used: --sysid gives this vehicle 7\n"
    assert r.stdout.startswith("auvemu: vehicle: system 7,")
    assert (tmp_path / "auvemu.parm").read_text() == "MAV_SYS_ID 9\n"


@pytest.mark.parametrize("args, line", [
    (("--sysid", "0"), "--sysid 0: expected a MAVLink system ID in [1, 254] (255 is the ground stations')"),
    (("--sysid", "255"), "--sysid 255: expected a MAVLink system ID in [1, 254] (255 is the ground stations')"),
    (("--home", "89.5,0"), "--home 89.5,0: expected LAT,LON in degrees, latitude in [-89, 89] and longitude in "
                           "[-180, 180] (e.g. --home -35.363,149.165)"),
    (("--home", "0,180.5"), "--home 0,180.5: expected LAT,LON in degrees, latitude in [-89, 89] and longitude in "
                            "[-180, 180] (e.g. --home -35.363,149.165)"),
    (("--home", "36.8"), "--home 36.8: expected LAT,LON in degrees, latitude in [-89, 89] and longitude in "
                         "[-180, 180] (e.g. --home -35.363,149.165)"),
    (("--vehicles", "2", "--sysid", "3"), "--sysid 3: applies to one vehicle; a fleet numbers its vehicles 1..N "
                                          "(--vehicles N), or its file gives each one its sysid"),
])
def test_home_and_sysid_out_of_range_are_one_line(args, line, tmp_path):
    r = auvemu(*QUIET_RUN, *args, cwd=tmp_path)
    assert (r.returncode, r.stdout, r.stderr) == (2, "", f"auvemu: error: {line}\n")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv, message, command, usage", [
    (("run", "--speed", "2"), "unrecognized arguments: --speed 2 (did you mean --speedup?)", "run",
     "auvemu run [options]"),
    (("run", "--spedup", "2"), "unrecognized arguments: --spedup 2 (did you mean --speedup?)", "run",
     "auvemu run [options]"),
    (("mission", "paper_step", "--jso"), "unrecognized arguments: --jso (did you mean --json?)", "mission",
     "auvemu mission FILE [options] | auvemu mission convert IN OUT"),
    (("soak", "--hour", "1"), "unrecognized arguments: --hour 1 (did you mean --hours?)", "soak",
     "auvemu soak [options]"),
    (("fuzz", "--input", "5"), "unrecognized arguments: --input 5 (did you mean --inputs?)", "fuzz",
     "auvemu fuzz [options]"),
])
def test_an_option_is_never_taken_by_a_prefix_and_a_misspelt_one_gets_a_hint(argv, message, command, usage,
                                                                             tmp_path):
    """Regression: `--speed 2` ran at 2x real time (argparse took the prefix for --speedup)."""
    usage_error(auvemu(*argv, cwd=tmp_path), message, command, usage)


def test_the_campaign_parser_takes_no_prefix_either(tmp_path):
    r = auvemu("campaign", "robust_linear", "--work", "1", cwd=tmp_path)
    assert r.returncode == 2 and r.stdout == "" and r.stderr.count("\n") == 1
    assert r.stderr.startswith("auvemu: error: campaign: unrecognized arguments: --work 1 (did you mean --workers?); ")


@pytest.mark.parametrize("argv, flag, metavar, command, usage", [
    (("run", "--plot", ""), "--plot", "PNG", "run", "auvemu run [options]"),
    (("run", "--can", ""), "--can", "INTERFACE:CHANNEL", "run", "auvemu run [options]"),
    (("run", "--log-dir", ""), "--log-dir", "DIR", "run", "auvemu run [options]"),
    (("mission", "paper_step", "--log", ""), "--log", "CSV", "mission",
     "auvemu mission FILE [options] | auvemu mission convert IN OUT"),
    (("run", "--mavlink", "tcpin:127.0.0.1:0", "--mavlink", ""), "--mavlink", "URL", "run", "auvemu run [options]"),
])
def test_an_empty_value_is_refused_not_taken_for_no_option(argv, flag, metavar, command, usage, tmp_path):
    """Regression: `--plot ''`, `--log ''`, `--can ''`, `--log-dir ''` were silently ignored."""
    usage_error(auvemu(*argv, cwd=tmp_path),
                f"{flag} '': an empty value; expected {metavar} (leave the option out for its default)", command, usage)


def test_every_command_s_help_ends_with_its_exit_statuses(tmp_path):
    for name in COMMANDS:
        r = auvemu(name, "--help", cwd=tmp_path)
        assert r.returncode == 0
        text = " ".join(r.stdout.split())
        assert "Exit status: 0 " in text and "2 a usage error or a file or option refused" in text, name
        assert "130 interrupted (Ctrl-C or SIGTERM)." in text, name
        if name in EXIT_ONE:
            assert f"; 1 {EXIT_ONE[name]};" in text, name
        assert text.split("usage: ", 1)[1][0] == "a"  # its own usage (auvemu ...), not argparse's
        description = r.stdout.split("\n\n")[1]
        assert description[0].isupper() or description.startswith(f"auvemu {name} "), (name, description[:40])


def test_schema_shows_its_own_usage(tmp_path):
    assert auvemu("schema", "--help", cwd=tmp_path).stdout.startswith("usage: auvemu schema [KIND] [--out FILE]\n")


@pytest.mark.parametrize("path, line", [
    ("config/fleets/trio.yaml", "a fleet file (it lists vehicles:), not a mission or configuration; "
                                "`auvemu run --fleet FILE` runs it"),
    ("config/campaigns/nps_uncertainty.yaml", "a campaign file (it has vary:), not a mission or configuration; "
                                              "`auvemu campaign FILE` runs it"),
])
def test_a_fleet_or_campaign_file_given_as_a_mission_is_named_for_what_it_is(path, line):
    """Regression: `auvemu mission FLEETFILE` said `vehicles: unknown key (did you mean 'vehicle'?)`."""
    r = auvemu("mission", path, cwd=ROOT)
    assert (r.returncode, r.stdout, r.stderr) == (2, "", f"auvemu: error: {path}: {line}\n")


@pytest.mark.parametrize("argv", [("run", "--mission", "paper_step", "--lockstep", "--plot", "x.png"),
                                  ("mission", "paper_step", "--plot", "x.png"),
                                  ("compare", "paper_step", "--plot", "x.png")])
def test_plot_without_matplotlib_is_refused_before_the_run(argv, tmp_path, monkeypatch, capsys):
    """Regression: `run --mission ... --plot` without matplotlib failed only after the whole run."""
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # `import matplotlib` raises ImportError
    monkeypatch.chdir(tmp_path)
    assert main(list(argv)) == 2
    out, err = capsys.readouterr()
    assert (out, err) == ("", "auvemu: error: --plot x.png: plotting needs matplotlib: pip install 'auvemu[plot]'\n")
    assert list(tmp_path.iterdir()) == []


def test_the_banner_names_each_endpoint_as_given_with_its_port(tmp_path):
    """Regression: a `udpin:` endpoint was shown as `udpout:`, and `tcpin:[::1]:0` as `tcp:::1:5761`."""
    import re

    r = auvemu(*QUIET_RUN, "--mavlink", "tcpin:[::1]:0", "--mavlink", "udpin:127.0.0.1:0", "--mavlink",
               "udpout:127.0.0.1:9", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert re.match(r"auvemu: vehicle: system 1, component 1, on tcpin:\[::1\]:\d+, udpin:127\.0\.0\.1:\d+, "
                    r"udpout:127\.0\.0\.1:9; lockstep; ", r.stdout), r.stdout


@pytest.mark.parametrize("url", ["udpout:127.0.0.1:0", "udpbcast:127.255.255.255:0", "tcp:127.0.0.1:0"])
def test_an_endpoint_that_sends_to_port_0_is_refused(url, tmp_path):
    r = auvemu(*QUIET_RUN, "--mavlink", url, cwd=tmp_path)
    scheme = url.partition(":")[0]
    assert (r.returncode, r.stdout) == (2, "")
    assert r.stderr == (f"auvemu: error: --mavlink {url}: port 0 names no peer; {scheme}: sends to (or connects to) "
                        "a port, expected 1 to 65535 (port 0, any free port, is for the endpoints that listen: "
                        "tcpin:, udpin:)\n")


def test_a_refused_tcp_connection_is_one_line_and_nothing_on_stdout(tmp_path):
    """Regression: pymavlink's `[Errno 111] Connection refused sleeping` came out on stdout."""
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))  # bound, never listening: connections are refused
    port = s.getsockname()[1]
    try:
        r = auvemu(*QUIET_RUN, "--mavlink", f"tcp:127.0.0.1:{port}", cwd=tmp_path)
    finally:
        s.close()
    assert (r.returncode, r.stdout) == (2, "")
    assert r.stderr == f"auvemu: error: --mavlink tcp:127.0.0.1:{port}: cannot open: Connection refused\n"


def test_a_fleet_in_lockstep_reports_its_wall_time(tmp_path):
    """Regression: each vehicle of a fleet in lockstep reported `wall_time_s: 0.0` and `inf× real time`."""
    r = auvemu("run", "--vehicles", "2", "--lockstep", "--mission", "paper_step", "--duration", "2", "--params",
               "none", "--mission-store", "none", "--base-port", "0", "--mavlink", "udpout:127.0.0.1:9", "--json",
               "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    reports = [v["report"] for v in json.loads(r.stdout)["vehicles"]]
    assert len(reports) == 2 and all(rep["wall_time_s"] > 0 for rep in reports)
    assert reports[0]["wall_time_s"] == reports[1]["wall_time_s"]  # one clock
    from bridge.tools.report import summary_lines

    line = next(x for x in summary_lines(reports[0]) if x.startswith("time "))
    assert line.startswith("time        2.0 s simulated in ") and line.endswith("× real time)") and "inf" not in line
    assert next(x for x in summary_lines({**reports[0], "wall_time_s": 0.0}) if x.startswith("time ")) \
        == "time        2.0 s simulated in 0.00 s"


def test_counted_nouns_and_whole_number_bounds(tmp_path):
    """`1 items`, `imported 1 parameters` and `4.29497e+09` as an integer's bound, each as it now reads."""
    one = tmp_path / "one.yaml"
    one.write_text("items:\n  - heading: {heading_deg: 5, hold_s: 5}\n")
    r = auvemu("mission", "convert", one, tmp_path / "one.plan", cwd=tmp_path)
    assert r.stdout == f"wrote 1 item to {tmp_path / 'one.plan'}\n"
    (tmp_path / "set.parm").write_text("CTL_TYPE 1\n")
    r = auvemu("params", "import", "set.parm", cwd=tmp_path)
    assert r.stdout == "imported 1 parameter from set.parm into auvemu.parm\n"
    r = auvemu(*QUIET_RUN, "--mavlink", "tcpin:127.0.0.1:0", "--mission", one, cwd=tmp_path)
    assert f"auvemu: mission: {one} (1 item); uploads are not kept (--mission-store none)" in r.stdout.splitlines()
    big = tmp_path / "big.yaml"
    big.write_text("seed: 99999999999\nitems:\n  - heading: {heading_deg: 5, hold_s: 5}\n")
    r = auvemu("mission", big, cwd=tmp_path)
    assert r.stderr == f"auvemu: error: {big}: seed: 99999999999 is out of range; expected an integer in [0, 4294967295]\n"
    r = auvemu("params", "list", cwd=tmp_path)
    assert "an integer in [0, 1000000]" in r.stdout and "e+0" not in r.stdout


def test_params_import_of_a_directory_says_it_is_one(tmp_path):
    (tmp_path / "d.parm").mkdir()
    r = auvemu("params", "import", "d.parm", cwd=tmp_path)
    assert (r.returncode, r.stdout, r.stderr) == (2, "", "auvemu: error: d.parm: is a directory; expected a "
                                                         "parameter file\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.parm"]


def test_plant_runs_until_ctrl_c_without_a_duration_and_then_reports(tmp_path):
    """A hardware-in-the-loop rig runs the plant until Ctrl-C: the run ends cleanly with its report,
    and the bus is closed (python-can warned 'McastBus was not properly shut down')."""
    from mcastpeer import private_channel

    from bridge.bus.mcast import McastBus

    channel = private_channel()
    listener = McastBus(channel)  # on the plant's group: its first frame says it runs
    proc = subprocess.Popen([sys.executable, "-m", "bridge.cli", "plant", "--can", f"mcast:{channel}",
                             "--speedup", "1", "--json"], cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert listener.recv(timeout=60) is not None, "the plant sent nothing on its bus"
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        listener.shutdown()
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert proc.returncode == 0 and err == "", err
    report = json.loads(out)
    assert report["sim_time_s"] > 0 and report["loop"]["ticks"] > 0


def test_plant_usage_errors_come_before_the_bus_opens(tmp_path):
    from mcastpeer import private_channel

    r = auvemu("plant", "--can", f"mcast:{private_channel()}", "--lockstep", cwd=tmp_path)
    assert r.returncode == 2 and r.stdout == "" and r.stderr.count("\n") == 1, r.stderr
    assert r.stderr.startswith("auvemu: error: --lockstep --can mcast:") and "not properly shut down" not in r.stderr
