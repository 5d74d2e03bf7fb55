# yaml-language-server: $schema=../schema/config.schema.json
# The paper's heading case (Sect. 4, Figures 5–9): a 2° step from ψ(0) = 0 on the linear model
# (eq. 19), held for 60 s, with an ideal rudder (±30° travel, no rate limit, no lag).
name: paper_step
description: 2° heading step on the paper's linear model with an ideal rudder
seed: 1
plant:
  model: linear
  rudder: {limit_deg: 30, rate_limit_dps: null, lag_s: 0}
autopilot:
  rate_hz: 100
  controller: hosmc_paper
  hosmc_paper: {switching: sat}
initial: {heading_deg: 0, surge_mps: 1.8}   # the speed eq. (19) is linearised at (the linear model's always)
items:
  - heading: {heading_deg: 2, hold_s: 60}
sensors:                     # ideal navigation, as in the paper (the vehicle's default set is realistic)
  nav: {heading_noise_deg: 0, yaw_rate_noise_dps: 0, velocity_noise_mps: 0, position_noise_m: 0,
        yaw_rate_bias_dps: 0, yaw_rate_bias_walk: 0, heading_resolution_deg: 0, yaw_rate_resolution_dps: 0,
        velocity_resolution_mps: 0, position_resolution_m: 0, position_fix_rate_hz: null}
