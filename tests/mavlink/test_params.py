"""Parameters across their ways in: PARAM_SET, SET_MESSAGE_INTERVAL, parameter files (import and
PREFLIGHT_STORAGE load) and configuration: read-only values stay, the rudder travel fits the servo
in effect, node IDs are unique, and refusals do not flood the link. Simulated time, loopback only."""

from __future__ import annotations

import contextlib
import shutil
import struct
import subprocess
import sys

import pytest

from autopilot.params import PARAM_TABLE_VERSION as V, ParamError, Params
from bridge.files import params as paramfile
from bridge.api import Emulator
from bridge.mavlink.dialect import mavlink as M
from bridge.harness.sim import design_check
from bridge.harness.fixtures import MavClient
from conftest import ROOT


@contextlib.contextmanager
def stored_vehicle(store):
    """A vehicle keeping its parameters in `store`, past its first tick, and a client for it."""
    with Emulator(mavlink=["tcpin:127.0.0.1:0"], params_file=store) as emu:
        emu.step(0.1)
        c = MavClient(emu)
        try:
            yield emu, c
        finally:
            c.close()


def i2f(x: int) -> float:
    return struct.unpack("<f", struct.pack("<i", x))[0]


def param_values(c: MavClient, name: str) -> list:
    return [m for m in c.messages("PARAM_VALUE") if m.param_id == name]


# ---- 1. read-only parameters keep their values -----------------------------------------------

def test_params_never_change_a_read_only_value_even_when_loading_a_whole_set():
    p = Params()
    assert p.set("SYS_PARAM_VER", V, allow_readonly=True) == V  # its own value: fine
    with pytest.raises(ParamError, match=rf"SYS_PARAM_VER is read-only: it stays {V}, not 7"):
        p.set("SYS_PARAM_VER", 7, allow_readonly=True)
    with pytest.raises(ParamError, match="read-only"):
        p.update({"HSM_BETA": 2.0, "SYS_PARAM_VER": 7}, allow_readonly=True)
    assert p["SYS_PARAM_VER"] == V and p["HSM_BETA"] == 1.0  # all or none


def test_param_file_skips_a_changed_read_only_parameter_with_one_line_and_loads_the_rest():
    warnings: list[str] = []
    values = paramfile.parse("HSM_BETA 2\nSYS_PARAM_VER 7\nFS_MISSED 5\n", "g.parm", warnings.append)
    assert values == {"HSM_BETA": 2.0, "FS_MISSED": 5}
    assert warnings == [f"g.parm:2: parameter SYS_PARAM_VER is read-only: it stays {V}, not 7; "
                        "skipped (the other parameters are loaded)"]
    warnings.clear()
    assert paramfile.parse(f"SYS_PARAM_VER {V}\nHSM_BETA 2\n", "g.parm", warnings.append) == {"HSM_BETA": 2.0}
    assert warnings == []  # at its own value (an export of every parameter): silently left out


def test_params_import_keeps_read_only_values_and_says_so(tmp_path):
    src, store = tmp_path / "from_gcs.parm", tmp_path / "vehicle.parm"
    src.write_text("SYS_PARAM_VER 7\nHSM_BETA 2\n")
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "params", "import", str(src), "--params", str(store)],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert r.stderr.count("\n") == 1 and "SYS_PARAM_VER is read-only" in r.stderr and f"{src}:1" in r.stderr
    assert paramfile.read(store) == {"HSM_BETA": 2.0}


def test_preflight_storage_load_keeps_read_only_values_and_says_so(tmp_path):
    store = tmp_path / "p.parm"
    with stored_vehicle(store) as (emu, c):
        store.write_text("SYS_PARAM_VER 7\nHSM_BETA 1.5\n")
        c.mark()
        assert c.command(M.MAV_CMD_PREFLIGHT_STORAGE, 0).result == M.MAV_RESULT_ACCEPTED
        c.step(0.1)
        assert emu.params["SYS_PARAM_VER"] == V and emu.params["HSM_BETA"] == 1.5
        assert any(f"SYS_PARAM_VER is read-only: it stays {V}, not 7" in t for t in c.texts())


# ---- 2. SET_MESSAGE_INTERVAL writes its parameter as PARAM_SET does --------------------------------

def test_set_message_interval_broadcasts_param_value_and_persists(tmp_path):
    store = tmp_path / "p.parm"
    with stored_vehicle(store) as (emu, c):
        c.mark()
        ack = c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD, 100_000)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        v = c.wait("PARAM_VALUE", lambda m: m.param_id == "SR_VFR_HUD")
        assert v is not None and v.param_value == pytest.approx(10.0)
        assert v.param_index == emu.params.index("SR_VFR_HUD") and v.param_count == len(emu.params)
        c.mark()
        c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD, 100_000)  # no change
        c.step(0.1)
        assert param_values(c, "SR_VFR_HUD") == []
    assert paramfile.read(store)["SR_VFR_HUD"] == 10.0
    with Emulator(mavlink=[], params_file=store) as emu:
        assert emu.params["SR_VFR_HUD"] == 10.0  # survived the restart


# ---- 3. refusal STATUSTEXTs are rate-limited, PARAM_VALUE is not -------------------------------

def test_repeated_bad_param_set_gets_every_param_value_but_one_statustext_a_second(mav_client):
    c = mav_client
    refused = c.emu.vehicle.params.refused
    c.mark()
    for _ in range(10):  # 50 bad writes over 0.2 s of simulated time
        for _ in range(5):
            c.mav.param_set_send(1, 1, b"HSM_BETA", 500.0, M.MAV_PARAM_TYPE_REAL32)
            c.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32)
        c.step(0.02)
    c.step(0.1)
    assert len(param_values(c, "HSM_BETA")) == 50  # the protocol: every PARAM_SET answered
    assert param_values(c, "NO_SUCH_PARAM") == []  # no value to send for a name that does not exist
    texts = c.texts()
    assert len([t for t in texts if "HSM_BETA refused" in t]) == 1
    assert len([t for t in texts if "NO_SUCH_PARAM" in t]) == 1
    assert c.emu.vehicle.params.refused == refused + 100  # every refusal still counted
    c.mav.param_set_send(1, 1, b"HSM_K_SW", 500.0, M.MAV_PARAM_TYPE_REAL32)  # another parameter: its own
    c.step(0.1)
    assert len([t for t in c.texts() if "HSM_K_SW refused" in t]) == 1
    c.step(1.0)
    c.mark()
    c.mav.param_set_send(1, 1, b"HSM_BETA", 500.0, M.MAV_PARAM_TYPE_REAL32)
    c.step(0.1)
    (again,) = [t for t in c.texts() if "HSM_BETA refused" in t]  # a second later: said again, with the count
    assert "out of range" in again and "(and 49 more like it)" in again


# ---- 4. unknown names: a STATUSTEXT, no PARAM_VALUE (docs) --------------------------------------

def test_param_set_of_an_unknown_name_is_answered_by_statustext_only(mav_client):
    c = mav_client
    c.mark()
    c.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32)
    c.step(0.2)
    assert c.messages("PARAM_VALUE") == []
    assert any("'NO_SUCH_PARAM': no such parameter" in t for t in c.texts())
    doc = (ROOT / "docs" / "ground-stations.md").read_text()
    section = doc[doc.index("\n## Parameters\n"):]
    assert "a name that does not exist gets no PARAM_VALUE" in " ".join(section.split())


# ---- 5. RUD_LIMIT_DEG fits the servo's full scale in effect -------------------------------------

def test_rudder_limit_is_checked_against_the_full_scale_in_effect_not_the_pending_one():
    p = Params()
    p.check = design_check(50)
    p.set("RUD_SCALE_DEG", 40.0)  # takes effect at the next start; until then the servo's ±1 is 20°
    assert p.active("RUD_SCALE_DEG") == 20.0 and p["RUD_SCALE_DEG"] == 40.0
    with pytest.raises(ParamError, match=r"RUD_LIMIT_DEG 30 deg is beyond the servo's full scale, RUD_SCALE_DEG "
                                         r"20 deg \(RUD_SCALE_DEG 40 deg takes effect at the next start\)"):
        p.set("RUD_LIMIT_DEG", 30.0)
    assert p["RUD_LIMIT_DEG"] == 20.0
    after_restart = Params(values=p.as_dict())
    after_restart.check = design_check(50)
    assert after_restart.set("RUD_LIMIT_DEG", 30.0) == 30.0


def test_full_scale_below_the_rudder_limit_is_refused_so_the_stored_values_start():
    p = Params()
    p.check = design_check(50)
    with pytest.raises(ParamError, match=r"RUD_LIMIT_DEG 20 deg is beyond RUD_SCALE_DEG 10 deg, the servo's full "
                                         r"scale from the next start; lower RUD_LIMIT_DEG first"):
        p.set("RUD_SCALE_DEG", 10.0)
    p.set("RUD_LIMIT_DEG", 10.0)
    assert p.set("RUD_SCALE_DEG", 10.0) == 10.0


def test_param_set_of_rudder_limit_beyond_the_active_scale_is_refused_over_mavlink(mav_client):
    c = mav_client
    c.mav.param_set_send(1, 1, b"RUD_SCALE_DEG", 40.0, M.MAV_PARAM_TYPE_REAL32)
    c.step(0.1)
    c.mark()
    c.mav.param_set_send(1, 1, b"RUD_LIMIT_DEG", 30.0, M.MAV_PARAM_TYPE_REAL32)
    c.step(0.1)
    assert c.emu.params["RUD_LIMIT_DEG"] == 20.0
    (v,) = param_values(c, "RUD_LIMIT_DEG")
    assert v.param_value == 20.0
    assert any("RUD_LIMIT_DEG refused" in t and "RUD_SCALE_DEG 20 deg" in t for t in c.texts())


# ---- 6. node IDs are unique on the bus ------------------------------------------------------------

def test_param_set_of_a_clashing_node_id_is_refused_naming_both(mav_client):
    c = mav_client
    c.mark()
    c.mav.param_set_send(1, 1, b"CAN_ESC_ID", i2f(20), M.MAV_PARAM_TYPE_INT32)  # the servo's
    c.step(0.1)
    assert c.emu.params["CAN_ESC_ID"] == 30
    (v,) = param_values(c, "CAN_ESC_ID")
    assert struct.unpack("<i", struct.pack("<f", v.param_value))[0] == 30
    (text,) = [t for t in c.texts() if "CAN_ESC_ID refused" in t]
    assert "CAN_SERVO_ID (autopilot.can.servo_node_id) and CAN_ESC_ID (autopilot.can.esc_node_id) are both 20" in text


def test_param_file_with_clashing_node_ids_is_refused_naming_both_lines():
    with pytest.raises(paramfile.ParamFileError) as e:
        paramfile.parse("CAN_SERVO_ID 25\nHSM_BETA 2\nCAN_NAV_ID 25\n", "n.parm")
    msg = str(e.value)
    assert "\n" not in msg
    assert msg == ("n.parm:3: CAN_NAV_ID 25: CAN_SERVO_ID (line 1) has that node ID too; "
                   "every node on the bus needs its own node ID")
    assert paramfile.parse("CAN_SERVO_ID 30\nCAN_ESC_ID 20\n", "swap.parm") == {"CAN_SERVO_ID": 30, "CAN_ESC_ID": 20}


def test_stored_node_id_that_clashes_with_the_configuration_is_refused_at_start(tmp_path):
    store = tmp_path / "p.parm"
    store.write_text("CAN_NAV_ID 10\n")  # the autopilot's own
    with pytest.raises(paramfile.ParamFileError, match=r"p\.parm: the stored parameters do not work with the "
                                                       r"configuration: CAN_NODE_ID .* and CAN_NAV_ID .* are both 10"):
        Emulator(mavlink=[], params_file=store)


def test_a_trial_copy_keeps_the_values_in_effect():
    """`with_values` is how an oracle tries a write: a fresh Params would take pending values as
    in effect and accept what the vehicle refuses."""
    p = Params()
    p.set("RUD_SCALE_DEG", 40.0)
    trial = p.with_values({"RUD_LIMIT_DEG": 30.0})
    assert trial["RUD_LIMIT_DEG"] == 30.0 and p["RUD_LIMIT_DEG"] == 20.0
    assert "RUD_SCALE_DEG 20 deg" in design_check(50)(trial)


def test_preflight_reset_that_does_not_fit_the_full_scale_in_effect_fails_and_changes_nothing(tmp_path):
    """The servo started with the stored 15° full scale: the configuration's 25° travel does not
    fit it until a reboot, so PREFLIGHT_STORAGE reset (param1 2) answers FAILED and changes
    nothing, instead of the handler failing with no COMMAND_ACK. (The configuration is a file:
    what the command line sets explicitly would win over the stored values at start.)"""
    store = tmp_path / "p.parm"
    store.write_text("RUD_SCALE_DEG 15\nRUD_LIMIT_DEG 10\nHSM_BETA 1.5\n")
    cfg = tmp_path / "c.yaml"
    cfg.write_text("autopilot: {rudder_scale_deg: 30.0, rudder_limit_deg: 25.0}\n")
    with Emulator(cfg, mavlink=["tcpin:127.0.0.1:0"], params_file=store) as emu:
        assert (emu.params["RUD_SCALE_DEG"], emu.params["RUD_LIMIT_DEG"], emu.overruled) == (15.0, 10.0, {})
        emu.step(0.1)
        c = MavClient(emu)
        c.mark()
        ack = c.command(M.MAV_CMD_PREFLIGHT_STORAGE, 2)
        assert ack is not None and ack.result == M.MAV_RESULT_FAILED
        c.step(0.1)
        assert emu.params["HSM_BETA"] == 1.5 and emu.params["RUD_LIMIT_DEG"] == 10.0
        assert any(t.startswith("PREFLIGHT_STORAGE: reset refused") and "RUD_LIMIT_DEG" in t for t in c.texts())
        assert emu.vehicle.counters.handler_errors == 0
        c.close()
    assert paramfile.read(store) == {"RUD_SCALE_DEG": 15.0, "RUD_LIMIT_DEG": 10.0, "HSM_BETA": 1.5}


@pytest.mark.parametrize("ov", [
    {"plant.rudder.limit_deg": 15},  # travel and full scale 15°: the table's 20° travel never fits
    {"plant.rudder.limit_deg": 30, "autopilot.rate_hz": 100},  # full scale 30°, not the table's 20°
])
def test_preflight_reset_returns_to_the_configurations_values_not_the_tables(tmp_path, ov):
    """Regression: reset went to the table's defaults, which a vehicle configured with a 15° rudder
    could never take, and with a 30° one left RUD_SCALE_DEG 20 and LOOP_RATE_HZ 50 stored "for
    after a restart", which then started with the configuration's 30° and 100 Hz anyway."""
    store = tmp_path / "p.parm"
    with Emulator(None, None, ov, mavlink=["tcpin:127.0.0.1:0"], params_file=store) as emu:
        emu.step(0.1)
        start = emu.params.as_dict()
        c = MavClient(emu)
        c.mav.param_set_send(1, 1, b"HSM_BETA", 1.5, M.MAV_PARAM_TYPE_REAL32)
        c.mav.param_set_send(1, 1, b"RUD_LIMIT_DEG", 10.0, M.MAV_PARAM_TYPE_REAL32)
        c.step(0.1)
        assert paramfile.read(store) == {"HSM_BETA": 1.5, "RUD_LIMIT_DEG": 10.0}
        c.mark()
        assert c.command(M.MAV_CMD_PREFLIGHT_STORAGE, 2).result == M.MAV_RESULT_ACCEPTED
        c.step(0.1)
        assert emu.params.as_dict() == start
        assert not any("takes effect after a restart" in t for t in c.texts())
        assert "Parameters reset to the configuration's values" in c.texts()
        c.close()
    assert paramfile.read(store) == {}


def test_a_repeated_refused_command_gets_every_ack_but_one_statustext_a_second(mav_client):
    c = mav_client
    c.mark()
    acks = [c.command(M.MAV_CMD_PREFLIGHT_STORAGE, 7, confirmation=0) for _ in range(20)]
    assert [a.result for a in acks] == [M.MAV_RESULT_DENIED] * 20
    assert len([t for t in c.texts() if t.startswith("PREFLIGHT_STORAGE: param1 7.0")]) == 1
    c.step(1.0)
    c.mark()
    assert c.command(M.MAV_CMD_PREFLIGHT_STORAGE, 7).result == M.MAV_RESULT_DENIED
    (again,) = [t for t in c.texts() if t.startswith("PREFLIGHT_STORAGE: param1 7.0")]
    assert "(and 19 more like it)" in again


# ---- 7. node IDs stay unique across imports -----------------------------------------------------

def params_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "bridge.cli", "params", *args], capture_output=True, text=True,
                          cwd=ROOT)


def test_params_import_of_a_node_id_that_clashes_with_a_stored_one_is_refused_and_stores_nothing(tmp_path):
    """Regression: each file was checked on its own, so importing CAN_ESC_ID 50 and then
    CAN_SERVO_ID 50 stored both, and every later import, export and start refused the file."""
    store = tmp_path / "vehicle.parm"
    esc, servo = tmp_path / "esc.parm", tmp_path / "servo.parm"
    esc.write_text("CAN_ESC_ID 50\n")
    servo.write_text("HSM_BETA 2\nCAN_SERVO_ID 50\n")
    assert params_cli("import", str(esc), "--params", str(store)).returncode == 0
    before = store.read_bytes()
    r = params_cli("import", str(servo), "--params", str(store))
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert "CAN_SERVO_ID (autopilot.can.servo_node_id) and CAN_ESC_ID (autopilot.can.esc_node_id) are both 50" \
        in r.stderr and str(store) in r.stderr and r.stderr.rstrip().endswith("nothing imported")
    assert store.read_bytes() == before  # nothing stored
    assert params_cli("export", str(tmp_path / "out.parm"), "--params", str(store)).returncode == 0
    servo.write_text("CAN_SERVO_ID 30\nCAN_ESC_ID 20\n")  # a swap in one file: fine
    assert params_cli("import", str(servo), "--params", str(store)).returncode == 0
    assert paramfile.read(store) == {"CAN_ESC_ID": 20, "CAN_SERVO_ID": 30}


def test_param_store_refuses_values_clashing_with_the_stored_ones_and_keeps_them(tmp_path):
    store = paramfile.ParamStore(tmp_path / "p.parm")
    store.remember([("CAN_ESC_ID", 50)])
    with pytest.raises(paramfile.ParamFileError) as e:
        store.remember([("HSM_BETA", 2.0), ("CAN_NAV_ID", 50)])
    assert str(e.value) == (f"{tmp_path / 'p.parm'}: CAN_NAV_ID 50 clashes with CAN_ESC_ID 50, already stored "
                            "there; every node on the bus needs its own node ID; nothing stored")
    assert store.values == {"CAN_ESC_ID": 50}


# ---- 8. SET_MESSAGE_INTERVAL and the parameter file -----------------------------------------------

def test_set_message_interval_saves_only_a_change_and_says_a_failed_save_at_most_once_a_second(tmp_path):
    """Regression: every SET_MESSAGE_INTERVAL saved (fsync) the file, changed or not, and with a
    file that cannot be written each one sent a "Parameter file not saved" STATUSTEXT."""
    store = tmp_path / "gone" / "p.parm"
    store.parent.mkdir()  # a directory missing at the start is refused; one removed while it runs is not
    with stored_vehicle(store) as (emu, c):
        shutil.rmtree(store.parent)  # now the file cannot be written
        c.mark()
        for us in (500_000, 250_000, 200_000, 125_000, 100_000):
            ack = c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD, us)
            assert ack.result == M.MAV_RESULT_ACCEPTED
        assert emu.params["SR_VFR_HUD"] == 10.0
        failed = [t for t in c.texts() if t.startswith("Parameter file not saved")]
        assert len(failed) == 1 and "No such file or directory" in failed[0]
        c.step(1.5)
        c.mark()
        for _ in range(3):  # the same rate again: nothing to save, nothing to say
            c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD, 100_000)
        c.step(0.1)
        assert [t for t in c.texts() if "not saved" in t] == []


def test_set_message_interval_at_the_rate_it_has_leaves_the_file_alone(tmp_path):
    store = tmp_path / "p.parm"
    with stored_vehicle(store) as (emu, c):
        c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD, 100_000)
        saved = store.stat()
        c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD, 100_000)
        c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 0)  # its default: stored nowhere
        c.step(0.1)
        after = store.stat()
        assert (after.st_ino, after.st_mtime_ns) == (saved.st_ino, saved.st_mtime_ns)  # not rewritten
        assert paramfile.read(store) == {"SR_VFR_HUD": 10.0}


def test_param_set_of_the_value_in_effect_pins_it_in_the_file(tmp_path):
    """A value a ground station sets explicitly is stored even if unchanged, so that a later
    change of the configuration does not move it (SET_MESSAGE_INTERVAL, repeated at every connect,
    stores only changes: the test above)."""
    store = tmp_path / "p.parm"
    with stored_vehicle(store) as (emu, c):
        c.mav.param_set_send(1, 1, b"HSM_BETA", float(emu.params["HSM_BETA"]), M.MAV_PARAM_TYPE_REAL32)
        c.step(0.1)
        assert paramfile.read(store) == {"HSM_BETA": emu.params["HSM_BETA"]}


# ---- 9. trial sets and documentation ---------------------------------------------------------------

def test_params_built_with_other_values_in_effect():
    p = Params(values={"RUD_SCALE_DEG": 40.0, "RUD_LIMIT_DEG": 30.0}, boot={"RUD_SCALE_DEG": 20.0})
    assert p["RUD_SCALE_DEG"] == 40.0 and p.active("RUD_SCALE_DEG") == 20.0
    assert p.active("LOOP_RATE_HZ") == 50  # not given: the value it has
    assert "RUD_SCALE_DEG 20 deg" in design_check(50)(p)
    trial = p.with_values({"HSM_BETA": 2.0})
    assert trial.active("RUD_SCALE_DEG") == 20.0 and trial["HSM_BETA"] == 2.0 and p["HSM_BETA"] == 1.0


def test_hsm_pole_is_documented_as_the_double_pole_the_surface_gives():
    doc = Params().definition("HSM_POLE").doc
    assert "double pole" in doc and "triple" not in doc


def test_a_reset_whose_save_failed_is_saved_at_close(tmp_path):
    """Regression: the retry at close needed stored values, and a reset leaves none, so a reset
    whose save failed left the old file to load again at the next start."""
    import shutil

    d = tmp_path / "store"
    d.mkdir()
    store = d / "p.parm"
    store.write_text("HSM_BETA 1.5\n")
    emu = Emulator(mavlink=["tcpin:127.0.0.1:0"], params_file=store)
    try:
        emu.step(0.1)
        c = MavClient(emu)
        shutil.rmtree(d)  # the save cannot happen now
        assert c.command(M.MAV_CMD_PREFLIGHT_STORAGE, 2).result == M.MAV_RESULT_FAILED
        assert emu.params["HSM_BETA"] == 1.0  # reset in memory
        d.mkdir()  # ... and can by the time the vehicle stops
        c.close()
    finally:
        emu.close()
    assert paramfile.read(store) == {}


# ---- integer parameters: each client answered in the convention it speaks --------------------

def f2i(x: float) -> int:
    return struct.unpack("<i", struct.pack("<f", x))[0]


def _capabilities(c: MavClient) -> int:
    c.mark()
    c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    return c.wait("AUTOPILOT_VERSION").capabilities


def _read(c: MavClient, name: str):
    c.mark()
    c.mav.param_request_read_send(1, 1, name.encode(), -1)
    return c.wait("PARAM_VALUE", lambda m: m.param_id == name)


def test_integer_parameters_go_byte_wise_until_a_client_writes_one_as_a_number_and_then_c_cast(tmp_path):
    """QGC and MAVSDK decode a generic autopilot's integers byte-wise; MAVProxy reads the number
    (C-cast) and writes every parameter as REAL32. Each channel is answered as its client speaks,
    broadcasts too, and AUTOPILOT_VERSION's capability bit says which."""
    bytewise, c_cast = M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    with stored_vehicle(tmp_path / "p.parm") as (emu, qgc):
        mavproxy = MavClient(emu, sysid=255, compid=230)
        try:
            for c in (qgc, mavproxy):
                v = _read(c, "LOOP_RATE_HZ")
                assert (v.param_type, f2i(v.param_value)) == (M.MAV_PARAM_TYPE_INT32, 50)
                assert _capabilities(c) & (bytewise | c_cast) == bytewise
            qgc.mark()
            mavproxy.mark()
            mavproxy.mav.param_set_send(1, 1, b"FS_MISSED", 7.0, M.MAV_PARAM_TYPE_REAL32)  # MAVProxy's write
            echo = mavproxy.wait("PARAM_VALUE", lambda m: m.param_id == "FS_MISSED")
            assert (echo.param_type, echo.param_value) == (M.MAV_PARAM_TYPE_INT32, 7.0) and emu.params["FS_MISSED"] == 7
            seen = qgc.wait("PARAM_VALUE", lambda m: m.param_id == "FS_MISSED")  # the broadcast, byte-wise there
            assert (seen.param_type, f2i(seen.param_value)) == (M.MAV_PARAM_TYPE_INT32, 7)
            assert _read(mavproxy, "LOOP_RATE_HZ").param_value == 50.0
            assert f2i(_read(qgc, "LOOP_RATE_HZ").param_value) == 50
            assert _capabilities(mavproxy) & (bytewise | c_cast) == c_cast
            assert _capabilities(qgc) & (bytewise | c_cast) == bytewise
            mavproxy.mark()
            mavproxy.mav.param_request_list_send(1, 1)
            mavproxy.step(1.0)
            listed = {m.param_id: m for m in mavproxy.messages("PARAM_VALUE")}
            assert len(listed) == len(emu.params)
            for p in emu.params.table:
                m = listed[p.name]
                assert m.param_type == (M.MAV_PARAM_TYPE_INT32 if p.integer else M.MAV_PARAM_TYPE_REAL32)
                assert m.param_value == pytest.approx(emu.params[p.name], rel=1e-6), p.name  # the number, every one
            mavproxy.mav.param_set_send(1, 1, b"FS_MISSED", i2f(4), M.MAV_PARAM_TYPE_INT32)  # byte-wise now: back
            mavproxy.step(0.2)
            assert emu.params["FS_MISSED"] == 4 and f2i(_read(mavproxy, "FS_MISSED").param_value) == 4
        finally:
            mavproxy.close()


def test_a_client_asking_for_ardupilots_parameter_file_is_answered_c_cast(tmp_path):
    """MAVProxy asks FTP for @PARAM/param.pck before it lists the parameters (not in the tree:
    NAK FileNotFound); only a client of ArduPilot's conventions does, and those read the number."""
    from bridge.mavlink import ftp as F

    with stored_vehicle(tmp_path / "p.parm") as (emu, c):
        path = b"@PARAM/param.pck?withdefaults=1"
        payload = F.HEADER.pack(0, 77, F.OPEN_RO, len(path), 0, 0, 0, 0) + path
        c.mark()
        c.mav.file_transfer_protocol_send(0, 1, 1, list(payload.ljust(251, b"\0")))
        r = c.wait("FILE_TRANSFER_PROTOCOL")
        assert bytes(r.payload)[3] == F.NAK and bytes(r.payload)[12] == F.FILE_NOT_FOUND
        v = _read(c, "CTL_TYPE")
        assert (v.param_type, v.param_value) == (M.MAV_PARAM_TYPE_INT32, 2.0)
