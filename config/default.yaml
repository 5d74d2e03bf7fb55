# yaml-language-server: $schema=schema/config.schema.json
# The embedded default configuration, written out. Running with this file is the same as running
# with none (a test checks it). Every key can be overridden by a mission file; see docs/missions.md,
# docs/schema.md and `auvemu params list` for the autopilot parameters.

vehicle: vehicles/nps_auv2.yaml   # plant and actuator settings, relative to this file

home:                   # the north/east origin of the navigation solution
  lat_deg: 36.8030      # Monterey Bay, off Moss Landing
  lon_deg: -121.8800

environment:
  current: {speed_mps: 0.0, direction_deg: 0.0}   # flowing towards, clockwise from north
  yaw_moment_Nm: 0.0

sensors:
  # nav: the vehicle file's navigation sensor (realistic; see vehicles/nps_auv2.yaml)
  esc_status_rate_hz: null   # null: the fastest rate of at least 10 Hz that divides the loop rate

initial: {heading_deg: 0.0, north_m: 0.0, east_m: 0.0, sway_mps: 0.0, yaw_rate_dps: 0.0, rudder_deg: 0.0,
          surge_mps: 0.0}   # at rest, as SITL starts (the linear model: always plant.surge_speed_mps)

autopilot:
  rate_hz: 50
  controller: hosmc
  design_model: {a11: -0.209, a12: -0.605, a21: -0.054, a22: -0.569, b1: 0.145, b2: -0.152}
  surface: {h_v: 0.15, h_r: 1.65, h_psi: 1.0}
  smc_paper: {k_v: 0.526, k_r: 0.162, k_psi: 4.3465, k_switch: 1.5, phi: 0.05, switching: sign}
  hosmc_paper: {beta: 0.25, k_switch: 0.75, phi: 0.05, switching: sign}
  hosmc:
    reference_step_s: 13.7
    reference_rate_dps: 4.3
    reference_accel_dps2: 1.5
    sliding_pole: 1.0
    beta: 1.0
    k_switch: 0.3
    phi: 0.02
    noise_rate_dps: 0.1
    disturbance_tau_s: 0.35
  estimator:            # the navigation filter; its measurement figures follow the vehicle's sensors
    type: kalman        # kalman | blend (0.1's fixed blend, with estimator_gain)
    gyro_bias_walk: 0.001
    yaw_accel_noise: 0.001
    accel_noise: 0.001
    disturbance_walk: 0.002
    model_error: 0.3    # the design model's relative error in a manoeuvre, which d must be free to follow
    sway_offset_walk: 0.001
  estimator_gain: 1.0   # blend only
  # rudder_limit_deg, rudder_scale_deg, cruise_speed_mps and esc_full_scale_radps follow the vehicle unless set here
  propeller_advance_m: 0.012
  can: {node_id: 10, servo_node_id: 20, esc_node_id: 30, nav_node_id: 40}
  failsafe: {missed_periods: 3, node_timeout_s: 3.0, node_loss_action: neutral}
