# yaml-language-server: $schema=../schema/config.schema.json
# A heading-step sequence on the nonlinear NPS AUV II with its real rudder (±20°, 20°/s, 0.1 s
# lag): small and large steps both ways, a speed change, a hold, and a step that ends when
# settled rather than on a timer. Midway a yaw moment switches on.
# Expected (tests/harness/test_missions.py): every timed leg settles (2 %) and ends within 0.05° of its
# heading; the 90° turns are limited to the controller's 5°/s reference rate.
name: heading_steps
seed: 1
vehicle: ../vehicles/nps_auv2.yaml
initial: {heading_deg: 0, surge_mps: 1.8}   # under way at the speed the design model holds at
items:
  - heading: {heading_deg: 10, hold_s: 40}
  - heading: {heading_deg: -20, hold_s: 50}
  - heading: {heading_deg: 70, hold_s: 60}
  - speed: {speed_mps: 1.4}
  - heading: {heading_deg: 160, hold_s: 70}
  - hold: {hold_s: 15}
  - heading: {heading_deg: 90}          # until settled (MIS_SETTLE_DEG for MIS_SETTLE_S)
  - heading: {heading_deg: 45, hold_s: 50}
events:
  - {at_s: 120, yaw_moment_Nm: 80}
