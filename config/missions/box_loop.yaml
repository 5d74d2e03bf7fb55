# yaml-language-server: $schema=../schema/config.schema.json
# A 200 m box around home, with every kind of item: waypoints, a speed change, a timed hold and
# a heading leg, in a light current across the first side. It ends where it began, so it can run
# again and again: `auvemu soak` loops it for hours (the client sets the current item back to 0
# each time it completes). One pass takes about ten minutes.
# Expected (tests/harness/test_missions.py): every waypoint reached, cross-track error RMS within 1 m on
# each side once on the line; the mission completes.
name: box_loop
seed: 1
vehicle: ../vehicles/nps_auv2.yaml
environment:
  current: {speed_mps: 0.1, direction_deg: 90}
initial: {heading_deg: 0, north_m: 0, east_m: 0, surge_mps: 1.8}   # under way at the cruise speed
items:
  - waypoint: {north_m: 200, east_m: 0}
  - waypoint: {north_m: 200, east_m: 200}
  - speed: {speed_mps: 1.4}
  - waypoint: {north_m: 0, east_m: 200}
  - hold: {hold_s: 20}
  - speed: {speed_mps: 1.8}
  - waypoint: {north_m: 0, east_m: 0}
  - heading: {heading_deg: 0, hold_s: 60}
