"""Liveness and health of the bus nodes the firmware depends on, in simulated time.

Each role (rudder servo, ESC, navigation sensor) has a node ID and three ways to be lost:

* its data stream is silent for FS_MISSED expected periods (the servo's Status and the navigation
  solution are expected every control period, the ESC's Status every 0.1 s, its ≥ 10 Hz rate);
* its NodeStatus is silent for FS_NODE_TIMEOUT seconds, or reports HEALTH_ERROR or worse;
* the firmware finds a fault in its data (`faults`: a stuck servo; refused navigation samples make
  the stream stale, with the refusal as the reason).

A node that has never been heard is missing. `update` returns the roles whose state changed, so
the firmware can act and tell the ground station once per change.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from autopilot.messages import HEALTH_ERROR, NodeStatus

ROLES = ("rudder", "esc", "nav")
ESC_STATUS_PERIOD_S = 0.1


@dataclass
class NodeState:
    role: str
    node_id: int
    data_period_s: float
    last_data_s: float | None = None
    last_status_s: float | None = None
    health: int = 0
    mode: int = 0
    ok: bool = False
    reason: str = "never heard"
    fault: str | None = None  # a data fault the firmware found in a live stream (a stuck servo)
    refused: str | None = None  # why the latest data sample was refused, if it was


@dataclass
class HealthMonitor:
    nodes: dict[str, NodeState]
    missed_periods: int
    node_timeout_s: float
    changes: list[tuple[str, bool, str]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._roles = {n.node_id: n.role for n in self.nodes.values()}

    @classmethod
    def for_ids(cls, ids: dict[str, int], control_period_s: float, missed_periods: int, node_timeout_s: float):
        periods = {"rudder": control_period_s, "esc": max(ESC_STATUS_PERIOD_S, control_period_s), "nav": control_period_s}
        return cls({r: NodeState(r, ids[r], periods[r]) for r in ROLES}, missed_periods, node_timeout_s)

    def role_of(self, node_id: int) -> str | None:
        return self._roles.get(node_id)

    def on_data(self, role: str, now_s: float) -> None:
        n = self.nodes[role]
        n.last_data_s = now_s
        n.refused = None

    def on_refused(self, role: str, reason: str) -> None:
        """A sample that arrived but was refused: no data, and the reason if the stream goes stale."""
        self.nodes[role].refused = reason

    def set_fault(self, role: str, fault: str | None) -> None:
        self.nodes[role].fault = fault

    def on_node_status(self, role: str, msg: NodeStatus, now_s: float) -> None:
        n = self.nodes[role]
        n.last_status_s = now_s
        n.health = msg.health
        n.mode = msg.mode

    def _judge(self, n: NodeState, now_s: float) -> tuple[bool, str]:
        eps = 1e-9
        if n.ok and n.fault is None and n.health < HEALTH_ERROR and now_s - n.last_data_s <= self.missed_periods * n.data_period_s + eps \
                and now_s - n.last_status_s <= self.node_timeout_s + eps:
            return True, "ok"  # the common case, first
        if n.last_data_s is None and n.last_status_s is None:
            return False, "never heard"
        if n.last_data_s is None or now_s - n.last_data_s > self.missed_periods * n.data_period_s + eps:
            return False, n.refused or f"no data for {self.missed_periods} periods"
        if n.fault is not None:
            return False, n.fault
        if n.last_status_s is None or now_s - n.last_status_s > self.node_timeout_s + eps:
            return False, f"no NodeStatus for {self.node_timeout_s:g} s"
        if n.health >= HEALTH_ERROR:
            return False, f"reports health {('OK', 'WARNING', 'ERROR', 'CRITICAL')[n.health]}"
        return True, "ok"

    def update(self, now_s: float) -> list[tuple[str, bool, str]]:
        """Re-judge every node; return (role, ok, reason) for those whose state changed."""
        changes = []
        for n in self.nodes.values():
            ok, reason = self._judge(n, now_s)
            if ok != n.ok or (not ok and reason != n.reason):
                changes.append((n.role, ok, reason))
            n.ok, n.reason = ok, reason
        return changes

    @property
    def all_ok(self) -> bool:
        return all(n.ok for n in self.nodes.values())

    def failing(self) -> list[NodeState]:
        return [n for n in self.nodes.values() if not n.ok]
