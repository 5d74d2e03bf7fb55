"""Fixed-step fourth-order Runge-Kutta integration.

The plant is advanced with one classical RK4 step per scheduler tick (or an integer number of
substeps). Every step is a pure function: state, inputs, parameters and dt in, new state out;
nothing is changed in place. States are tuples of floats, which keeps a step of the 8-state
vehicle cheap enough for the lockstep benchmark without numpy's per-call overhead.
"""

from __future__ import annotations

from typing import Callable, Sequence, TypeVar

P = TypeVar("P")
U = TypeVar("U")

Derivative = Callable[[Sequence[float], U, P], Sequence[float]]


def rk4_step(f: Derivative, x: Sequence[float], u: U, p: P, dt: float) -> tuple:
    """One classical RK4 step of ẋ = f(x, u, p) with the input u held over the step (ZOH)."""
    k1 = f(x, u, p)
    h = 0.5 * dt
    k2 = f([xi + h * ki for xi, ki in zip(x, k1)], u, p)
    k3 = f([xi + h * ki for xi, ki in zip(x, k2)], u, p)
    k4 = f([xi + dt * ki for xi, ki in zip(x, k3)], u, p)
    s = dt / 6.0
    return tuple([xi + s * (a + 2.0 * (b + c) + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4)])
