# Parameters of the 'bridge' node (quadrnn_ros/nodes/bridge_node.py): dji_sdk 3.8.1 on the M100's
# Manifold (ROS 1) reached through rosbridge_server; see docs/deployment.md and
# `ros2 param describe /bridge <name>`.
#   ros2 run quadrnn_ros bridge --ros-args --params-file config/bridge.yaml
bridge:
  ros__parameters:
    host: 127.0.0.1               # rosbridge_server host: the Manifold's address on your network
    port: 9090                    # rosbridge_server's default websocket port
    setpoint_timeout: 0.15        # s without a valid setpoint (authority held) -> DJI brake
    brake_rate: 50.0              # Hz of the watchdog and its brake setpoints
    service_timeout: 5.0          # s to wait for a dji_sdk service answer
    time_sync_period: 1.0         # s between /rosapi/get_time clock samples
    time_sync_window: 8           # samples kept; the shortest round trip is used
    stamp_source: manifold        # manifold (ROS 1 stamp + clock offset) | arrival
    link_timeout: 0.5             # s without telemetry: link down, dropped and reconnected
    reconnect_initial_delay: 0.1  # s, doubles per attempt
    reconnect_max_delay: 0.5      # s
    max_message_bytes: 1000000    # larger rosbridge messages are dropped
    diagnostics_period: 1.0       # s
    log_period: 5.0               # s between two logs of one kind of dropped message
    # rosbridge throttle_rate [ms, 0 = every message] and queue_length per telemetry topic
    throttle_rate:
      attitude: 0
      imu: 0
      velocity: 0
      local_position: 0
      height_above_takeoff: 0
      flight_status: 0
      gps_health: 0
      rc: 0
    queue_length:
      attitude: 0
      imu: 0
      velocity: 0
      local_position: 0
      height_above_takeoff: 0
      flight_status: 0
      gps_health: 0
      rc: 0
