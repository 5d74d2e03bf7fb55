# yaml-language-server: $schema=../schema/config.schema.json
# A transit in a cross current: three legs totalling about 1 km, with waypoints in latitude and
# longitude, through a 0.25 m/s current flowing north-west, across the track. Crab-angle
# compensation holds the track; plain line-of-sight guidance (GUID_CRAB off) would leave a steady
# offset of several metres. Expected (tests/harness/test_missions.py): every waypoint reached, cross-track
# error RMS within 1.5 m on each leg once on the line.
name: transit_current
seed: 1
vehicle: ../vehicles/nps_auv2.yaml
home: {lat_deg: 36.8030, lon_deg: -121.8800}
environment:
  current: {speed_mps: 0.25, direction_deg: 315}
initial: {heading_deg: 45, surge_mps: 1.8}   # under way at the cruise speed
items:
  - speed: {speed_mps: 1.8}
  - waypoint: {lat_deg: 36.8050, lon_deg: -121.8775, radius_m: 8}
  - waypoint: {lat_deg: 36.8070, lon_deg: -121.8740, radius_m: 8}
  - waypoint: {lat_deg: 36.8100, lon_deg: -121.8735, radius_m: 8}
