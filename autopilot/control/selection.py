"""Which heading controller the parameters select (CTL_TYPE, by the names used in configuration),
and whether a parameter combination gives the firmware one it can design and an estimator that
converges (the checks made before a value is stored)."""

from __future__ import annotations

import numpy as np

from autopilot.control.base import HeadingController, design_model_from
from autopilot.control.design import DesignError
from autopilot.control.hosmc import Hosmc
from autopilot.control.hosmc_paper import HosmcPaper
from autopilot.control.smc_paper import SmcPaper
from autopilot.estimator import NoiseFigures
from autopilot.navfilter import filter_design
from autopilot.kalman import FilterDesignError
from autopilot.params import CONTROLLERS, EST_TYPES, Params, node_id_problem

SCHEDULE_RATIOS = (1.0, 0.3, 1.7)  # the firmware's speed schedule clamps the ratio to [0.3, 1.7]

REGISTRY: dict[str, type[HeadingController]] = {c.name: c for c in (SmcPaper, HosmcPaper, Hosmc)}
assert set(REGISTRY) == set(CONTROLLERS.values())


def build(params: Params, dt: float, speed_ratio: float = 1.0) -> HeadingController:
    """The controller that CTL_TYPE selects, for a loop period dt."""
    return REGISTRY[CONTROLLERS[params["CTL_TYPE"]]](params, dt, speed_ratio)


def design_problem(params: Params, dt: float) -> str | None:
    """Why the controller CTL_TYPE selects cannot be designed from these parameters (say, a
    design model whose rudder has no yaw authority), or the estimator would diverge with them
    (`estimator_problem`), or the rudder travel exceeds the servo's full scale
    (`rudder_problem`), or two bus nodes share a node ID; None if they work together.

    Every parameter is within its own range, but some combinations have no design; the firmware
    retunes at its next tick, so such a combination must be refused before it is stored. The
    design is tried at the design speed and at both ends of the speed schedule (DM_SCHEDULE
    rescales the model to 0.3–1.7 times DM_SPEED), so that no speed can make a retune fail.
    """
    why = rudder_problem(params) or node_id_problem(params)
    if why:
        return why
    try:
        for ratio in SCHEDULE_RATIOS:
            build(params, dt, ratio)
    except DesignError as e:
        return str(e)
    return estimator_problem(params, dt)


def rudder_problem(params: Params) -> str | None:
    """Why RUD_LIMIT_DEG does not fit the servo's full scale RUD_SCALE_DEG, or None.

    RUD_LIMIT_DEG takes effect at the next tick, RUD_SCALE_DEG at the next start: the travel must
    fit the full scale in effect now (`Params.active`), and also the one stored for the next
    start, so that the stored values start. To lower the full scale below the travel, lower
    RUD_LIMIT_DEG first; to raise both, raise RUD_SCALE_DEG, restart, then raise RUD_LIMIT_DEG.
    """
    limit = params["RUD_LIMIT_DEG"]
    active = params.active("RUD_SCALE_DEG")
    pending = params["RUD_SCALE_DEG"]
    if limit > active:
        later = f" (RUD_SCALE_DEG {pending:g} deg takes effect at the next start)" if pending != active else ""
        return f"RUD_LIMIT_DEG {limit:g} deg is beyond the servo's full scale, RUD_SCALE_DEG {active:g} deg{later}"
    if limit > pending:
        return (f"RUD_LIMIT_DEG {limit:g} deg is beyond RUD_SCALE_DEG {pending:g} deg, the servo's full scale "
                f"from the next start; lower RUD_LIMIT_DEG first")
    return None


def estimator_problem(params: Params, dt: float) -> str | None:
    """Why the estimator EST_TYPE selects would fail with these parameters, or None.

    kalman: the navigation filter must have a stable steady state for its noise figures at every
    speed of the schedule (`autopilot.navfilter.filter_design`); it has one for any stable or
    unstable design model whose states it measures, so this refuses only degenerate figures.

    blend: each tick the estimator predicts (v, r, ψ) with the design model (one Euler step) and
    moves the prediction EST_GAIN of the way to the measurement, so an error grows by
    (1 − g)(I + dt·A) per tick: with g < 1 an unstable design model, or a stable one too fast for
    the loop period, makes the estimate run away from the vehicle (to infinity, then NaN)
    whatever it measures.
    """
    ratios = SCHEDULE_RATIOS if params["DM_SCHEDULE"] else (1.0,)
    if EST_TYPES[int(params["EST_TYPE"])] == "kalman":
        noise = NoiseFigures.from_params(params)
        for ratio in ratios:
            try:
                filter_design(design_model_from(params, ratio), noise, dt)
            except FilterDesignError as e:
                return f"{e} (at {ratio:g}x DM_SPEED)"
        return None
    g = params["EST_GAIN"]
    if g >= 1.0:
        return None
    m = design_model_from(params)
    eig = np.linalg.eigvals(np.array([[m.a11, m.a12], [m.a21, m.a22]]))
    for ratio in ratios:
        growth = (1.0 - g) * max(abs(1.0 + dt * ratio * lam) for lam in eig)
        if growth >= 1.0:
            return (f"with EST_GAIN {g:g} the estimator diverges on this design model (an error grows "
                    f"{growth:.3f}x per tick at {ratio:g}x DM_SPEED); raise EST_GAIN or use a stable model")
    return None

