"""Fuzzing: the vehicle's MAVLink receive path, its CAN ports, and the files a user loads.

Hypothesis properties (derandomized, no example database: the same examples in every run), two
fixed-seed campaigns of 100 000 MAVLink inputs and 100 000 CAN frames (bridge/tools/fuzz/; the same
harnesses `auvemu fuzz` runs for longer), and a regression test for every bug the fuzzing found,
named after what it pins. Simulated time only: no sleeps, no sockets.
"""

from __future__ import annotations

import json
import math
import struct
import sys

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from autopilot.messages import ArrayCommand, Command, GlobalNavigationSolution, NodeStatus
from autopilot.modes import ModeId
from autopilot.params import PARAMS, Params
from bridge.tools.fuzz import campaign
from bridge.tools.fuzz.can import CanGen, CanHarness
from bridge.tools.fuzz.common import F32_MAX, INT_RANGES
from bridge.tools.fuzz.files import FileHarness
from bridge.tools.fuzz.mavlink import MavlinkHarness
from bridge.tools.fuzz.mavlink_gen import BY_MSGNAME, Signer, bytewise, f32, frame_v1, frame_v2
from bridge.tools.fuzz.mavlink_oracle import _Snapshot, predicted_param_value
from bridge.mavlink.dialect import mavlink as M

PROPERTY = settings(derandomize=True, database=None, deadline=None, max_examples=150,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def ok(report) -> str:
    """A failure message: what the harness found."""
    return "; ".join(report.findings) or "no findings"


def i2f(x: int) -> float:
    return struct.unpack("<f", struct.pack("<i", x))[0]


# ---- shared harnesses (module-scoped: building a vehicle is the slow part) ------------------

@pytest.fixture(scope="module")
def mav():
    h = MavlinkHarness(seed=11)
    yield h
    h.close()


@pytest.fixture(scope="module")
def mav_signed():
    h = MavlinkHarness(seed=12, signing=True)
    yield h
    h.close()


@pytest.fixture
def fresh():
    """A vehicle of its own, for a regression test that needs a known state."""
    h = MavlinkHarness(seed=31)
    yield h
    h.close()


@pytest.fixture(scope="module")
def canh():
    h = CanHarness(seed=13, spoof=True, faults=False, flood_fps=0.0)
    yield h
    h.close()


@pytest.fixture(scope="module")
def files():
    h = FileHarness(seed=14, simulate_every=0)
    yield h
    h.close()


def feed_and_tick(h: MavlinkHarness, chunks) -> None:
    for c in chunks:
        h.feed(c)
    h.tick()
    assert h.report.ok, ok(h.report)


def packet(h: MavlinkHarness, name: str, signer=None, source=(255, 190), **fields) -> bytes:
    return h.gen.message(name, signer, source=source, **fields)


# ---- properties: MAVLink ---------------------------------------------------------------------

@PROPERTY
@given(chunks=st.lists(st.binary(min_size=1, max_size=300), min_size=1, max_size=6))
def test_any_bytes_on_the_mavlink_link_are_survived_and_counted(mav, chunks):
    feed_and_tick(mav, chunks)


def _scalar(code: str):
    if code == "f":
        return st.floats(width=32)
    if code == "d":
        return st.floats()
    lo, hi = INT_RANGES[code]
    return st.integers(lo, hi) | st.sampled_from([lo, hi, 0, 1])


def _field(name: str, code: str, count: int):
    if code == "c":
        if name == "param_id":
            return st.sampled_from([p.name.encode() for p in PARAMS]) | st.binary(max_size=count)
        return st.binary(max_size=count)
    if count:
        return st.lists(_scalar(code), min_size=count, max_size=count)
    if name in ("target_system", "target"):
        return st.sampled_from([0, 1, 2, 255]) | _scalar(code)
    if name == "target_component":
        return st.sampled_from([0, 1, 190]) | _scalar(code)
    if name == "command":
        return st.sampled_from([M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_CONDITION_YAW,
                                M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_GET_MESSAGE_INTERVAL,
                                M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_PREFLIGHT_STORAGE,
                                M.MAV_CMD_DO_SET_MISSION_CURRENT, M.MAV_CMD_MISSION_START]) | _scalar(code)
    return _scalar(code)


@st.composite
def handled_message(draw, names):
    name = draw(st.sampled_from(names))
    cls = BY_MSGNAME[name]
    codes = bytes(cls.native_format)[1:].decode()
    values = {f: draw(_field(f, c, n)) for f, c, n in zip(cls.ordered_fieldnames, codes, cls.array_lengths)}
    return name, values, draw(st.booleans())


@PROPERTY
@given(data=st.data())
def test_every_handled_message_with_any_field_values_is_survived(mav, data):
    names = [n for n in mav.gen.handled if n != "SETUP_SIGNING"]  # a key change is tested on its own
    name, values, v1 = data.draw(handled_message(names))
    cls = BY_MSGNAME[name]
    payload = mav.gen.payload(cls, values)
    src = data.draw(st.sampled_from([(255, 190), (245, 190), (1, 1), (0, 0)]))
    pkt = frame_v1(cls.id, cls.crc_extra, payload, 0, *src) if v1 and cls.id < 256 else \
        frame_v2(cls.id, cls.crc_extra, payload, 0, *src)
    feed_and_tick(mav, [pkt])


@PROPERTY
@given(data=st.data())
def test_signed_traffic_with_any_content_is_survived_and_replays_refused(mav_signed, data):
    h = mav_signed
    name, values, _ = data.draw(handled_message([n for n in h.gen.handled if n != "SETUP_SIGNING"]))
    cls = BY_MSGNAME[name]
    pkt = h.gen.packet(cls, h.gen.payload(cls, values), h._sign_with() or h.signer, source=(255, 190))
    before = h.vehicle.counters.signature_rejected
    feed_and_tick(h, [pkt, pkt])  # the second is a replay: same timestamp, same signature
    assert h.vehicle.counters.signature_rejected >= before + 1


@PROPERTY
@given(base=st.sampled_from(["HEARTBEAT", "PARAM_SET", "COMMAND_LONG", "MISSION_COUNT", "MANUAL_CONTROL"]),
       cuts=st.lists(st.tuples(st.integers(0, 300), st.integers(0, 255)), min_size=1, max_size=4),
       truncate=st.integers(0, 300))
def test_mutated_valid_packets_are_survived_and_counted(mav, base, cuts, truncate):
    b = bytearray(packet(mav, base, target_system=1, target_component=1))
    for i, v in cuts:
        b[i % len(b)] = v
    feed_and_tick(mav, [bytes(b[: max(1, truncate)]) if truncate < len(b) else bytes(b)])


# ---- properties: DroneCAN --------------------------------------------------------------------

@PROPERTY
@given(frames=st.lists(st.tuples(st.integers(0, 2**29 - 1), st.binary(max_size=8)), min_size=1, max_size=40))
def test_any_can_frames_are_dropped_or_delivered_and_never_raise(canh, frames):
    for can_id, data in frames:
        canh._put(can_id, data, canh.emu.now_s)
    canh._send_queued(canh.emu.now_s, len(canh._wire))
    canh.tick()
    assert canh.report.ok, ok(canh.report)


def _transfer(dtid: int):
    from bridge.dronecan.dsdl import BY_DTID
    from bridge.dronecan.transport import encode_transfer

    from random import Random

    msg = CanGen(Random(dtid), [40], [dtid]).message(dtid)
    payload = BY_DTID[dtid].encode(msg)
    return payload, encode_transfer(dtid, BY_DTID[dtid].signature, payload, 40, 5, 16)


@PROPERTY
@given(dtid=st.sampled_from([2000, 1010, 1034]), fault=st.sampled_from(["crc", "byte", "toggle", "drop", "dup",
                                                                        "first", "last"]), where=st.integers(0, 1000))
def test_a_transfer_with_one_fault_is_refused_and_counted_or_delivered_intact(dtid, fault, where):
    from bridge.dronecan.port import SIGNATURES
    from bridge.dronecan.transport import Reassembler

    payload, frames = _transfer(dtid)
    frames = [list(f) for f in frames]
    if len(frames) < 3:
        return
    i = 1 + where % (len(frames) - 2)  # a middle frame
    if fault == "crc":
        frames[0][1] = bytes([frames[0][1][0] ^ 0x55]) + frames[0][1][1:]
    elif fault == "byte":
        d = bytearray(frames[i][1])
        d[where % (len(d) - 1)] ^= 0x01
        frames[i][1] = bytes(d)
    elif fault == "toggle":
        frames[i][1] = frames[i][1][:-1] + bytes([frames[i][1][-1] ^ 0x20])
    elif fault == "drop":
        del frames[i]
    elif fault == "dup":
        frames.insert(i, list(frames[i]))
    elif fault == "first":
        del frames[0]
    else:
        del frames[-1]
    r = Reassembler(SIGNATURES)
    out = [t for t in (r.feed(cid, data, 0.0) for cid, data in frames) if t is not None]
    r.expire_stale(100.0)
    counted = sum(r.counters.as_dict().values())
    if fault == "dup":  # a frame sent twice (a lost CAN ACK): the copy is dropped, the transfer arrives
        assert [t.payload for t in out] == [payload] and r.counters.toggle_errors == 1
    else:
        assert out == [] and counted >= 1, (fault, r.counters)


# ---- properties: files -----------------------------------------------------------------------

YAML_KEYS = ["plant", "autopilot", "items", "events", "rudder", "limit_deg", "heading", "heading_deg", "hold_s",
             "waypoint", "north_m", "east_m", "design_model", "b2", "controller", "rate_hz", "x", "a\nb", ""]
yaml_values = st.recursive(
    st.none() | st.booleans() | st.floats() | st.integers(-10**30, 10**30) | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.sampled_from(YAML_KEYS) | st.text(max_size=8),
                                                                inner, max_size=4),
    max_leaves=20)


@PROPERTY
@given(doc=st.dictionaries(st.sampled_from(YAML_KEYS), yaml_values, max_size=4))
def test_any_yaml_document_loads_or_is_refused_in_one_line(files, doc):
    import yaml

    files.one("mission_yaml", yaml.safe_dump(doc, allow_unicode=True).encode())
    assert files.report.ok, ok(files.report)


PLAN_KEYS = ["fileType", "mission", "items", "type", "command", "frame", "params", "autoContinue",
             "plannedHomePosition", "auvemu", "name", "x"]
json_values = st.recursive(
    st.none() | st.booleans() | st.floats() | st.integers(-10**400, 10**400) | st.text(max_size=10)
    | st.sampled_from(["Plan", "SimpleItem"]),
    lambda inner: st.lists(inner, max_size=7) | st.dictionaries(st.sampled_from(PLAN_KEYS), inner, max_size=5),
    max_leaves=30)


@PROPERTY
@given(doc=json_values)
def test_any_plan_json_loads_or_is_refused_in_one_line(files, doc):
    files.one("plan", json.dumps({"fileType": "Plan", "mission": doc} if not isinstance(doc, dict) else doc).encode())
    assert files.report.ok, ok(files.report)


@PROPERTY
@given(kind=st.sampled_from(FileHarness.KINDS), data=st.binary(max_size=400))
def test_any_bytes_as_any_file_load_or_are_refused_in_one_line(files, kind, data):
    files.one(kind, data)
    assert files.report.ok, ok(files.report)


@PROPERTY
@given(kind=st.sampled_from(["parm", "params", "wpl"]), text=st.text(max_size=300))
def test_any_text_as_a_parameter_or_waypoint_file_loads_or_is_refused(files, kind, text):
    files.one(kind, text.encode("utf-8", "surrogatepass"))
    assert files.report.ok, ok(files.report)


# ---- the fixed-seed campaigns ----------------------------------------------------------------

def test_mavlink_campaign_of_100k_inputs_finds_nothing():
    reports = campaign.fuzz_mavlink(100_000, seed=1)
    assert sum(r.inputs for r in reports) >= 100_000
    for r in reports:
        assert r.ok, ok(r)
    c = {k: sum(r.counters[k] for r in reports) for k in reports[0].counters}
    for k in ("bad_data", "signature_rejected", "unknown_ids", "not_for_us", "params_refused", "commands_refused",
              "setpoints_refused", "missions_refused"):
        assert c[k] > 0, f"no {k} in 100 000 hostile inputs: the campaign does not reach that refusal"


def test_can_campaign_of_100k_frames_finds_nothing():
    reports = campaign.fuzz_can(100_000, seed=1)
    assert sum(r.inputs for r in reports) >= 100_000
    for r in reports:
        assert r.ok, ok(r)
    fw = {k: sum(r.counters["firmware"][k] for r in reports) for k in reports[0].counters["firmware"]}
    for k in ("crc_errors", "toggle_errors", "out_of_order", "abandoned", "malformed", "unknown_dtid",
              "unknown_sources", "bus_errors", "decode_errors"):
        assert fw[k] > 0, f"no {k} at the firmware's port in 100 000 hostile frames"
    assert fw["backlog_deferred"] == 0  # line rate never fills a receive call


def test_file_campaign_finds_nothing():
    (r,) = campaign.fuzz_files(600, seed=1)
    assert r.ok, ok(r)
    assert r.counters["loaded"] > 0 and r.counters["refused"] > 0


def test_services_campaign_of_20k_ftp_and_log_requests_finds_nothing():
    (r,) = campaign.fuzz_services(20_000, seed=1)
    assert r.ok, ok(r)
    assert r.inputs >= 20_000
    c = r.counters
    assert c["ftp_bytes_sent"] > 0 and c["log_bytes_sent"] > 0 and c["log_refused"] > 0
    from bridge.mavlink import ftp as F

    for code in (F.FAIL_ERRNO, F.INVALID_DATA_SIZE, F.INVALID_SESSION, F.EOF, F.UNKNOWN_COMMAND, F.FILE_PROTECTED,
                 F.FILE_NOT_FOUND):
        assert c["naks_by_error"].get(str(code), 0) > 0, f"no NAK {code} in 20 000 requests"
    # three clients at once, their sessions their own: retransmissions answered again, sessions opened
    # by one taken by none, idle ones given way to a newcomer
    assert c["ftp_retransmissions"] > 100 and c["ftp_repeats_answered"] >= c["ftp_retransmissions"]
    assert c["ftp_retransmitted_acks"] > 20 and c["ftp_sessions_most"] >= 3


def test_the_services_campaign_would_see_a_retransmission_acted_on_twice(monkeypatch):
    """The retransmission check can fail: a vehicle that keeps no last answer acts on a resent
    OpenFileRO again (and refuses it: the session has its file already)."""
    from bridge.mavlink import ftp as F

    monkeypatch.setattr(F, "REPLAY_KEEP", 0)
    (r,) = campaign.fuzz_services(3000, seed=4)
    assert any("sent again" in x and "acted on twice" in x for x in r.findings), r.findings


def test_the_services_campaign_would_see_a_leaked_session(monkeypatch):
    """The leak check can fail: a vehicle whose TerminateSession answers ACK but keeps the file
    open holds a session its client has closed."""
    from bridge.mavlink import ftp as F

    close = F.FtpService._close
    monkeypatch.setattr(F.FtpService, "_handle", _terminate_keeps_the_session(F.FtpService._handle))
    (r,) = campaign.fuzz_services(3000, seed=4)
    assert any("a leak" in x for x in r.findings), r.findings
    assert close is F.FtpService._close


def _terminate_keeps_the_session(handle):
    from bridge.mavlink import ftp as F

    def broken(self, ch, client, seq, sid, opcode, *rest):
        if opcode in (F.TERMINATE, F.RESET):
            return self._pack(seq + 1, sid, F.ACK, opcode)  # says it closed, closes nothing
        return handle(self, ch, client, seq, sid, opcode, *rest)
    return broken


def test_the_services_campaign_would_see_a_tree_that_follows_links_out(monkeypatch):
    """The leak check can fail: a tree that followed the symlink planted in a run sends the secret."""
    import os
    import stat as st

    from bridge.mavlink import ftp as F
    from bridge.tools.fuzz.services import ServicesHarness

    import types

    fake_stat = types.SimpleNamespace(**{k: getattr(st, k) for k in dir(st) if not k.startswith("_")})
    fake_stat.S_ISREG = lambda mode: True  # a link taken for a file...
    fake_os = types.SimpleNamespace(**{k: getattr(os, k) for k in dir(os) if not k.startswith("_")})
    fake_os.O_NOFOLLOW = 0  # ...and followed when opened: the bug
    monkeypatch.setattr(F, "stat", fake_stat)
    monkeypatch.setattr(F, "os", fake_os)
    h = ServicesHarness(2)
    try:
        for _ in range(3):
            for path in (b"/logs/run-0001/escape",):
                payload = F.HEADER.pack(9000 + _, 0, F.OPEN_RO, len(path), 0, 0, 0, 0) + path
                h.link.feed(M.MAVLink_file_transfer_protocol_message(0, 1, 1, list(payload.ljust(251, b"\0")))
                            .pack(h.mav))
            h.tick()
        key = next(iter(h.vehicle.ftp.sessions), None)
        assert key is not None
        sid = key[1]
        payload = F.HEADER.pack(9100, sid, F.READ, 100, 0, 0, 0, 0)
        h.link.feed(M.MAVLink_file_transfer_protocol_message(0, 1, 1, list(payload.ljust(251, b"\0"))).pack(h.mav))
        h.tick()
        assert any("secret file was sent" in f for f in h.report.findings), h.report.findings
    finally:
        h.close()


def test_a_mission_planned_about_another_home_is_a_refusal_not_a_finding(tmp_path):
    """Regression: the file campaign (2000 inputs, seed 3) reported a mission whose latitude/
    longitude waypoint is 10 877 km from home as "an exception in using a file that loaded": it
    loads (it can be converted) but Simulation refuses to run it, with a one-line ConfigError."""
    h = FileHarness(0, simulate_every=1)
    try:
        data = b"items:\n  - waypoint: {lat_deg: 10, lon_deg: 10}\n"
        h.one("mission_yaml", data)
        h.fill()
        assert h.report.ok, ok(h.report)
        assert h.report.exceptions == 0 and h.report.violations == 0
    finally:
        h.close()


def test_fuzz_main_prints_a_json_summary(capsys):
    assert campaign.main(["--target", "mavlink", "--inputs", "400", "--seed", "3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["ok"] and out["inputs"] >= 400 and out["exceptions"] == 0 and out["refusals"] > 0
    assert {t["target"] for t in out["targets"]} == {"mavlink", "mavlink-signed"}
    with pytest.raises(SystemExit) as e:
        campaign.main(["--inputs", "0"])
    assert e.value.code == 2


def test_the_atheris_campaigns_input_decoder_finds_nothing_on_its_own():
    """The coverage-guided engine's decoding of inputs, without atheris (which is optional)."""
    import random

    rng = random.Random(5)
    c = campaign._AtherisCampaign(("mavlink", "can", "files", "services"), seed=5, n_inputs=10**9)
    try:
        for _ in range(400):
            c.one(rng.randbytes(rng.randrange(1, 120)))
        assert c.services.report.inputs > 0
        assert all(r.ok for r in c.reports()), [f for r in c.reports() for f in r.findings]
    finally:
        for h in (c.mav, c.can, c.files, c.services):
            h.close()


# ---- regressions: parameters -----------------------------------------------------------------

def param_value(h: MavlinkHarness, name: str):
    return h.vehicle.fw.params[name]


def test_param_set_that_leaves_no_controller_design_is_refused_and_counted():
    """DM_B2 0 is within its range, but hosmc has no design for it: the firmware's retune at the
    next tick raised and stopped the loop for good."""
    h = MavlinkHarness(seed=21)
    try:
        refused = h.vehicle.params.refused
        feed_and_tick(h, [packet(h, "PARAM_SET", target_system=1, target_component=1, param_id=b"DM_B2",
                                 param_value=0.0, param_type=M.MAV_PARAM_TYPE_REAL32)])
        assert param_value(h, "DM_B2") == -0.152
        assert h.vehicle.params.refused == refused + 1
        for _ in range(5):
            h.tick()
        assert h.report.ok, ok(h.report)
    finally:
        h.close()


def test_param_set_that_makes_the_estimator_diverge_is_refused_and_counted():
    """EST_GAIN 0.01 (0.1's blend estimator) with an unstable design model: the estimate ran away
    to r = 400 rad/s while the vehicle turned at 0.01 rad/s, and telemetry could not carry it."""
    h = MavlinkHarness(seed=22)
    try:
        feed_and_tick(h, [packet(h, "PARAM_SET", target_system=1, target_component=1, param_id=b"EST_TYPE",
                                 param_value=bytewise(0, M.MAV_PARAM_TYPE_INT32), param_type=M.MAV_PARAM_TYPE_INT32)])
        assert param_value(h, "EST_TYPE") == 0
        feed_and_tick(h, [packet(h, "PARAM_SET", target_system=1, target_component=1, param_id=b"EST_GAIN",
                                 param_value=0.01, param_type=M.MAV_PARAM_TYPE_REAL32)])
        assert param_value(h, "EST_GAIN") == 0.01
        refused = h.vehicle.params.refused
        feed_and_tick(h, [packet(h, "PARAM_SET", target_system=1, target_component=1, param_id=b"DM_A22",
                                 param_value=10.0, param_type=M.MAV_PARAM_TYPE_REAL32)])
        assert param_value(h, "DM_A22") == -0.569 and h.vehicle.params.refused == refused + 1
    finally:
        h.close()


@pytest.mark.parametrize("name, exact", [("EST_GAIN", 0.01), ("PROP_ADV_M", 1e-4), ("SMP_PHI", 1e-6),
                                         ("HSM_REF_ACC", 0.01)])
def test_param_set_of_a_range_boundary_sent_as_float32_is_accepted(name, exact):
    """float32(0.01) is 0.0099999998, below EST_GAIN's minimum: a ground station could not set the
    minimum it is shown."""
    h = MavlinkHarness(seed=23)
    try:
        feed_and_tick(h, [packet(h, "PARAM_SET", target_system=1, target_component=1, param_id=name.encode(),
                                 param_value=f32(exact), param_type=M.MAV_PARAM_TYPE_REAL32)])
        assert param_value(h, name) == exact
    finally:
        h.close()


def test_param_set_with_nan_value_is_refused_and_counted(fresh):
    before, refused = param_value(fresh, "HSM_BETA"), fresh.vehicle.params.refused
    feed_and_tick(fresh, [packet(fresh, "PARAM_SET", target_system=1, target_component=1, param_id=b"HSM_BETA",
                               param_value=math.nan, param_type=M.MAV_PARAM_TYPE_REAL32)])
    assert param_value(fresh, "HSM_BETA") == before and fresh.vehicle.params.refused == refused + 1


def test_param_set_for_the_next_start_is_checked_at_the_next_starts_loop_rate():
    """LOOP_RATE_HZ takes effect at the next start: values that would not start there are refused."""
    from bridge.harness.sim import design_check

    from autopilot.params import ParamError

    p = Params(values={"EST_TYPE": 0, "EST_GAIN": 0.05, "DM_A22": 1.0, "DM_SCHEDULE": 0})  # yaw pole +1.03 1/s
    p.check = design_check(50)
    assert p.check(p) is None  # at 50 Hz an error shrinks: 0.95 × (1 + 0.02 × 1.03) < 1 per tick
    with pytest.raises(ParamError, match="LOOP_RATE_HZ 10 .*diverges"):
        p.set("LOOP_RATE_HZ", 10)  # at 10 Hz it grows: 0.95 × (1 + 0.1 × 1.03) > 1
    assert p["LOOP_RATE_HZ"] == 50


def test_preflight_storage_load_of_values_that_leave_no_design_fails_and_changes_nothing(tmp_path):
    from bridge.api import Emulator
    from bridge.harness.fixtures import MavClient

    store = tmp_path / "p.parm"
    with Emulator(mavlink=["tcpin:127.0.0.1:0"], params_file=store) as emu:
        emu.step(0.1)
        store.write_text("DM_B2 0\n")  # valid on its own, not with hosmc
        c = MavClient(emu)
        ack = c.command(M.MAV_CMD_PREFLIGHT_STORAGE, 0)
        assert ack.result == M.MAV_RESULT_FAILED and emu.params["DM_B2"] == -0.152
        emu.step(0.2)
        assert emu.vehicle.counters.handler_errors == 0 and emu.vehicle.commands.refused >= 1
        c.close()


def test_stored_parameters_that_leave_no_design_are_refused_at_start(tmp_path):
    from bridge.api import Emulator
    from bridge.files.params import ParamFileError

    store = tmp_path / "p.parm"
    store.write_text("DM_B2 0\n")
    with pytest.raises(ParamFileError, match=r"p\.parm: the stored parameters do not work"):
        Emulator(mavlink=[], params_file=store)


def test_configuration_whose_design_model_has_no_controller_is_refused_at_load(tmp_yaml):
    from bridge.files import config

    p = tmp_yaml("autopilot:\n  design_model: {b2: 0}\n")
    with pytest.raises(config.ConfigError) as e:
        config.load(mission=p)
    msg = str(e.value)
    assert msg.startswith(str(p)) and "\n" not in msg and "hᵀB = 0" in msg and "np.float64" not in msg


# ---- regressions: modes, telemetry, commands ---------------------------------------------------

def test_clearing_the_mission_while_it_runs_in_auto_keeps_the_loop_running():
    """AUTO with its mission cleared: Auto.leave called pause() on None at every tick."""
    h = MavlinkHarness(seed=24)
    try:
        feed_and_tick(h, [packet(h, "MISSION_COUNT", target_system=1, target_component=1, count=1),
                          packet(h, "MISSION_ITEM_INT", target_system=1, target_component=1, seq=0, frame=2,
                                 command=115, param1=90.0, autocontinue=1)])
        feed_and_tick(h, [packet(h, "COMMAND_LONG", target_system=1, target_component=1,
                                 command=M.MAV_CMD_COMPONENT_ARM_DISARM, param1=1.0),
                          packet(h, "COMMAND_LONG", target_system=1, target_component=1,
                                 command=M.MAV_CMD_DO_SET_MODE, param1=1.0, param2=3.0)])
        h.tick()
        assert h.emu.firmware.mode == ModeId.AUTO
        feed_and_tick(h, [packet(h, "MISSION_CLEAR_ALL", target_system=1, target_component=1)])
        for _ in range(5):
            h.tick()
        assert h.report.ok, ok(h.report)
        assert h.emu.firmware.mode == ModeId.HEADING_HOLD
    finally:
        h.close()


def test_yaw_stick_when_armed_in_the_boot_mode_turns_instead_of_raising():
    """The firmware boots in HEADING_HOLD without entering it (no setpoint): a yaw stick made
    HeadingHold.run add a number to None at every tick the stick was held."""
    h = MavlinkHarness(seed=25)
    try:
        feed_and_tick(h, [packet(h, "COMMAND_LONG", target_system=1, target_component=1,
                                 command=M.MAV_CMD_COMPONENT_ARM_DISARM, param1=1.0)])
        assert h.emu.firmware.armed and h.emu.firmware.mode == ModeId.HEADING_HOLD
        for _ in range(10):
            feed_and_tick(h, [packet(h, "MANUAL_CONTROL", target=1, r=1000)])
        assert h.emu.firmware.setpoint_rad is not None
    finally:
        h.close()


def test_get_message_interval_of_a_very_slow_stream_is_answered(fresh):
    """A stream at 1e-30 Hz: its interval in µs did not fit MESSAGE_INTERVAL's int32."""
    feed_and_tick(fresh, [packet(fresh, "PARAM_SET", target_system=1, target_component=1, param_id=b"SR_VFR_HUD",
                               param_value=1e-30, param_type=M.MAV_PARAM_TYPE_REAL32),
                        packet(fresh, "COMMAND_LONG", target_system=1, target_component=1,
                               command=M.MAV_CMD_GET_MESSAGE_INTERVAL, param1=float(M.MAVLINK_MSG_ID_VFR_HUD))])
    assert fresh.vehicle.counters.handler_errors == 0


def test_telemetry_survives_an_estimate_beyond_every_field_range(fresh):
    """Every stream is built from the firmware's estimate: a value no field can carry (the
    estimator diverging, a spoofed navigation solution) must not stop the link."""
    from autopilot.estimator import Estimate

    fw = fresh.emu.firmware
    t = fresh.vehicle.telemetry
    for x in (1e300, -1e300, math.inf, math.nan, 4e4):
        fw.status.est = Estimate(0.0, x, x, x, x, x, x, x, x, x, True)
        fw.status.setpoint_rad = x
        for build in t._builders.values():
            built = build()
            for msg in (built[0],) if isinstance(built, tuple) else built if isinstance(built, list) else (built,):
                msg.pack(fresh.link.channel.mav)


def test_command_refusals_are_counted_and_each_command_is_acked(fresh):
    acks, refused = fresh.oracle.acks, fresh.vehicle.commands.refused
    feed_and_tick(fresh, [packet(fresh, "COMMAND_LONG", target_system=1, target_component=1, command=31999),
                        packet(fresh, "COMMAND_LONG", target_system=1, target_component=1,
                               command=M.MAV_CMD_CONDITION_YAW, param1=math.nan)])
    assert fresh.oracle.acks == acks + 2 and fresh.vehicle.commands.refused == refused + 2


def test_mission_refusals_are_counted(fresh):
    refused = fresh.vehicle.missions.refused
    feed_and_tick(fresh, [packet(fresh, "MISSION_COUNT", target_system=1, target_component=1, count=5000),
                        packet(fresh, "MISSION_COUNT", target_system=1, target_component=1, count=1, mission_type=1),
                        packet(fresh, "MISSION_REQUEST_INT", target_system=1, target_component=1, seq=999),
                        packet(fresh, "MISSION_SET_CURRENT", target_system=1, target_component=1, seq=999)])
    assert fresh.vehicle.missions.refused == refused + 4


def test_a_local_waypoint_beyond_what_mission_item_int_carries_is_refused():
    """North 1000 km was accepted, but MISSION_ITEM_INT carries metres × 1e4 in an int32: the
    download of that item failed to pack."""
    from bridge.files.mission import FRAME_LOCAL_NED, ItemError, RawItem, from_item

    with pytest.raises(ItemError, match="within 200 km"):
        from_item(RawItem(16, FRAME_LOCAL_NED, 0.0, 0.0, 0.0, 0.0, 1e6, 0.0, 0.0))
    assert from_item(RawItem(16, FRAME_LOCAL_NED, 0.0, 0.0, 0.0, 0.0, 2e5, -2e5, 0.0)).north_m == 2e5


def test_a_mission_item_with_unusable_unused_fields_is_still_downloadable():
    """An upload keeps what its items carried: a hold's ignored y of 8e34 broke its download."""
    from bridge.mavlink.missions import item_message
    from bridge.files.mission import RawItem

    msg = item_message(RawItem(19, 2, 16.7, 0.0, 0.0, 0.0, 0.0, 8.3e34, 1e300, 16), 3, 0, (255, 190), 0)
    msg.pack(M.MAVLink(None))
    assert msg.y == 2**31 - 1 and msg.z == F32_MAX


# ---- regressions: signing ------------------------------------------------------------------------

def test_a_forged_signed_packet_cannot_lock_out_the_ground_station(mav_signed):
    """pymavlink records a stream's timestamp before checking the signature: one forged packet with
    a far-future timestamp made the vehicle refuse every genuine packet of that stream."""
    h = mav_signed
    forged = packet(h, "HEARTBEAT", Signer(b"\x01" * 32, link_id=0), timestamp=2**48 - 2, type=6)
    rejected = h.vehicle.counters.signature_rejected
    feed_and_tick(h, [forged])  # the ground station's own stream (link 0, 255/190), the wrong key
    assert h.vehicle.counters.signature_rejected == rejected + 1
    before = h.vehicle.counters.messages_in
    h.signer.timestamp = max(h.signer.timestamp, h.link.channel.mav.signing.timestamp)
    feed_and_tick(h, [packet(h, "HEARTBEAT", h.signer, type=6)])
    assert h.vehicle.counters.messages_in == before + 1, "the genuine ground station was locked out"


def test_an_unsigned_packet_is_refused_and_counted_while_signing_is_on(mav_signed):
    h = mav_signed
    before = h.vehicle.counters.signature_rejected
    feed_and_tick(h, [packet(h, "COMMAND_LONG", None, target_system=1, target_component=1,
                             command=M.MAV_CMD_COMPONENT_ARM_DISARM, param1=1.0)])
    assert h.vehicle.counters.signature_rejected == before + 1


# ---- regressions: the CAN ports -------------------------------------------------------------------

def test_frames_from_unknown_nodes_are_dropped_and_counted():
    from bridge.bus.canbus import BusSpec, open_bus, private_channel
    from bridge.dronecan.port import CanPort
    from bridge.harness.sim import FIRMWARE_RX

    ch = private_channel("unknown-nodes")
    fw = CanPort(open_bus(BusSpec("virtual"), ch), 10, FIRMWARE_RX, known_sources={20, 30, 40})
    other = CanPort(open_bus(BusSpec("virtual"), ch), None, set())
    try:
        other.send(NodeStatus(uptime_sec=1), 99)
        other.send(GlobalNavigationSolution(), 77)
        other.send(NodeStatus(uptime_sec=2), 40)
        got = fw.receive()
        assert [(r.source_node_id, type(r.message)) for r in got] == [(40, NodeStatus)]
        assert fw.counters.unknown_sources == 2
    finally:
        fw.close(), other.close()


def test_the_simulations_ports_listen_to_their_peers_only():
    from bridge.harness.sim import Simulation
    from bridge.files import config

    with Simulation(config.load()) as sim:
        fw, board = sim._ports
        assert fw.known_sources == {20, 30, 40} and board.known_sources == {10}


def test_a_transfer_id_wrap_delivers_every_transfer():
    from bridge.dronecan.dsdl import BY_TYPE
    from bridge.dronecan.port import SIGNATURES
    from bridge.dronecan.transport import Reassembler, TransferIdCounter, encode_transfer

    c = BY_TYPE[ArrayCommand]
    r = Reassembler(SIGNATURES)
    tids = TransferIdCounter()
    got = 0
    for i in range(70):  # more than two wraps of the 5-bit transfer ID
        payload = c.encode(ArrayCommand(tuple(Command(1, 0, i / 100) for _ in range(4))))
        for cid, data in encode_transfer(c.dtid, c.signature, payload, 10, tids.next(c.dtid, 10), 8):
            got += r.feed(cid, data, i * 0.02) is not None
    assert got == 70 and sum(r.counters.as_dict().values()) == 0


def test_a_flood_of_foreign_frames_at_line_rate_changes_nothing():
    h = CanHarness(seed=26, spoof=False, faults=False, flood_fps=9000.0, twin=True)
    try:
        r = h.run(15_000)
        assert r.ok, ok(r)
        assert r.counters["firmware"]["backlog_deferred"] == 0
    finally:
        h.close()


def test_refusal_counters_reach_sys_status_and_the_vehicle_status():
    h = MavlinkHarness(seed=27)
    try:
        feed_and_tick(h, [b"garbage-garbage", packet(h, "COMMAND_LONG", target_system=1,
                                                             target_component=1, command=31999)])
        st = h.vehicle.status()
        assert st["refused"]["commands"] == 1 and st["can"]["frames_received"] > 0
        msg = h.vehicle.telemetry.sys_status()
        assert msg.errors_count1 == h.vehicle.mavlink_refusals() >= 2
        assert msg.errors_count2 == h.vehicle.can_refusals()
    finally:
        h.close()


def test_rudder_held_by_a_node_failsafe_respects_a_lowered_rudder_limit():
    from bridge.api import Emulator

    with Emulator(mavlink=[], params_file=None, overrides={"plant.rudder.limit_deg": 45.0}) as emu:
        emu.step(0.1)
        fw = emu.firmware
        assert fw.params["RUD_LIMIT_DEG"] == fw.params["RUD_SCALE_DEG"] == 45.0
        fw.params.set("FS_NODE_ACTION", 1)
        fw.set_mode(ModeId.MANUAL, emu.now_s)
        fw.arm(emu.now_s)
        emu.step(0.1)
        fw.manual_input(1.0, emu.now_s)
        emu.step(0.5)
        emu.sim.board.nav.data_silent = True  # the navigation data stops: a node failsafe, holding
        emu.step(0.2)
        fw.params.set("RUD_LIMIT_DEG", 10.0)
        emu.step(0.1)
        assert fw.status.node_failsafe
        assert abs(fw.status.rudder_cmd_rad) <= math.radians(10.0) + 1e-9


# ---- regressions: files ------------------------------------------------------------------------

def load_error(files_h: FileHarness, kind: str, data: bytes) -> str:
    """Load `data` as a `kind` file; the error it was refused with. The harness checks that it is
    the right kind of error, one line, starting with the file's name, and short."""
    message = files_h.one(kind, data)
    assert files_h.report.ok, ok(files_h.report)
    assert message is not None, "the file was accepted"
    return message


@pytest.mark.parametrize("kind, data", [
    ("config", b'plant: {"a\\nb": 1}\n'),                                   # a key with a newline
    ("config", b'autopilot: {"x\\ny": {z: 1}}\n'),
    ("mission_yaml", b'items: [{heading: {"a\\nb": 1}}]\n'),
    ("config", b"seed: " + b"A" * 100_000 + b"\n"),                        # a huge value
    ("config", b"autopilot: {rate_hz: '" + b"B" * 100_000 + b"'}\n"),
    ("parm", b"X" * 50_000 + b"\n"),                                       # a huge line
    ("parm", b"HSM_BETA " + b"9" * 50_000 + b"x\n"),
    ("config", b"autopilot: " + b"[" * 3000 + b"]" * 3000 + b"\n"),       # nested too deeply
    ("plan", b'{"fileType": "Plan", "mission": ' + b"[" * 3000 + b"]" * 3000 + b"}"),
    ("config", b"seed: " + b"9" * 5000 + b"\n"),                           # an int Python will not read
    ("plan", b'{"fileType": "Plan", "mission": {"items": [], "x": ' + b"9" * 5000 + b"}}"),
    ("config", b"seed: 1" + b"0" * 400 + b"\n"),                           # an int beyond any float
    ("config", b"autopilot: {rate_hz: 1" + b"0" * 400 + b"}\n"),
    ("plan", b'{"fileType": "Plan", "mission": {"items": [{"type": "SimpleItem", "command": 16, "frame": 3, '
             b'"params": [0, 0, 0, 0, 1' + b"0" * 400 + b', 1, 0]}]}}'),
    ("plan", b'{"fileType": "Plan", "mission": {"items": [], "plannedHomePosition": [{"a": 1}, 2, 3]}}'),
    ("plan", b'{"fileType": "Plan", "mission": {"items": [], "plannedHomePosition": [NaN, 1e999, 0]}}'),
    ("plan", b'{"fileType": "Plan", "mission": {"items": 7}}'),            # items not a list
    ("plan", b'{"fileType": "Plan", "mission": {"items": [{"type": "SimpleItem", "command": 16, "frame": 3, '
             b'"params": [0, 0, 0, 0, 36.8, -121.9, 0], "autoContinue": "yes"}]}}'),
    ("plan", b'{"fileType": "Plan", "mission": {"items": []}, "auvemu": {"name": [1]}}'),
    ("plan", b'{"fileType": "Plan", "mission": {"items": [{"type": "SimpleItem", "command": 1' + b"0" * 300
             + b', "frame": 3, "params": [0, 0, 0, 0, 0, 0, 0]}]}}'),
    ("config", b'vehicle: "a\\0b.yaml"\n'),                                 # a NUL byte in a file name
    ("mission_yaml", b"items: [{waypoint: {north_m: 300000, east_m: 0}}]\n"),  # beyond MISSION_ITEM_INT
])
def test_hostile_file_is_refused_in_one_short_line_naming_the_file(files, kind, data):
    load_error(files, kind, data)


def test_an_alias_bomb_in_the_autopilot_section_is_refused_at_once(files):
    """At once: counted in Python function calls (the same on any machine, fast or loaded), not in
    seconds. Walking the bomb's 10**9 leaves would take at least that many; its refusal takes
    21 480 (measured), and the bound leaves room for the loader's own changes."""
    lines = ["a: &l0 {a: 1, b: 1, c: 1, d: 1, e: 1, f: 1, g: 1, h: 1, i: 1, j: 1}"]
    for i in range(1, 9):  # 10**9 leaves if walked
        lines.append(f"b{i}: &l{i} {{" + ", ".join(f"{k}: *l{i - 1}" for k in "abcdefghij") + "}")
    doc = "anchors:\n" + "\n".join("  " + x for x in lines) + "\nautopilot: *l8\n"
    calls = [0]

    def count(frame, event, arg):
        if event == "call":
            calls[0] += 1

    sys.setprofile(count)
    try:
        load_error(files, "config", doc.encode())
    finally:
        sys.setprofile(None)
    assert 0 < calls[0] < 1_000_000


def test_error_messages_keep_their_shape_for_ordinary_mistakes(tmp_yaml):
    from bridge.files import config

    for text, expected in (("plant:\n  rudder:\n    limit_dge: 25\n",
                            "plant.rudder.limit_dge: unknown key (did you mean 'limit_deg'?)"),
                           ("autopilot:\n  hosmc:\n    betta: 1.0\n",
                            "autopilot.hosmc.betta: unknown key (did you mean 'autopilot.hosmc.beta'?)"),
                           ("plant:\n  rudder:\n    lag_s: fast\n", "plant.rudder.lag_s: 'fast' is not allowed")):
        with pytest.raises(config.ConfigError, match=None) as e:
            config.load(mission=tmp_yaml(text))
        assert expected in str(e.value)


def test_the_oracles_trial_set_keeps_the_boot_values_in_effect():
    """The oracle's snapshot builds its trial set as Params does (`boot=`): a pending full scale
    is not taken for the one in effect, so a travel beyond the servo's is predicted refused."""
    values = {**Params().as_dict(), "RUD_SCALE_DEG": 40.0}
    snap = _Snapshot(values, {"RUD_SCALE_DEG": 20.0})
    trial = snap.with_values({"RUD_LIMIT_DEG": 30.0})
    assert trial["RUD_LIMIT_DEG"] == 30.0 and trial.active("RUD_SCALE_DEG") == 20.0
    assert predicted_param_value(snap, "RUD_LIMIT_DEG", 30.0, M.MAV_PARAM_TYPE_REAL32, 50) is None
    assert predicted_param_value(snap, "RUD_LIMIT_DEG", 15.0, M.MAV_PARAM_TYPE_REAL32, 50) == 15.0
