# yaml-language-server: $schema=../schema/config.schema.json
# A lawnmower survey: four 250 m lines, north and south, 60 m apart (wider than the NPS AUV II's
# turning circle at the 4°/s of GUID_TURN_RATE), on the nonlinear truth model, in a 0.2 m/s
# current flowing east, across the lines. Line-of-sight guidance with crab-angle compensation
# keeps the track on each line. Each line's end is flown over (the default: the survey covers it
# to its end); the turn onto the next line starts at its wheel-over point (turn: wheel_over on the
# crossings' ends), so the vehicle rolls out onto it: a 60 m crossing is too short to settle on
# after a fly-over turn of 26 m radius, and its end would be passed 8-9 m off. Expected
# (tests/harness/test_missions.py): every waypoint reached, cross-track error RMS within 1 m once on
# each line.
name: lawnmower
seed: 1
vehicle: ../vehicles/nps_auv2.yaml
environment:
  current: {speed_mps: 0.2, direction_deg: 90}
initial: {heading_deg: 0, north_m: 0, east_m: 0, surge_mps: 1.8}   # under way at the cruise speed
items:
  - waypoint: {north_m: 250, east_m: 0}
  - waypoint: {north_m: 250, east_m: 60, turn: wheel_over}
  - waypoint: {north_m: 0, east_m: 60}
  - waypoint: {north_m: 0, east_m: 120, turn: wheel_over}
  - waypoint: {north_m: 250, east_m: 120}
  - waypoint: {north_m: 250, east_m: 180, turn: wheel_over}
  - waypoint: {north_m: 0, east_m: 180}
