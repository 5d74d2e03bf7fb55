# yaml-language-server: $schema=../schema/campaign.schema.json
# The NPS AUV II's nonlinear truth model with its realistic navigation sensors
# (vehicles/nps_auv2.yaml), flown by hosmc, under model and environment uncertainty: each of its 19
# hydrodynamic coefficients off by a factor in [0.8, 1.2] of its own, a constant current of 0 to
# 0.3 m/s flowing in any direction, and the sensors' noise from a seed of each case's own. Two base
# missions: a 30° heading step held for 90 s, and the lawnmower survey (missions/lawnmower.yaml,
# its own 0.2 m/s current replaced by the drawn one). 50 random samples, drawn once and flown on both
# missions: 100 runs (`--samples N` runs the first N of them on both).
name: nps_uncertainty
description: nps_auv2 coefficients ±20 %, current 0–0.3 m/s from any direction, noise seeds; 30° step and lawnmower
mission:
  - name: step_30
    vehicle: ../vehicles/nps_auv2.yaml
    seed: 1
    initial: {heading_deg: 0, surge_mps: 1.8}   # under way at the cruise speed
    items:
      - heading: {heading_deg: 30, hold_s: 90}
  - ../missions/lawnmower.yaml
vary:
  plant.nps_auv2.scale.X_udot: {uniform: [0.8, 1.2]}
  plant.nps_auv2.scale.X_rr: {uniform: [0.8, 1.2]}
  plant.nps_auv2.scale.X_vr: {uniform: [0.8, 1.2]}
  plant.nps_auv2.scale.X_vv: {uniform: [0.8, 1.2]}
  plant.nps_auv2.scale.X_rdr: {uniform: [0.8, 1.2]}
  plant.nps_auv2.scale.X_vdr: {uniform: [0.8, 1.2]}
  plant.nps_auv2.scale.X_drdr: {uniform: [0.8, 1.2]}
  plant.nps_auv2.scale.Cd0: {uniform: [0.8, 1.2]}
  plant.nps_auv2.scale.Y_vdot: {uniform: [0.8, 1.2]}
  plant.nps_auv2.scale.Y_rdot: {uniform: [0.8, 1.2]}
  plant.nps_auv2.scale.Y_v: {uniform: [0.8, 1.2]}
  plant.nps_auv2.scale.Y_r: {uniform: [0.8, 1.2]}
  plant.nps_auv2.scale.Y_dr: {uniform: [0.8, 1.2]}
  plant.nps_auv2.scale.N_vdot: {uniform: [0.8, 1.2]}
  plant.nps_auv2.scale.N_rdot: {uniform: [0.8, 1.2]}
  plant.nps_auv2.scale.N_v: {uniform: [0.8, 1.2]}
  plant.nps_auv2.scale.N_r: {uniform: [0.8, 1.2]}
  plant.nps_auv2.scale.N_dr: {uniform: [0.8, 1.2]}
  plant.nps_auv2.scale.Cdy: {uniform: [0.8, 1.2]}
  environment.current.speed_mps: {uniform: [0.0, 0.3]}
  environment.current.direction_deg: {uniform: [0.0, 360.0]}
  seed: {uniform: [0, 4294967295]}
samples: 50
seed: 7
require:
  - settling_time_5pct_s <= 25
  - p95(settling_time_2pct_s) <= 30
  - max(overshoot_pct) <= 10
  - heading_error_rms_deg <= 0.3
  - reached >= 1
  - cross_track_error_rms_on_line_m <= 2
  - p95(cross_track_error_rms_on_line_m) <= 1
