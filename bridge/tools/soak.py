"""Soak: the whole vehicle for many simulated hours in lockstep, as a ground station uses it.

A mission loops (when it completes, the client sets its current item back to 0 over MAVLink),
and a pymavlink client on loopback polls parameters (one PARAM_REQUEST_READ a second, a full
PARAM_REQUEST_LIST every ten minutes) and reads all telemetry. Measured:

* resident memory (VmRSS) every simulated minute; its growth after the warm-up (the first
  tenth of the run, at least ten minutes), which must stay within `--max-rss-growth-mb` (5 MB),
  and its slope over the run's second half (least squares, MB per simulated hour), which must
  stay within `--max-rss-slope-mb-h` (0.1 MB/h: a steady 0.17 MB/h, 4 MB a day, passed the
  total of a 4-hour soak and would not have passed this). Each sample follows a full garbage
  collection: what grows is what the process keeps, not garbage waiting for the collector;
* time: the firmware's count of control periods against the scheduler's ticks; every
  `time_boot_ms` the client receives against the simulated time it reads it at (it may lag by
  the client's polling period, never run ahead or go back); SYSTEM_TIME's date against its
  `time_boot_ms` (their difference never changes);
* wall time, ticks per second, mission loops, parameters received, refusals.

`auvemu soak --hours 24` is the long run; CI runs `--hours 1`. It prints one JSON object and
exits 1 if a limit is broken.
"""

from __future__ import annotations

import os
import random
from dataclasses import dataclass, field
from pathlib import Path

from autopilot.scheduler import Task, rate_at_most
from bridge.files.shipped import shipped

MISSION = shipped("missions", "box_loop.yaml")
SAMPLE_S = 600.0  # the samples the JSON lists
SLOPE_SAMPLE_S = 60.0  # the samples the slope is fitted to
MIN_HOURS = 0.5  # the ten-minute warm-up and two memory samples after it
POLL_HZ = 10


def rss_mb() -> float:
    """Resident set size now (Linux /proc; elsewhere the peak, from getrusage)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


@dataclass
class SoakClient:
    """A ground station on loopback: drains telemetry, polls parameters, loops the mission."""

    conn: object
    target: tuple[int, int]
    rng: random.Random
    param_count: int
    params_received: int = 0
    mission_loops: int = 0
    time_boot_checked: int = 0
    time_boot_max_lag_ms: int = 0
    time_boot_ahead: int = 0  # messages stamped after the time they were read at: must stay 0
    time_boot_backwards: int = 0  # a time_boot_ms below the one before it: must stay 0
    _last_boot_ms: int = -1
    unix_minus_boot_us: list[int] = field(default_factory=lambda: [0, 0])  # SYSTEM_TIME's, min and max
    system_times: int = 0
    _next_read_s: float = 0.0
    _next_list_s: float = 0.0
    _hb_due_s: float = 0.0
    _loop_sent_for: int = -1
    _seen_active: bool = False
    errors: list[str] = field(default_factory=list)

    def poll(self, now_s: float) -> None:
        from pymavlink import mavutil

        mav = self.conn.mav
        now_ms = int(round(now_s * 1000))
        while True:
            m = self.conn.recv_match(blocking=False)
            if m is None:
                break
            kind = m.get_type()
            if kind == "PARAM_VALUE":
                self.params_received += 1
            elif kind == "MISSION_CURRENT":
                self._on_mission_current(m)
            elif kind == "SYSTEM_TIME":
                # the date and the boot clock must move together: their difference never changes
                d = m.time_unix_usec - 1000 * m.time_boot_ms
                lo, hi = self.unix_minus_boot_us
                self.unix_minus_boot_us = [d, d] if not self.system_times else [min(lo, d), max(hi, d)]
                self.system_times += 1
            boot_ms = getattr(m, "time_boot_ms", None)
            if boot_ms is not None:
                self.time_boot_checked += 1
                lag = now_ms - boot_ms
                if lag < 0:
                    self.time_boot_ahead += 1
                if boot_ms < self._last_boot_ms:
                    self.time_boot_backwards += 1
                self._last_boot_ms = boot_ms
                self.time_boot_max_lag_ms = max(self.time_boot_max_lag_ms, lag)
        if now_s >= self._hb_due_s:
            self._hb_due_s = now_s + 1.0
            mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        if now_s >= self._next_read_s:
            self._next_read_s = now_s + 1.0
            mav.param_request_read_send(*self.target, b"", self.rng.randrange(self.param_count))
        if now_s >= self._next_list_s:
            self._next_list_s = now_s + 600.0
            mav.param_request_list_send(*self.target)

    def _on_mission_current(self, m) -> None:
        from pymavlink import mavutil

        M = mavutil.mavlink
        if m.mission_state == M.MISSION_STATE_ACTIVE:
            self._seen_active = True
        elif m.mission_state == M.MISSION_STATE_COMPLETE and self._seen_active:
            self._seen_active = False
            self.mission_loops += 1
            self.conn.mav.command_long_send(*self.target, M.MAV_CMD_DO_SET_MISSION_CURRENT, 0, 0, 1, 0, 0, 0, 0, 0)


def live_rss_mb() -> float:
    """Resident memory after a full garbage collection: what the process holds, not the cyclic
    garbage that waits for the collector's next full pass (which, in a long lockstep run, comes
    only once a quarter more objects have been promoted, and made RSS rise for hours, then fall)."""
    import gc

    gc.collect()
    return rss_mb()


def rss_slope(samples: list[tuple[float, float]], from_s: float) -> float | None:
    """The least-squares slope of (simulated s, MB) samples from `from_s` on, in MB per hour; None
    with fewer than three."""
    import numpy as np

    t, mb = zip(*[(ts, m) for ts, m in samples if ts >= from_s - 1e-6]) if samples else ((), ())
    if len(t) < 3:
        return None
    return float(np.polyfit(np.asarray(t) / 3600.0, np.asarray(mb), 1)[0])


def run(hours: float, seed: int = 1, mission: Path = MISSION, max_growth_mb: float = 5.0, progress=None,
        max_slope_mb_h: float = 0.1) -> dict:
    """The soak; `progress(now_s, end_s)`, if given, hears how far it has got (a progress bar)."""
    from pymavlink import mavutil

    from bridge.harness.emulator import Emulator

    duration_s = hours * 3600.0
    warmup_s = max(SAMPLE_S, round(duration_s / 10 / SAMPLE_S) * SAMPLE_S)
    with Emulator(mission=mission, overrides={"seed": seed}, mavlink=["tcpin:127.0.0.1:0"],
                  start_mission=True) as emu:
        conn = mavutil.mavlink_connection(emu.mavlink_address, source_system=255, source_component=190,
                                          dialect="all", retries=3)
        client = SoakClient(conn, (emu.vehicle.sysid, emu.vehicle.compid), random.Random(seed), len(emu.params))
        samples: list[tuple[float, float]] = []
        sched = emu.sim.scheduler
        poll_hz = rate_at_most(emu.sim.rate_hz, POLL_HZ)
        emu.add_task(Task("soak_client", poll_hz, client.poll))
        emu.add_task(Task("soak_sample", 1.0 / SLOPE_SAMPLE_S, lambda now: samples.append((now, live_rss_mb()))))
        emu.run(duration_s, progress=progress)
        end_s, ticks, wall_s = emu.now_s, sched.tick, sched.wall_time_s  # the scheduler's stopwatch
        control_ticks = emu.firmware.status.ticks  # the firmware's own count of control periods
        fw = emu.firmware
        refusals = emu.vehicle.counters.as_dict()
        overruns = sched.overruns
        conn.close()
    after = [mb for t, mb in samples if t >= warmup_s - 1e-6]
    growth = (max(after) - after[0]) if after else 0.0
    slope_from_s = max(warmup_s, duration_s / 2)
    slope = rss_slope(samples, slope_from_s)
    listed = [(t, mb) for t, mb in samples if abs(t / SAMPLE_S - round(t / SAMPLE_S)) < 1e-6]
    spread_us = client.unix_minus_boot_us[1] - client.unix_minus_boot_us[0]
    lag_limit_ms = int(1000 / poll_hz + 1000 / fw.rate_hz)
    result = {
        "simulated_h": end_s / 3600.0,
        "wall_s": round(wall_s, 1),
        "ticks": ticks,
        "ticks_per_s": round(ticks / wall_s),
        "realtime_factor": round(end_s / wall_s, 1),
        "rss_mb": {
            "warmup_end": round(after[0], 2) if after else None,
            "max_after_warmup": round(max(after), 2) if after else None,
            "growth": round(growth, 2),
            "limit_growth": max_growth_mb,
            "slope_mb_per_h": None if slope is None else round(slope, 4),
            "slope_from_h": round(slope_from_s / 3600, 3),
            "limit_slope_mb_per_h": max_slope_mb_h,
            "samples": [[round(t / 3600, 3), round(mb, 2)] for t, mb in listed],
        },
        "time": {
            "control_ticks_minus_scheduler_ticks": control_ticks - ticks,
            "system_time_checked": client.system_times,
            "system_time_unix_minus_boot_spread_us": spread_us,
            "time_boot_ms_backwards": client.time_boot_backwards,
            "time_boot_ms_checked": client.time_boot_checked,
            "time_boot_ms_ahead": client.time_boot_ahead,
            "time_boot_ms_max_lag_ms": client.time_boot_max_lag_ms,
            "time_boot_ms_limit_lag_ms": lag_limit_ms,
        },
        "mission_loops": client.mission_loops,
        "params_received": client.params_received,
        "overruns": overruns,
        "mavlink_counters": refusals,
    }
    failures = []
    if growth > max_growth_mb:
        failures.append(f"RSS grew {growth:.2f} MB after warm-up (limit {max_growth_mb:g} MB)")
    if slope is not None and slope > max_slope_mb_h:
        failures.append(f"RSS grew {slope:.3f} MB per simulated hour over the second half "
                        f"(from {slope_from_s / 3600:g} h; limit {max_slope_mb_h:g} MB/h)")
    if len(after) < 2 or slope is None:
        failures.append(f"too short to measure memory: {len(after)} samples after the warm-up")
    if control_ticks != ticks:
        failures.append(f"the control task ran {control_ticks} times in {ticks} ticks")
    if spread_us > 1000:  # SYSTEM_TIME's two fields are each rounded to the millisecond at most
        failures.append(f"SYSTEM_TIME's date drifted from its time_boot_ms by {spread_us} µs")
    if client.time_boot_ahead or client.time_boot_backwards or client.time_boot_max_lag_ms > lag_limit_ms:
        failures.append(f"time_boot_ms off: {client.time_boot_ahead} ahead, {client.time_boot_backwards} backwards, "
                        f"max lag {client.time_boot_max_lag_ms} ms (limit {lag_limit_ms} ms)")
    if client.time_boot_checked == 0 or client.params_received == 0 or client.system_times == 0:
        failures.append("the client received no telemetry, no SYSTEM_TIME or no parameters")
    if client.mission_loops == 0:
        failures.append("the mission never completed a loop")
    result["ok"] = not failures
    result["failures"] = failures
    return result
