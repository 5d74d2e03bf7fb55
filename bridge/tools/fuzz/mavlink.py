"""The MAVLink fuzz harness: a vehicle in lockstep fed by `MavGen`, checked by `MavOracle`."""

from __future__ import annotations

import random
import time
from collections import deque

from bridge.mavlink.dialect import mavlink as M
from bridge.tools.fuzz.common import Findings, LoopWatch, Report, _emulator
from bridge.tools.fuzz.mavlink_gen import FuzzLink, MavGen, Signer
from bridge.tools.fuzz.mavlink_oracle import MavOracle




class MavlinkHarness:
    """A vehicle in lockstep with an in-memory link, fed by `MavGen`, watched by `MavOracle` and
    `LoopWatch`. `signing` starts the vehicle with a signing passphrase (and signs most of what
    we send with its key)."""

    def __init__(self, seed: int = 0, signing: bool = False, per_tick: int = 50,
                 check_output_every: int = 8) -> None:
        self.rng = random.Random(seed)
        self.report = Report("mavlink-signed" if signing else "mavlink", seed)
        self.findings = Findings(self.report)
        passphrase = "fuzz" if signing else None
        self.emu = _emulator(signing_passphrase=passphrase)
        self.vehicle = self.emu.vehicle
        self.link = FuzzLink(self.vehicle.sysid, self.vehicle.compid)
        self.vehicle.links.append(self.link)
        # a reboot would replace the vehicle this harness and its oracle watch: MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
        # is fuzzed for its refusals (DENIED here, UNSUPPORTED, FAILED armed); the reboot itself is
        # tested in tests/mavlink/test_reboot.py
        self.vehicle.reboot = None
        self.gen = MavGen(self.rng, self.vehicle)
        self.oracle = MavOracle(self.vehicle, self.findings)
        self.per_tick = per_tick
        self.check_output_every = check_output_every
        self.signer: Signer | None = None
        self.ledger: dict = {}  # per signing stream, the newest timestamp a key holder sent
        if signing:
            from bridge.mavlink.vehicle import signing_key

            self.signer = Signer(signing_key(passphrase), ledger=self.ledger)
        self.history: deque[bytes] = deque(maxlen=256)
        self._pending: list[bytes] = []
        self._ticks = 0
        self._out_parser = M.MAVLink(None)
        self._out_parser.robust_parsing = True
        self.emu.step(0.02)  # the link's channel is set up (and signing armed) on its first tick
        self.watch = LoopWatch(self.emu, self.findings)

    # ---- signing as a ground station that has (mostly) the right key ------------------------
    def _sign_with(self) -> Signer | None:
        key = self.vehicle.key
        if key is None:
            return None
        rng = self.rng
        ch_ts = self.link.channel.mav.signing.timestamp
        if self.signer is None or self.signer.key != key:
            self.signer = Signer(key, ledger=self.ledger)
        self.signer.timestamp = max(self.signer.timestamp, ch_ts)
        r = rng.random()
        if r < 0.85:
            return self.signer
        if r < 0.93:
            return Signer(rng.randbytes(32), 0, ch_ts + rng.choice((1, 10**6, 2**48 - 1)))  # forged
        return None  # unsigned

    # ---- inputs -------------------------------------------------------------------------------
    def next_inputs(self) -> list[bytes]:
        """One input, or a few (a session, a reordered burst)."""
        rng = self.rng
        gen = self.gen
        r = rng.random()
        if r < 0.08:
            return [gen.garbage()]
        if r < 0.22 and self.history:
            return [gen.mutate(rng.choice(self.history))]
        if r < 0.30 and self.history:
            return [rng.choice(self.history)]  # a replay
        if r < 0.36:
            burst = [gen.handled_packet(self._sign_with()) for _ in range(rng.randrange(2, 7))]
            rng.shuffle(burst)  # reordered
            return burst
        if r < 0.44:
            return [gen.any_packet(self._sign_with())]
        if r < 0.52:
            return self.session()
        return [gen.handled_packet(self._sign_with())]

    def session(self) -> list[bytes]:
        """What a ground station does in a few packets: heartbeat, arm, modes, a mission upload,
        a turn, so that the random traffic meets an armed vehicle in every mode."""
        rng = self.rng
        g = self.gen
        s = self._sign_with
        k = rng.randrange(5)
        if k == 0:
            return [g.message("HEARTBEAT", s(), type=M.MAV_TYPE_GCS, autopilot=M.MAV_AUTOPILOT_INVALID)]
        if k == 1:
            return [g.message("COMMAND_LONG", s(), target_system=1, target_component=1,
                              command=M.MAV_CMD_COMPONENT_ARM_DISARM, param1=1.0)]
        if k == 2:
            mode = rng.choice((0, 3, 4, 4, 19))
            return [g.message("COMMAND_LONG", s(), target_system=1, target_component=1,
                              command=M.MAV_CMD_DO_SET_MODE, param1=1.0, param2=float(mode))]
        if k == 3:
            n = rng.randrange(1, 5)
            out = [g.message("MISSION_COUNT", s(), target_system=1, target_component=1, count=n)]
            for i in range(n):
                v = {"target_system": 1, "target_component": 1, "seq": i, "autocontinue": 1, "_int": True}
                g._valid_item(v)
                del v["_int"]
                out.append(g.message("MISSION_ITEM_INT", s(), **v))
            return out
        return [g.message("COMMAND_LONG", s(), target_system=1, target_component=1,
                          command=M.MAV_CMD_CONDITION_YAW, param1=rng.uniform(0, 360))]

    def feed(self, data: bytes) -> None:
        self.link.feed(data)
        self.report.inputs += 1
        if data[:1] in (b"\xfd", b"\xfe"):
            self.history.append(data)

    def tick(self) -> None:
        capture = self.check_output_every and self._ticks % self.check_output_every == 0
        self.link.capture = bool(capture)
        now = self.emu.now_s
        self.watch.tick()
        self.oracle.check(now)
        self._check_streams(now)
        if capture:
            self._check_output(now)
        self._ticks += 1

    def _check_streams(self, now_s: float) -> None:
        """Only the key's holder moves a signing stream on: a packet that failed its signature
        must leave the stream's timestamp where it was (else the genuine sender is locked out)."""
        streams = self.link.channel.mav.signing.stream_timestamps
        for stream, ts in list(streams.items()):
            if ts > self.ledger.get(stream, -1):
                self.findings.violation(f"t={now_s:.2f} s: signing stream {stream} moved to timestamp {ts} by a "
                                        "packet nobody with the key sent; its genuine sender is now refused")
                if stream in self.ledger:
                    streams[stream] = self.ledger[stream]
                else:
                    del streams[stream]

    def _check_output(self, now_s: float) -> None:
        """What the vehicle sent in this tick parses as MAVLink, packet by packet."""
        data = bytes(self.link.sent)
        self.link.sent.clear()
        if not data:
            return
        parser = self._out_parser
        for m in parser.parse_buffer(data) or []:
            if m.get_type() == "BAD_DATA":
                self.findings.violation(f"t={now_s:.2f} s: the vehicle sent bytes that do not parse: {m.reason}")
                break

    def run(self, n_inputs: int, progress=None) -> Report:
        """`progress(report)`, if given, is called as the inputs go in (a progress bar)."""
        start = time.perf_counter()
        t0 = self.emu.now_s
        fed_this_tick = 0
        while self.report.inputs < n_inputs:
            for data in self.next_inputs():
                self.feed(data)
                fed_this_tick += 1
            if fed_this_tick >= self.per_tick:
                self.tick()
                fed_this_tick = 0
                if progress is not None:
                    progress(self.report)
        self.tick()
        self.finish(start, t0)
        return self.report

    def finish(self, start: float, t0: float) -> None:
        r = self.report
        r.wall_time_s += time.perf_counter() - start
        r.sim_time_s = self.emu.now_s - t0
        self.fill()
        if r.refusals == 0 and r.inputs > 100:
            self.findings.violation("no refusal was counted at all")

    def fill(self) -> None:
        """The report's counters, as they are now."""
        r = self.report
        r.counters = self.oracle.refusals()
        r.refusals = sum(r.counters.values()) - r.counters["unhandled"]

    def close(self) -> None:
        self.emu.close()


