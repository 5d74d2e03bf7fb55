# yaml-language-server: $schema=../schema/config.schema.json
# A 20° heading step held for 120 s on the NPS AUV II's nonlinear truth model with its default
# rudder servo (±20°, 20°/s, 0.1 s lag) and its realistic navigation sensors (MEMS AHRS, DVL and
# USBL; their figures and sources are in vehicles/nps_auv2.yaml): the case where the paper's point,
# a rudder without chattering, meets sensor noise. Expected (tests/harness/test_missions.py): with
# the navigation filter, settling (2 %) within 13 s and overshoot within 2 %, rudder total
# variation within 1.5x that of the same mission with ideal sensors, HF share within 1 %, heading
# error RMS in the hold and the filter's heading error RMS each within 0.1°.
name: realistic_step
seed: 1
vehicle: ../vehicles/nps_auv2.yaml
initial: {heading_deg: 0, surge_mps: 1.8}   # under way at the speed the design model holds at
items:
  - heading: {heading_deg: 20, hold_s: 120}
