# yaml-language-server: $schema=../schema/campaign.schema.json
# Heading control on the uncertain, saturating NPS AUV II (vehicles/nps_auv2.yaml, its realistic
# navigation sensors): each of its 19 hydrodynamic coefficients off by a factor in [0.75, 1.25] of
# its own and its yaw inertia Iz by one in [0.85, 1.15], a constant current of 0 to 0.3 m/s from
# any direction, and the sensors' noise from a seed of each case's own. Five missions: steps of
# 20°, 45°, 90° and 170° held for 90 s, and a 30° step 40 s after a 90° turn. 100 samples, drawn
# once and flown on every mission, each flown again with ideal sensors (the `ideal` twin, same
# draws and seed): 1 000 runs. The targets (docs/controllers.md, "Robustness on the NPS AUV II"):
# overshoot within 2 % and no slow tail in every run, 2 % settling within 1.2 x the nominal
# vehicle's at p95, a filter that stays within its own sensors (heading error RMS within 0.15°,
# yaw rate within 3 sigma of the gyro's noise 99 % of the time), and a rudder at p95 within 1.5 x
# the total variation of the same case on ideal sensors.
name: robust_turns
description: nps_auv2 coefficients ±25 %, Iz ±15 %, current 0–0.3 m/s any direction, noise seeds; 20°, 45°, 90°, 170° steps and a 30° step after a 90° turn; ideal-sensor twins
mission:
  - name: step_20
    vehicle: ../vehicles/nps_auv2.yaml
    seed: 1
    initial: {heading_deg: 0, surge_mps: 1.8}   # under way at the cruise speed the design model holds at
    items:
      - heading: {heading_deg: 20, hold_s: 90}
  - name: step_45
    vehicle: ../vehicles/nps_auv2.yaml
    seed: 1
    initial: {heading_deg: 0, surge_mps: 1.8}   # under way at the cruise speed the design model holds at
    items:
      - heading: {heading_deg: 45, hold_s: 90}
  - name: step_90
    vehicle: ../vehicles/nps_auv2.yaml
    seed: 1
    initial: {heading_deg: 0, surge_mps: 1.8}   # under way at the cruise speed the design model holds at
    items:
      - heading: {heading_deg: 90, hold_s: 90}
  - name: step_170
    vehicle: ../vehicles/nps_auv2.yaml
    seed: 1
    initial: {heading_deg: 0, surge_mps: 1.8}   # under way at the cruise speed the design model holds at
    items:
      - heading: {heading_deg: 170, hold_s: 90}
  - name: turn_then_30
    vehicle: ../vehicles/nps_auv2.yaml
    seed: 1
    initial: {heading_deg: 0, surge_mps: 1.8}
    items:
      - heading: {heading_deg: 90, hold_s: 40}
      - heading: {heading_deg: 120, hold_s: 90}
vary:
  plant.nps_auv2.scale.X_udot: {uniform: [0.75, 1.25]}
  plant.nps_auv2.scale.X_rr: {uniform: [0.75, 1.25]}
  plant.nps_auv2.scale.X_vr: {uniform: [0.75, 1.25]}
  plant.nps_auv2.scale.X_vv: {uniform: [0.75, 1.25]}
  plant.nps_auv2.scale.X_rdr: {uniform: [0.75, 1.25]}
  plant.nps_auv2.scale.X_vdr: {uniform: [0.75, 1.25]}
  plant.nps_auv2.scale.X_drdr: {uniform: [0.75, 1.25]}
  plant.nps_auv2.scale.Cd0: {uniform: [0.75, 1.25]}
  plant.nps_auv2.scale.Y_vdot: {uniform: [0.75, 1.25]}
  plant.nps_auv2.scale.Y_rdot: {uniform: [0.75, 1.25]}
  plant.nps_auv2.scale.Y_v: {uniform: [0.75, 1.25]}
  plant.nps_auv2.scale.Y_r: {uniform: [0.75, 1.25]}
  plant.nps_auv2.scale.Y_dr: {uniform: [0.75, 1.25]}
  plant.nps_auv2.scale.N_vdot: {uniform: [0.75, 1.25]}
  plant.nps_auv2.scale.N_rdot: {uniform: [0.75, 1.25]}
  plant.nps_auv2.scale.N_v: {uniform: [0.75, 1.25]}
  plant.nps_auv2.scale.N_r: {uniform: [0.75, 1.25]}
  plant.nps_auv2.scale.N_dr: {uniform: [0.75, 1.25]}
  plant.nps_auv2.scale.Cdy: {uniform: [0.75, 1.25]}
  plant.nps_auv2.Iz_kgm2: {scale: [0.85, 1.15]}
  environment.current.speed_mps: {uniform: [0.0, 0.3]}
  environment.current.direction_deg: {uniform: [0.0, 360.0]}
  seed: {uniform: [0, 4294967295]}
samples: 100
seed: 21
variants:
  ideal:                                   # every case again, with the navigation sensor ideal
    sensors.nav.heading_noise_deg: 0
    sensors.nav.yaw_rate_noise_dps: 0
    sensors.nav.yaw_rate_bias_dps: 0
    sensors.nav.yaw_rate_bias_walk: 0
    sensors.nav.velocity_noise_mps: 0
    sensors.nav.position_noise_m: 0
    sensors.nav.heading_resolution_deg: 0
    sensors.nav.yaw_rate_resolution_dps: 0
    sensors.nav.velocity_resolution_mps: 0
    sensors.nav.position_resolution_m: 0
require:
  - max(overshoot_pct) <= 2
  - max(settling_time_0p5pct_s - settling_time_2pct_s) <= 3
  - "step_20: p95(settling_time_2pct_s) <= 14.0"
  - "step_45: p95(settling_time_2pct_s) <= 16.75"
  - "step_90: p95(settling_time_2pct_s) <= 28.4"
  - "step_170: p95(settling_time_2pct_s) <= 49.8"
  - "turn_then_30: p95(leg2.settling_time_2pct_s) <= 14.3"
  - max(estimate_heading_error_rms_deg) <= 0.15
  - min(estimate_yaw_rate_within_3sigma) >= 0.99
  - p95(rudder_total_variation_deg / ideal.rudder_total_variation_deg) <= 1.5
