# Parameters of the 'controller' node for the real DJI Matrice 100 (on its Manifold):
#   ros2 run quadrnn_ros controller --ros-args --params-file \
#       install/quadrnn_ros/share/quadrnn_ros/config/controller_m100.yaml
# Same values as config/controller.yaml (the sim-in-the-loop file) except that the nominal model
# is the M100 parameter set itself (model_error 0.0) and nothing flies until the
# /controller/enable service is called (auto_enable false), after dji_sdk has granted control
# authority and the drone is in the air (require_in_air).
controller:
  ros__parameters:
    control_rate: 50.0            # Hz (DJI's recommended maximum)
    controller: rnn               # rnn | classical | pid
    # The real-drone design (docs/method.md, 'Design for a lagging attitude loop'): horizontal
    # gains low enough for DJI's attitude loop (a position-loop crossover near 2.5 rad/s), the
    # vertical axis stiffer (it rides on thrust, not on attitude); validated by
    # `python -m quadrnn_ros robustness` (docs/robustness.md). Our choice, not the paper's.
    k1: [1.0, 1.0, 2.0]           # 1/s, per ENU axis x, y, z
    k2: [2.0, 2.0, 3.0]           # 1/s
    chi: [0.0, 0.0, 0.5]          # 1/s (rnn only; 0 horizontally: stiffness behind the lag)
    ki: [1.0, 1.0, 0.0]           # 1/s^2, integral of the position error (0: none, the paper's)
    integral_limit: 2.0           # m/s, anti-windup clamp on ki * integral
    gamma: [1.0, 1.0, 10.0]       # adaptation scaling per axis (z learns hover thrust faster)
    lead_time: [0.4, 0.4, 0.0]    # s; phase lead on the feedback for the attitude lag (0: none)
    lead_ratio: 0.4               # lead's pole/zero ratio: +25 deg at 4 rad/s, gain 2.5 above
    rnn:
      neurons: 5
      eta_v: 6.0                  # on the residual's prediction error (no loop in it)
      eta_b: 0.05
      eta_c: 0.05
      eta_w: 0.05
      eta_delta: 0.3
      b_init: 2.0                 # m/s
      b_min: 0.2                  # m/s
      sigma: 0.0                  # 1/s, 0 = paper-faithful update laws
      weight_bound: 50.0          # projection bound on every weight
      delta_bound: 3.0            # m/s^2, physical bound on the robust term Delta (~0.3 g)
      init_range: 1.0             # initial weights uniform in [-1, 1] (the paper's)
      seed: 0
      zero_output_init: true      # v starts at zero: no tilt kick from the untrained network
    thrust_map:                   # percent = offset + slope * newtons (M100, ETH identification)
      offset_percent: 8.945
      slope: 0.7389               # %/N
      min_percent: 10.0
      max_percent: 100.0
    thrust_max_fraction: 0.9
    tilt_max_deg: 30.0
    yaw_rate_max_deg: 100.0       # deg/s, YAW_RATE flag only
    yaw_gain: 1.0                 # 1/s, YAW_RATE flag only
    state_timeout: 0.0            # s; 0 = 3 control periods
    reference_timeout: 0.5        # s
    max_reference_jump: 0.5       # m
    ramp_speed: 0.5               # m/s
    max_position: 10000.0         # m
    max_speed: 50.0               # m/s
    measurement_delay: 0.03       # s the stamps do not show (dji_sdk stamps on reception; guess)
    acceleration_filter_gain: 0.3 # low-pass gain of the acceleration used for the prediction
    frozen_timeout: 0.25          # s a value may repeat exactly while moving (stuck sensor)
    status_timeout: 0.0           # s; 0 = the larger of 0.5 s and state_timeout
    max_state_tilt_deg: 60.0      # deg; a larger measured tilt is invalid state (brake)
    min_toggle_interval: 0.5      # s between accepted ~/enable changes
    min_reset_interval: 1.0       # s between accepted ~/reset_observer calls
    allow_unvalidated_gains: false  # true: fly gains outside the validated region (warning)
    setpoint_flag: 34             # 0x22 = VERTICAL_THRUST | HORIZONTAL_ANGLE | YAW_ANGLE | BODY
    require_in_air: true
    warm_start: true              # rnn: Delta starts at the wind the hover tilt leans into
    thrust_estimate_time_constant: 0.2  # s; thrust effectiveness from /dji_sdk/imu (0: off)
    adaptation_lag_reference: 0.36  # s; rnn: slower attitude loops adapt slower (0: off)
    reference_lead_rate: 0.1        # 1/s; lead on the reference jerk (0: off; docs/method.md)
    observer_training: residual     # rnn: learn the IMU's residual ('error': the paper's e2)
    gain_schedule_max: 1.0          # rnn: stiffer k1, k2 on a faster attitude loop (1: off)
    auto_enable: false            # enable with the /controller/enable service
    use_odometry: false
    odometry_topic: /quadrnn/odometry
    vehicle: m100
    model_error: 0.0
    # Geofence around the local reference (our first-flight choice, docs/safety.md) and guards.
    geofence:
      enabled: true
      ceiling: 10.0               # m, highest reference ENU z
      floor: 1.0                  # m, lowest reference z while we fly (DJI's take-off: ~1.2 m)
      radius: 15.0                # m, horizontal, around the local reference
      hold_margin: 1.0            # m outside: hold at the nearest point inside
      runaway_margin: 3.0         # m outside: runaway, DJI's brake (latched until re-armed)
    guards:
      frame_jump: 0.5             # m of position step the velocity does not explain
      max_position_error: 3.0     # m, runaway after runaway_time
      max_climb_error: 1.5        # m/s vertical velocity error, runaway after runaway_time
      runaway_time: 0.3           # s
