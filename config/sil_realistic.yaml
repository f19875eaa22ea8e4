# The sim-in-the-loop on a realistic M100 (what `make demo` flies), overlaid on
# config/{sim,controller}.yaml:
#   python -m quadrnn_ros sil --params-file config/sil_realistic.yaml
# sim: the realistic plant, quadrnn_ros/plant/presets.py REALISTIC_M100 (every value says
#   where it comes from): DJI's lagging attitude loop, motor lag, rotor and quadratic drag,
#   30 ms telemetry latency, wandering position noise, a 10 % weak thrust map.
# controller: the real-drone design of controller_m100.yaml (docs/method.md).
# test/test_config_files.py checks both sections against their sources.
sim:
  ros__parameters:
    attitude_emulation: second_order
    attitude:
      natural_frequency: [7.07, 7.07, 4.0]
      damping: [1.0, 1.0, 1.0]
      gain: [1.1, 1.1, 1.0]
      delay: 0.02
      noise: 0.003
    motor: {time_constant: 0.03}
    drag:
      rotor_coefficient: 0.0002
      quadratic: [0.05, 0.05, 0.07]
    telemetry: {latency: 0.03}
    local_position: {noise: 0.025, noise_correlation_time: 1.5}
    velocity: {noise: 0.02}
    thrust_map: {slope: 0.81279}
controller:
  ros__parameters:
    k1: [1.0, 1.0, 2.0]
    k2: [2.0, 2.0, 3.0]
    chi: [0.0, 0.0, 0.5]
    gamma: [1.0, 1.0, 10.0]
    rnn: {eta_v: 0.3, eta_delta: 0.3, delta_bound: 3.0}
    measurement_delay: 0.03
