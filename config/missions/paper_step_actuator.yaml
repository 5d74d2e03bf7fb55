# yaml-language-server: $schema=../schema/config.schema.json
# The paper's 2° step with a realistic rudder servo: 0.1 s lag and a 10°/s slew limit.
# An early sketch, with derivatives taken from the plant, put the paper's HOSMC (sat) at about
# 27 s with 11 % overshoot here (the paper says "25 s"); this firmware settles in 15.2 s, as with
# an ideal rudder (docs/controllers.md, "Not reproduced").
name: paper_step_actuator
seed: 1
plant:
  model: linear
  rudder: {limit_deg: 30, rate_limit_dps: 10, lag_s: 0.1}
autopilot:
  rate_hz: 100
  controller: hosmc_paper
  hosmc_paper: {switching: sat}
initial: {surge_mps: 1.8}   # the speed eq. (19) is linearised at (the linear model's always)
items:
  - heading: {heading_deg: 2, hold_s: 60}
sensors:                     # ideal navigation, as in the paper (the vehicle's default set is realistic)
  nav: {heading_noise_deg: 0, yaw_rate_noise_dps: 0, velocity_noise_mps: 0, position_noise_m: 0,
        yaw_rate_bias_dps: 0, yaw_rate_bias_walk: 0, heading_resolution_deg: 0, yaw_rate_resolution_dps: 0,
        velocity_resolution_mps: 0, position_resolution_m: 0, position_fix_rate_hz: null}
