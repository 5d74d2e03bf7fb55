"""What `auvemu run` prints while a vehicle or a fleet runs: the status lines, the banner, the
STATUSTEXT feed, and the loop's real-time record at the end (docs/ground-stations.md, 'The console')."""

from __future__ import annotations

import math

from bridge.files.text import counted


STATUS_WIDTH = 100  # the console's status line never exceeds this (docs/ground-stations.md, "The console")


def _angle(rad: float | None) -> str:
    return "---.-°" if rad is None else f"{round(math.degrees(rad), 1) % 360:05.1f}°"


def status_line(now_s: float, mode: str, armed: bool, heading_rad: float | None, setpoint_rad: float | None,
                rudder_rad: float, lost: list[str], overruns: int, p99_s: float | None,
                gcs_age_s: float | None) -> str:
    """The status line of `auvemu run`, at most STATUS_WIDTH columns whatever the state:

        time  mode  armed  hdg (estimated heading)  sp (setpoint)  rud (rudder command)
        nodes ok | LOST rud,esc,nav (bus nodes lost)   loop ok P99 | loop N over (overruns)
        gcs AGE (since the last ground-station HEARTBEAT) | gcs none
    """
    t = f"{now_s:7.1f}s" if now_s < 99999.95 else f"{now_s:7.0f}s"
    names = {"rudder": "rud"}
    nodes = "nodes ok" if not lost else "LOST " + ("all" if len(lost) >= 3 else ",".join(names.get(r, r) for r in lost))
    if overruns:
        loop = f"loop {overruns if overruns < 1000 else '999+'} over"
    elif p99_s is None:
        loop = "loop ok"
    else:
        ms = p99_s * 1e3
        loop = f"loop ok {ms:.2f}ms" if ms < 9.995 else f"loop ok {min(ms, 999):.0f}ms"
    if gcs_age_s is None:
        gcs = "gcs none"
    elif gcs_age_s < 9.95:
        gcs = f"gcs {gcs_age_s:.1f}s"
    else:
        gcs = f"gcs {gcs_age_s:.0f}s" if gcs_age_s < 999.5 else "gcs old"
    return (f"{t} {mode:<12} {'ARMED' if armed else 'disarmed':<8} hdg {_angle(heading_rad)} sp {_angle(setpoint_rad)} "
            f"rud {math.degrees(rudder_rad):+5.1f}° {nodes} {loop} {gcs}")


def _status_line(emu) -> str:
    fw = emu.firmware
    st = fw.status
    est = st.est
    sched = emu.sim.scheduler
    last = fw.gcs_last_heartbeat_s
    return status_line(
        emu.now_s, fw.mode.name, fw.armed, est.psi if est is not None and est.valid else None, st.setpoint_rad,
        st.rudder_cmd_rad, [n.role for n in fw.health.failing()], sched.overruns,
        sched.tick_period_error.percentile(99) if sched.clock.paced else None,
        None if last is None else max(0.0, emu.now_s - last))


def banner_lines(emu, mission_arg: str | None) -> list[str]:
    """What `auvemu run` says at start beyond its endpoints: the parameter file and the mission
    store in use, and what they changed: a stored parameter file silently changing the controller
    was a newcomer's surprise."""
    from autopilot.params import Params

    lines = []
    store = emu.store
    if store.path is None:
        lines.append("parameters: not kept (--params none); the configuration's values")
    elif not store.path.exists():
        lines.append(f"parameters: none stored in {store.path}; values set from a ground station will be kept there")
    else:
        table = Params()
        # a stored value the mission file or the command line overrules is not used (a warning said so)
        changed = {n: v for n, v in store.values.items() if emu.cfg.params.get(n) != v and n not in emu.overruled}
        shown = ", ".join(f"{n} {table.definition(n).display(v)}" for n, v in changed.items())
        same = sum(1 for n, v in store.values.items() if emu.cfg.params.get(n) == v)
        also = f" ({same} more stored at the configuration's value)" if same else ""
        if emu.overruled:  # the warning at start said why
            also += f" ({', '.join(emu.overruled)} not used: the mission or the command line sets it)"
        if not changed:
            lines.append(f"parameters: {store.path}: no stored value differs from the configuration{also}")
        elif len(changed) <= 6:
            lines.append(f"parameters: {store.path} changes {len(changed)} from the configuration: {shown}{also}")
        else:
            lines.append(f"parameters: {store.path} changes {len(changed)} from the configuration{also}; "
                         f"auvemu params list --params {store.path} shows them")
    ms = emu.mission_store
    where = "uploads are not kept (--mission-store none)" if ms.path is None else f"uploads are kept in {ms.path}"
    items = len(emu.cfg.mission.items)
    if mission_arg:
        lines.append(f"mission: {emu.cfg.items_source} ({counted(items, 'item')}); {where}")
    elif ms.path is not None and emu.cfg.items_source == str(ms.path):
        lines.append(f"mission: {ms.path}, the stored mission ({counted(items, 'item')}); {where}")
    elif items:
        lines.append(f"mission: {emu.cfg.items_source} ({counted(items, 'item')}); {where}")
    else:
        lines.append(f"mission: none loaded; {where}")
    return lines


def _loop_summary(s: dict, speedup: float = 1.0) -> str:
    """The real-time record of a paced run, in one line (Scheduler.realtime_summary, or a fleet's
    Fleet.realtime_summary, whose control budget names the vehicle that came nearest to it)."""
    ctl = s["budgets"].get("control")
    wall = "" if speedup == 1.0 else f" (wall time at {speedup:g}x)"
    who = f" ({ctl['vehicle']})" if ctl and "vehicle" in ctl else ""
    budget = (f"; control at most {ctl['max_ms']:.2f} ms{who} of its {ctl['budget_ms']:g} ms budget{wall}"
              if ctl else "")
    at = s["worst_start_error_at_s"]
    worst = f", worst tick start {s['worst_start_error_ms']:.2f} ms off at {at:.2f} s" if at is not None else ""
    tasks = f", {counted(s['task_overruns'], 'task')} over budget" if "task_overruns" in s else ""
    return (f"loop {counted(s['ticks'], 'tick')}, {counted(s['overruns'], 'overrun')} "
            f"({counted(s['late_ticks'], 'late tick')}{tasks}){worst}, "
            f"longest tick {s['longest_tick_ms']:.2f} ms of a {s['period_ms']:g} ms period{budget}")


class ConsoleFeed:
    """What a ground station gets as STATUSTEXT, for the console of `auvemu run`: the firmware's
    events and the vehicle's own texts (refusals, protocol notices), new ones in time order."""

    def __init__(self, emu) -> None:
        self.logs = (emu.firmware.events, emu.vehicle.texts)
        self.seen = [0, 0]

    def lines(self, prefix: str = "") -> list[str]:
        """New texts, in time order; `prefix`: the vehicle's name, in a fleet."""
        new = []
        for i, log in enumerate(self.logs):
            new.extend(log.since(self.seen[i]))
            self.seen[i] = log.total
        name = f"{prefix:<10} " if prefix else ""
        return [f"{e.t:8.2f} s  {name}{e.severity.upper():<9} {e.text}" for e in sorted(new, key=lambda e: e.t)]


def _fleet_status_line(name: str, emu) -> str:
    """One vehicle's compact status line."""
    fw = emu.firmware
    st = fw.status
    est = st.est
    hdg = _angle(est.psi if est is not None and est.valid else None)  # as the one-vehicle status line
    sp = _angle(st.setpoint_rad)
    nodes = "nodes ok" if fw.health.all_ok else "LOST " + ",".join(n.role for n in fw.health.failing())
    peers = sum(len(link.channels) for link in emu.vehicle.links[:1]) if emu.vehicle.links else 0
    return (f"{emu.now_s:8.1f} s  {name:<10} {fw.mode.name:<12} {'ARMED' if fw.armed else 'disarmed':<8} "
            f"hdg {hdg}  sp {sp}  rudder {math.degrees(st.rudder_cmd_rad):+5.1f}°  {nodes}  tcp {peers}")


def _fleet_line(fleet) -> str:
    sched = fleet.scheduler
    over = fleet.overruns
    loop = f"{sched.base_rate_hz} Hz {'ok' if not over else counted(over, 'overrun')}"
    if sched.clock.paced:
        loop += f" p99 {sched.tick_period_error.percentile(99) * 1e3:.2f} ms"
    r = fleet.routing()
    shared = ", ".join(f"{s.address} ({counted(len(s.link.channels), 'peer')})" for s in fleet.shared) \
        or "no shared endpoint"
    failed = f"  STOPPED {','.join(fleet.failed)}" if fleet.failed else ""
    return (f"{fleet.now_s:8.1f} s  {'fleet':<10} {len(fleet)} vehicles  loop {loop}  {shared}  "
            f"dropped {r.get('no_such_system', 0)} (to no system){failed}")
