"""The command line as a newcomer meets it: options in any order, one-line usage errors that show
the command's own usage, help texts and defaults for every option, parameter files named and
typed the way ground stations name them, and conversions that say what they leave out."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from autopilot.params import PARAMS
from conftest import ROOT


def auvemu(*args, cwd=ROOT, check=True):
    r = subprocess.run([sys.executable, "-m", "bridge.cli", *map(str, args)], capture_output=True, text=True,
                       cwd=cwd, timeout=300)
    if check:
        assert r.returncode == 0, r.stderr
    return r


def one_line_error(r) -> str:
    assert r.returncode == 2, r
    assert r.stdout == ""
    lines = r.stderr.splitlines()
    assert len(lines) == 1, r.stderr  # argparse's own errors printed a usage and then the error
    return lines[0]


@pytest.mark.parametrize("order", [
    ("params", "export", "--all", "{f}.parm", "--params", "none"),
    ("params", "export", "{f}.parm", "--all", "--params", "none"),
    ("params", "--params", "none", "export", "--all", "{f}.parm"),
])
def test_options_and_operands_in_any_order(tmp_path, order):
    """Regression: `auvemu params export --all all.parm` failed with `unrecognized arguments`."""
    f = tmp_path / "all"
    r = auvemu(*(a.format(f=f) for a in order))
    assert r.stdout == f"wrote {len(PARAMS)} parameters to {f}.parm (mavproxy format)\n"
    assert f.with_suffix(".parm").read_text().startswith("# auvemu parameters (MAVProxy/ArduPilot .parm format)\n")


def test_an_option_with_a_value_before_the_file(tmp_path):
    """Regression: `auvemu params export --format qgc q.txt` failed the same way."""
    q = tmp_path / "q.txt"
    r = auvemu("params", "export", "--format", "qgc", q, "--params", "none", "--all")
    assert r.stdout == f"wrote {len(PARAMS)} parameters to {q} (qgc format)\n"
    assert q.read_text().startswith("# Onboard parameters for Vehicle 1\n")
    r = auvemu("mission", "--json", "paper_step", "--rate", "50")  # the mission's FILE after its options
    assert '"rate_hz": 50' in r.stdout


@pytest.mark.parametrize("args, expected", [
    (("params", "export", "--format", "qq", "x.parm"),
     "auvemu: error: params: argument --format: invalid choice: 'qq' (choose from 'mavproxy', 'qgc'); usage: "
     "auvemu params list [--params FILE] | auvemu params export FILE [--params FILE] [--format mavproxy|qgc] [--all] "
     "| auvemu params import FILE [--params FILE] (auvemu params --help says more)"),
    (("params", "export", "a.parm", "b.parm"),
     "auvemu: error: params: unrecognized arguments: b.parm; usage: auvemu params list [--params FILE] | "
     "auvemu params export FILE [--params FILE] [--format mavproxy|qgc] [--all] | auvemu params import FILE "
     "[--params FILE] (auvemu params --help says more)"),
    (("run", "--rate", "abc"),
     "auvemu: error: run: argument --rate: invalid int value: 'abc'; usage: auvemu run [options] "
     "(auvemu run --help says more)"),
    (("run", "--speedup", "2", "--lockstep"),
     "auvemu: error: run: argument --lockstep: not allowed with argument --speedup; usage: auvemu run [options] "
     "(auvemu run --help says more)"),
    (("mission",),
     "auvemu: error: mission: the following arguments are required: FILE; usage: auvemu mission FILE [options] | "
     "auvemu mission convert IN OUT (auvemu mission --help says more)"),
    (("plant",),
     "auvemu: error: plant: the following arguments are required: --can; usage: auvemu plant --can "
     "INTERFACE:CHANNEL [options] (auvemu plant --help says more)"),
    (("bench", "--repeats", "x"),
     "auvemu: error: bench: argument --repeats: invalid int value: 'x'; usage: auvemu bench [options] "
     "(auvemu bench --help says more)"),
    (("fuzz", "--target", "x"),
     "auvemu: error: fuzz: argument --target: invalid choice: 'x' (choose from 'mavlink', 'can', 'files', 'services', 'all'); "
     "usage: auvemu fuzz [options] (auvemu fuzz --help says more)"),
    (("mision", "paper_step"),
     "auvemu: error: 'mision' is not a command (did you mean 'mission'?); the commands: mission, compare, plant, "
     "autopilot, bench, soak, schema, fuzz, campaign, params, run; usage: auvemu COMMAND [options] (auvemu --help says more)"),
    (("--frobnicate",),
     "auvemu: error: unrecognized arguments: --frobnicate; usage: auvemu COMMAND [options] (auvemu --help says more)"),
])
def test_a_usage_error_is_one_line_with_the_commands_usage(args, expected):
    assert one_line_error(auvemu(*args, check=False)) == expected


def all_parsers():
    from bridge.cli import Parser, build_parser
    from bridge.tools.fuzz.campaign import build_parser as fuzz_parser

    top = build_parser()
    yield "auvemu", top
    for name, p in top.commands.items():
        if name not in ("fuzz", "campaign"):  # listed for --help; their own parsers follow
            yield f"auvemu {name}", p
    yield "auvemu fuzz", fuzz_parser(Parser)
    from bridge.tools.campaign.cli import build_parser as campaign_parser

    yield "auvemu campaign", campaign_parser(Parser)


@pytest.mark.parametrize("prog, parser", list(all_parsers()), ids=lambda x: x if isinstance(x, str) else "")
def test_every_command_and_option_has_help_and_says_its_default(prog, parser):
    """`compare` and `bench` had no description, `compare --help` nothing for FILE, --config,
    --plant, --rate or --json, and soak's --seed, bench's --repeats, params' --params, run's --rate
    no default."""
    assert parser.prog == prog
    assert parser.description and len(parser.description) > 40
    text = parser.format_help()
    for action in parser._actions:
        if action.help == argparse.SUPPRESS or isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        name = action.option_strings[-1] if action.option_strings else action.metavar or action.dest
        assert action.help, f"{prog} {name}: no help"
        takes_value = action.nargs != 0
        if action.option_strings and takes_value and not action.required:
            helptext = action.help % {"default": action.default}
            assert "default" in helptext, f"{prog} {name}: the help does not say the default: {helptext!r}"
            if action.default not in (None, False):
                shown = f"{action.default:g}" if isinstance(action.default, float) else str(action.default)
                assert shown in helptext, f"{prog} {name}: default {action.default!r} not in {helptext!r}"
    assert "%(" not in text


def test_bench_help_gives_the_real_time_run_lengths_it_uses():
    from bridge.cli import build_parser
    from bridge.tools.bench import REALTIME_S, REPORT_REALTIME_S

    (realtime,) = [a for a in build_parser().commands["bench"]._actions if "--realtime" in a.option_strings]
    assert f"default {REALTIME_S:g} s; {REPORT_REALTIME_S:g} s with --report" in realtime.help


def test_help_shows_a_commands_own_usage():
    r = auvemu("compare", "--help")
    assert r.stdout.startswith("usage: auvemu compare FILE [options]\n")
    for flag in ("FILE", "--config FILE", "--plant", "--rate HZ", "--json", "--plot PNG"):
        assert flag in r.stdout


def test_params_list_shows_the_stored_values(tmp_path):
    """Regression: `auvemu params list --params FILE` printed the defaults, not the stored values."""
    src, store = tmp_path / "gcs.parm", tmp_path / "vehicle.parm"
    src.write_text("CTL_TYPE 1\nHSM_BETA 0.5\n")
    auvemu("params", "import", src, "--params", store)
    out = auvemu("params", "list", "--params", store).stdout.splitlines()
    assert out[0] == f"# 2 stored in {store} (marked *, their default after the description); the others at their " \
                     "default"
    ctl = out.index(next(line for line in out if line.startswith("CTL_TYPE")))
    assert out[ctl].split()[:2] == ["CTL_TYPE", "*hosmc_paper"]
    assert out[ctl + 1].strip() == "heading controller (default hosmc)"
    beta = next(line for line in out if line.startswith("HSM_BETA"))
    assert beta.split()[:3] == ["HSM_BETA", "*", "0.5"]
    rate = next(line for line in out if line.startswith("LOOP_RATE_HZ"))
    assert rate.split()[:2] == ["LOOP_RATE_HZ", "50"]  # not stored: its default, unmarked
    assert auvemu("params", "list", "--params", tmp_path / "none.parm").stdout.startswith(
        f"# none stored in {tmp_path / 'none.parm'}: every parameter at its default\n")
    # what the list shows is what the vehicle starts with
    from bridge.api import Emulator

    with Emulator(mavlink=[], params_file=store) as emu:
        assert emu.params["CTL_TYPE"] == 1 and emu.params["HSM_BETA"] == 0.5


def test_a_misspelt_parameter_in_a_file_gets_a_did_you_mean(tmp_path):
    src = tmp_path / "gcs.parm"
    src.write_text("# tuned\nHSM_BETA 0.5\nHSM_BETTA 0.5\n")
    r = auvemu("params", "import", src, "--params", tmp_path / "v.parm", check=False)
    assert one_line_error(r) == f"auvemu: error: {src}:3: parameter 'HSM_BETTA' does not exist (did you mean HSM_BETA?)"
    assert not (tmp_path / "v.parm").exists()
    src.write_text("hsm_k_sw 0.5\n")  # the case of a YAML key
    r = auvemu("params", "import", src, "--params", tmp_path / "v.parm", check=False)
    assert one_line_error(r).endswith("parameter 'hsm_k_sw' does not exist (did you mean HSM_K_SW?)")
    src.write_text("ZZZZZZ 1\n")  # nothing near it: no guess
    assert one_line_error(auvemu("params", "import", src, "--params", tmp_path / "v.parm", check=False)).endswith(
        "parameter 'ZZZZZZ' does not exist")


SUFFIX_HELP = "expected .parm or .param (MAVProxy, ArduPilot) or .params or .txt (QGroundControl)"


def test_an_unknown_parameter_file_suffix_is_refused_not_taken_for_mavproxy(tmp_path):
    """Regression: `params export x.foo` silently wrote the MAVProxy format."""
    foo = tmp_path / "x.foo"
    r = auvemu("params", "export", foo, "--all", "--params", "none", check=False)
    assert one_line_error(r) == f"auvemu: error: {foo}: unknown parameter file suffix '.foo'; {SUFFIX_HELP}"
    assert not foo.exists()
    bare = tmp_path / "noext"
    bare.write_text("CTL_TYPE 1\n")
    r = auvemu("params", "import", bare, "--params", tmp_path / "v.parm", check=False)
    assert one_line_error(r) == f"auvemu: error: {bare}: unknown parameter file suffix '(none)'; {SUFFIX_HELP}"
    r = auvemu("run", "--params", foo, "--duration", "1", "--lockstep", "--mavlink", "udpout:127.0.0.1:9", check=False)
    assert one_line_error(r) == f"auvemu: error: --params {foo}: unknown parameter file suffix '.foo'; {SUFFIX_HELP}"
    r = auvemu("params", "list", "--params", foo, check=False)
    assert one_line_error(r) == f"auvemu: error: --params {foo}: unknown parameter file suffix '.foo'; {SUFFIX_HELP}"
    # a format given explicitly needs no suffix
    auvemu("params", "export", foo, "--all", "--params", "none", "--format", "qgc")
    assert foo.read_text().startswith("# Onboard parameters for Vehicle 1\n")


def test_a_stored_parameter_file_named_params_is_kept_in_qgroundcontrols_format(tmp_path):
    from bridge.files import params as paramfile

    store = paramfile.ParamStore(tmp_path / "vehicle.params")
    store.remember([("CTL_TYPE", 1), ("HSM_BETA", 0.5)])
    assert store.save()
    lines = [line for line in (tmp_path / "vehicle.params").read_text().splitlines() if not line.startswith("#")]
    assert lines == ["1\t1\tCTL_TYPE\t1\t6", "1\t1\tHSM_BETA\t0.5\t9"]
    assert paramfile.ParamStore(tmp_path / "vehicle.params").load() == {"CTL_TYPE": 1, "HSM_BETA": 0.5}


FULL_YAML = """\
name: survey
seed: 3
plant: {model: linear}
initial: {heading_deg: 10}
environment: {current: {speed_mps: 0.2, direction_deg: 90}}
home: {lat_deg: 36.8, lon_deg: -121.9}
items:
  - heading: {heading_deg: 30, hold_s: 60}
  - waypoint: {north_m: 100, east_m: 0}
"""


def test_mission_convert_names_what_the_output_format_cannot_hold(tmp_path):
    """Regression: `mission convert my.yaml my.plan` and back dropped environment, plant, seed and
    initial without a word."""
    src = tmp_path / "my.yaml"
    src.write_text(FULL_YAML)
    plan, back, wpl = tmp_path / "my.plan", tmp_path / "back.yaml", tmp_path / "my.waypoints"
    r = auvemu("mission", "convert", src, plan)
    assert r.stdout == f"wrote 2 items to {plan}\n"
    assert r.stderr == (f"auvemu: warning: {plan}: a QGroundControl .plan holds a mission's name, home and items "
                        "only; not written: environment, initial, plant, seed\n")
    r = auvemu("mission", "convert", plan, back)  # a .plan holds nothing YAML cannot
    assert r.stderr == ""
    r = auvemu("mission", "convert", plan, wpl)
    assert r.stderr == (f"auvemu: warning: {wpl}: a WPL 110 file holds a mission's items only (its waypoints as "
                        "latitude/longitude), no name or home; not written: home, name\n")
    r = auvemu("mission", "convert", wpl, tmp_path / "w.plan")  # a WPL file auvemu wrote has no home row
    assert r.stderr == (f"auvemu: warning: {wpl}: no home row (line 0 is a mission item, not a NAV_WAYPOINT home in "
                        f"MAV_FRAME_GLOBAL as ArduPilot and QGroundControl write it); {tmp_path / 'w.plan'} gets the "
                        "configuration's home 36.803, -121.88\n")
    minimal = tmp_path / "min.yaml"
    minimal.write_text("items:\n  - heading: {heading_deg: 30, hold_s: 60}\n")
    assert auvemu("mission", "convert", minimal, tmp_path / "min.plan").stderr == ""


def test_output_cut_short_by_its_reader_is_not_an_error():
    """`auvemu params list | head -1`: the reader goes away; no "internal error"."""
    p = subprocess.Popen([sys.executable, "-m", "bridge.cli", "params", "list", "--params", "none"], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, bufsize=0)
    assert p.stdout.read(10)
    p.stdout.close()
    _, err = p.communicate(timeout=60)
    assert p.returncode == 0 and err == b""
