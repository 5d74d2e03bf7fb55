"""Data faults that a live node can have: checks on what the navigation sensor and the rudder
servo say, beyond whether they speak at all (that is `health`).

Navigation solution (`NavGate`), each refusal counted by kind:

* a non-finite field the firmware uses (NaN, ±inf): refused;
* frozen: the same solution repeated, either with the same timestamp, or with the same position,
  attitude and velocities while the vehicle was moving (a moving vehicle's true position changes
  every sample): refused;
* a heading jump: the measured heading differs from the estimate's one-step prediction by more
  than NAV_JUMP_DEG (30° by default; the vehicle turns at a few degrees a second, ≤ 0.2° a
  sample at 50 Hz). Refused, until the new heading has persisted for NAV_REALIGN_S; then it is
  taken as a sensor realignment, the estimate is reset to it, and the firmware says so. The first
  sample after an outage (none for FS_MISSED periods) is not judged: the prediction it would be
  compared with is dead reckoning by then, so it is taken as a realignment at once.

Refusals of one kind in a row are one episode: the firmware says so once, with the numbers of the
first (`detail`), and the health monitor reports the kind, so a noisy sensor cannot flood the
ground station.

A refused sample does not count as data, so a fault that persists makes the navigation stream
stale and the health monitor declares the node lost after FS_MISSED periods, with the refusal as
its reason. A single bad sample costs one period and is otherwise harmless.

Rudder (`RudderWatch`): the servo reports a position more than RUD_STUCK_DEG from the command,
and has not moved by RUD_MOVE_DEG, for RUD_STUCK_S: stuck. It is freed once it moves again, or
once the command comes back within half the band of where it sits (the next mismatch then
re-detects it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from autopilot.geo import quaternion_xyzw_to_yaw, wrap_pi
from autopilot.messages import GlobalNavigationSolution

MOVING_MPS = 0.05
RUD_MOVE_DEG = 0.25


def _finite(nav: GlobalNavigationSolution) -> bool:
    """All the fields the firmware uses are finite (a sum is finite only if every term is)."""
    return math.isfinite(
        nav.latitude + nav.longitude + sum(nav.orientation_xyzw) + sum(nav.linear_velocity_body)
        + sum(nav.angular_velocity_body)
    )


def _used(nav: GlobalNavigationSolution) -> tuple:
    return nav.latitude, nav.longitude, nav.orientation_xyzw, nav.linear_velocity_body, nav.angular_velocity_body


REFUSALS = {
    "nonfinite": "non-finite field",
    "frozen": "frozen (the same solution repeated)",
    "jump": "heading jump refused",
}


@dataclass
class NavGate:
    jump_rad: float
    realign_s: float
    stale_s: float  # no sample for this long: the next is not judged against a stale prediction
    counts: dict[str, int] = field(default_factory=lambda: {"nonfinite": 0, "frozen": 0, "jump": 0, "realigned": 0})
    detail: str = ""  # what the latest refusal or realignment was, with its numbers
    _last: GlobalNavigationSolution | None = None
    _seen_s: float | None = None  # when the latest finite, fresh sample came (accepted or not)
    _jump_since_s: float | None = None

    def check(self, nav: GlobalNavigationSolution, predicted_heading_rad: float | None, moving: bool,
              now_s: float) -> tuple[str, str | None]:
        """("accept", None), ("reject", kind) with kind a key of REFUSALS, or ("realign", None);
        `detail` then says what it was, with its numbers."""
        if not _finite(nav):
            self.counts["nonfinite"] += 1
            self.detail = REFUSALS["nonfinite"]
            return "reject", "nonfinite"
        last = self._last
        # a timestamp of 0 is DroneCAN's "unknown": only a known timestamp that repeats says frozen
        if last is not None and ((nav.timestamp and nav.timestamp == last.timestamp)
                                 or (moving and _used(nav) == _used(last))):
            self.counts["frozen"] += 1
            self.detail = REFUSALS["frozen"]
            return "reject", "frozen"
        self._last = nav
        seen, self._seen_s = self._seen_s, now_s
        if predicted_heading_rad is None:
            self._jump_since_s = None
            return "accept", None
        jump = wrap_pi(quaternion_xyzw_to_yaw(nav.orientation_xyzw) - predicted_heading_rad)
        if abs(jump) <= self.jump_rad:
            self._jump_since_s = None
            return "accept", None
        if seen is None or now_s - seen > self.stale_s + 1e-9:
            # the first sample after an outage: the prediction is dead reckoning, not a reference
            self._jump_since_s = None
            self.counts["realigned"] += 1
            gap = "" if seen is None else f" after {now_s - seen:.1f} s without navigation"
            self.detail = f"heading reset by {math.degrees(jump):+.1f}°{gap}"
            return "realign", None
        if self._jump_since_s is None:
            self._jump_since_s = now_s
        if now_s - self._jump_since_s + 1e-9 >= self.realign_s:
            self._jump_since_s = None
            self.counts["realigned"] += 1
            self.detail = f"heading reset by {math.degrees(jump):+.1f}°"
            return "realign", None
        self.counts["jump"] += 1
        self.detail = f"heading jump of {math.degrees(jump):+.1f}° refused"
        return "reject", "jump"

    def refusals(self) -> int:
        return self.counts["nonfinite"] + self.counts["frozen"] + self.counts["jump"]


@dataclass
class RudderWatch:
    band_rad: float
    time_s: float
    stuck: bool = False
    _anchor: float | None = None  # where the rudder was when the mismatch began
    _since_s: float | None = None

    def update(self, command_rad: float, measured_rad: float, now_s: float) -> bool | None:
        """True when the rudder becomes stuck, False when it is freed, None when nothing changed."""
        moved = self._anchor is not None and abs(measured_rad - self._anchor) > math.radians(RUD_MOVE_DEG)
        error = abs(command_rad - measured_rad)
        if self.stuck:
            if moved or error < 0.5 * self.band_rad:
                self.stuck, self._anchor, self._since_s = False, None, None
                return False
            return None
        if error <= self.band_rad or moved or self._anchor is None:
            # no mismatch, or the rudder is on its way: (re)start watching from here
            self._anchor, self._since_s = (measured_rad, now_s) if error > self.band_rad else (None, None)
            return None
        if now_s - self._since_s + 1e-9 >= self.time_s:
            self.stuck = True
            return True
        return None


SENSOR_NAMES = ("heading", "yaw rate", "velocity")  # the navigation filter's innovations, in order


@dataclass
class ConsistencyWatch:
    """Is the navigation filter still consistent with its own sensors? Each fusion's normalised
    innovation squared (NIS = y²/S, 1 on average for a consistent filter: a χ²(1) variable) is
    averaged per sensor over `window_s` (an exponential average of that time constant); one that
    averages beyond `nis_max` means the filter's picture of its errors is wrong, and `update` says
    which sensor, once, so the firmware can reset the filter. After a reset each average starts
    again at 1 and is judged only once a window has passed."""

    nis_max: float
    window_s: float
    dt: float
    averages: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])
    _warm_s: float = 0.0  # how long the averages have run since the last start

    def restart(self) -> None:
        self.averages = [1.0, 1.0, 1.0]
        self._warm_s = 0.0

    def update(self, innovations) -> tuple[str, float] | None:
        """(sensor, its average NIS) when one has gone beyond `nis_max`, else None. `innovations`:
        the filter's per-sensor NIS of this tick, None for a sensor not fused."""
        k = min(1.0, self.dt / self.window_s)
        self._warm_s += self.dt
        worst = None
        for i, nis in enumerate(innovations):
            if nis is None or not math.isfinite(nis):
                continue
            a = self.averages[i] + k * (nis - self.averages[i])
            self.averages[i] = a
            if a > self.nis_max and (worst is None or a > worst[1]):
                worst = (SENSOR_NAMES[i], a)
        return worst if self._warm_s >= self.window_s else None
