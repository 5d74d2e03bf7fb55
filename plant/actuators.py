"""Actuator models: the rudder servo (and any control-surface servo) and the propeller.

The rudder is a first-order lag towards the commanded angle, with its slew rate limited and its
travel clamped: δ̇ = clamp((clamp(δc, ±limit) − δ)/τ, ±rate). With τ = 0 the rudder is ideal in
lag and moves to the (clamped) command at once, or as fast as the rate limit allows within one
step. The propeller is a first-order lag on shaft speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class RudderParams:
    limit_rad: float = math.radians(20.0)
    rate_limit_radps: float = math.radians(20.0)  # math.inf: no rate limit
    lag_s: float = 0.1  # first-order time constant; 0: no lag

    @property
    def ideal_lag(self) -> bool:
        return self.lag_s <= 0.0


ServoParams = RudderParams
"""Any control-surface servo (rudder, stern planes, bow planes): travel, slew rate and lag."""


@dataclass(frozen=True, slots=True)
class PropellerParams:
    lag_s: float = 1.0
    max_speed_radps: float = 300.0  # shaft speed at full ESC command (±8191)


def clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def rudder_rate(position_rad: float, command_rad: float, p: RudderParams) -> float:
    """δ̇ for a rudder with lag (p.lag_s > 0): the lag's rate, limited by the slew rate."""
    target = clamp(command_rad, -p.limit_rad, p.limit_rad)
    rate = (target - position_rad) / p.lag_s
    return clamp(rate, -p.rate_limit_radps, p.rate_limit_radps)


def rudder_lagless_step(position_rad: float, command_rad: float, p: RudderParams, dt: float) -> float:
    """New position of a rudder without lag after one step: towards the clamped command, at most rate·dt."""
    target = clamp(command_rad, -p.limit_rad, p.limit_rad)
    max_move = p.rate_limit_radps * dt
    return position_rad + clamp(target - position_rad, -max_move, max_move)


def propeller_rate(speed_radps: float, command_radps: float, p: PropellerParams) -> float:
    target = clamp(command_radps, -p.max_speed_radps, p.max_speed_radps)
    if p.lag_s <= 0.0:
        return 0.0
    return (target - speed_radps) / p.lag_s
