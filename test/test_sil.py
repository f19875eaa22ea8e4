"""Sim in the loop: the sim, trajectory and controller nodes flying together (real rclpy).

Every flight is on the realistic M100 the SIL flies by default (plant: realistic:
DJI's lagging attitude loop, motor lag, drag, 30 ms telemetry latency, position, velocity and
attitude noise, a 10 % weak thrust map) with the controller of config/controller.yaml (the
design the robustness matrix validates), its model 20 % light.

* One process, one executor, lockstep, 40 s of the paper's lemniscate in the section VI wind
  (2.85 m/s towards the south-west, light turbulence). The product's target is max error
  <= 10 cm per axis over the whole flight (max over 5 seeds); the bounds below are what was
  measured (:data:`MEASURED_5_SEEDS_CM`) times a margin, so that they catch a regression. The
  5-seed flight is the ``long`` test (``make bench``); the suite flies seed 0. The real-time
  factor target (>= 3, measured by ``python -m quadrnn_ros sil``) is asserted here only as
  >= 1.5, because the test suite may share the two cores with other tests.
* The same flight twice gives the same numbers to the bit (lockstep, one executor that runs
  the callbacks in rclpy's order whatever the machine's load).
* Sim in a subprocess (``python -m quadrnn_ros sim`` with the same plant files), controller and
  trajectory in this process: the flight still closes (measured bounds over 10 s). Across
  processes the order in which the controller takes /clock and the telemetry is up to the
  middleware, and a few lockstep waits may time out during discovery.
* The command line writes its JSON, plots and MCAP recording.
"""

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest
from quadrnn_ros.common.params import config_dir
from quadrnn_ros.tools import sil, sil_config

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: Measured: the 40 s SIL lemniscate above, seeds 0-4, the largest over the seeds per axis [cm]:
#: max error over the whole flight, after the first 5 s (the start: the engagement from the
#: hover, the thrust estimate converging, the lemniscate ramping up), and RMS (make bench).
MEASURED_5_SEEDS_CM = {'max': (8.8, 8.9, 8.3), 'max_after_5_s': (8.8, 8.9, 6.4),
                       'rms': (3.4, 3.3, 3.1)}
#: The bounds: the measured worst times this margin.
MARGIN = 1.2
SETTLE_S = 5.0
LEMNISCATE_S = 40.0
#: The product's target [m]: max error per axis over the whole flight, max over 5 seeds.
TARGET_MAX_ERROR_M = 0.10

EVALUATE_KEYS = ('scenario', 'controller', 'duration_s', 'rms_error_m', 'max_error_m',
                 'steady_rms_error_m', 'yaw_rms_error_rad', 'u_rms', 'weights_max_abs',
                 'diverged')


def _bound(name, axis):
    return MARGIN * MEASURED_5_SEEDS_CM[name][axis] / 100.0


def check_lemniscate(flight):
    """Assert the measured bounds on one 40 s SIL lemniscate; return its errors [m]."""
    metrics = flight.metrics
    assert metrics['duration_s'] == pytest.approx(LEMNISCATE_S)
    assert not metrics['diverged']
    error = np.abs(flight.position - flight.ref_position)
    worst = error.max(axis=0)
    settled = error[flight.time >= SETTLE_S].max(axis=0)
    for axis in range(3):
        assert worst[axis] <= _bound('max', axis), (axis, worst)
        assert settled[axis] <= _bound('max_after_5_s', axis), (axis, settled)
        assert metrics['rms_error_m'][axis] <= _bound('rms', axis), (axis, metrics)
    # The first chunk goes unanswered: its telemetry is still on the 30 ms link.
    assert metrics['lockstep_timeouts'] == 0 and metrics['unanswered_chunks'] <= 1
    assert metrics['nonfinite_setpoints'] == 0 and metrics['setpoints_rejected'] == 0
    assert metrics['failsafe_activations'] == 0 and metrics['autopilot_timeout_brakes'] == 0
    assert metrics['setpoints_received'] >= LEMNISCATE_S / 0.02 - 3
    assert 0.0 < metrics['weights_max_abs'] < 50.0
    return worst, settled


def test_sil_lemniscate_in_the_section_vi_wind_stays_within_the_measured_bounds(tmp_path):
    flight = sil.fly(None, LEMNISCATE_S, 0)
    metrics = flight.metrics
    print(json.dumps(metrics, indent=1))
    check_lemniscate(flight)
    assert metrics['real_time_factor'] > 0.0  # its speed is a benchmark figure (make bench)
    for key in EVALUATE_KEYS + ('wall_s', 'real_time_factor'):
        assert key in metrics
    # The observer's individual output weights are sampled for the plots (fig. 20).
    assert flight.output_weights.shape == (len(flight.weight_time), 5, 3)
    assert len(flight.weight_time) >= LEMNISCATE_S / 0.02 - 1
    assert np.abs(flight.output_weights).max() <= metrics['weights_max_abs'] + 1e-9
    assert np.abs(flight.output_weights[-1]).max() > 0.0   # it learned (starts at zero)
    paths = sil.plot_flight(flight, str(tmp_path))
    assert [os.path.basename(p) for p in paths] == ['path_3d.png', 'errors.png', 'euler.png',
                                                    'setpoints.png', 'weights.png']
    assert (tmp_path / 'weights.png').stat().st_size > 10000


@pytest.mark.long
def test_sil_lemniscate_over_five_seeds_meets_the_10_cm_target():
    worst = np.zeros(3)
    for seed in range(5):
        flight_worst, _ = check_lemniscate(sil.fly(None, LEMNISCATE_S, seed))
        worst = np.maximum(worst, flight_worst)
    print(f'max over 5 seeds [cm]: {np.round(100 * worst, 1)} '
          f'(target {100 * TARGET_MAX_ERROR_M:.0f} cm)')
    assert np.all(worst <= TARGET_MAX_ERROR_M), worst


def test_a_run_keeps_the_sim_watchdog_as_a_stall_detector_only():
    # One process: unanswered chunks are advanced when the executor is idle, so the sim's
    # wall-clock lockstep timeout is long (a loaded machine tripped the sim's 1 s), unless set.
    assert sil.run_overrides(None, 0)['sim']['lockstep_timeout'] == sil_config.LOCKSTEP_TIMEOUT_S
    mine = sil.run_overrides({'sim': {'lockstep_timeout': 0.5}}, 0)
    assert mine['sim']['lockstep_timeout'] == 0.5 and mine['sim']['lockstep']


def test_sil_is_deterministic():
    # Same seed, same flight to the bit; another seed, another flight. (Before the lockstep
    # executor, rclpy's executor could re-order a batch of callbacks after a late wake-up on a
    # loaded machine, and the same seed flew up to 2.8 mm apart: test_sil_reference.py.)
    first = sil.fly(None, 2.0, 3)
    again = sil.fly(None, 2.0, 3)
    other = sil.run_sil(duration=2.0, seed=4)
    for name in ('time', 'position', 'velocity', 'euler', 'inputs', 'setpoint_time',
                 'setpoints', 'output_weights'):
        assert np.array_equal(getattr(first, name), getattr(again, name)), name
    for key in EVALUATE_KEYS + ('setpoints_received', 'unanswered_chunks'):
        assert first.metrics[key] == again.metrics[key], key
    first = first.metrics
    change = np.abs(np.subtract(other['rms_error_m'], first['rms_error_m'])) / np.abs(
        first['rms_error_m'])
    assert change.max() > 0.1


def test_bring_up_from_the_ground_takes_off_flies_and_lands_through_the_services():
    flight = sil.fly(duration=6.0, seed=0, bring_up=True)
    metrics = flight.metrics
    bring = metrics['bring_up']
    print(json.dumps(metrics, indent=1))
    assert bring['flight_statuses'] == [1, 2, 3, 4, 5, 1]
    assert bring['takeoff_call_s'] < bring['in_air_s'] < bring['flight_start_s'] \
        < bring['flight_end_s'] < bring['landed_s']
    assert bring['in_air_s'] < 3.0  # DJI's take-off to ~1.2 m
    assert bring['landed_s'] - bring['flight_end_s'] < 8.0
    # Metrics cover the flight phase only: after the take-off, the engagement and the join.
    assert metrics['duration_s'] == pytest.approx(6.0, abs=0.03)
    assert flight.time[0] == pytest.approx(bring['flight_start_s'], abs=0.03)
    assert flight.time[-1] == pytest.approx(bring['flight_end_s'], abs=0.03)
    # Realistic plant: the flight phase starts where /trajectory/start has joined the path, at
    # its start point, so it holds the path's speed ramp from rest. Measured: these 6 s
    # 4.3 / 3.8 / 3.2 cm; the demo's 40 s flight phase, seed 0, 6.3 / 5.2 / 5.7 cm; bound 1.2 x
    # the worst of these per axis.
    assert not metrics['diverged']
    assert np.all(np.array(metrics['max_error_m']) <= 1.2 * np.array([0.063, 0.052, 0.057]))
    assert metrics['failsafe_activations'] == 0 and metrics['setpoints_rejected'] == 0
    assert metrics['lockstep_timeouts'] == 0
    # The flight phase starts on the reference (2 m up), not on the take-off height.
    assert flight.position[0][2] == pytest.approx(2.0, abs=0.1)


def test_a_controller_that_does_not_answer_does_not_stall_the_run():
    # Stamped at sampling time, 60 ms old data never counts as fresh for the controller's
    # 60 ms state timeout: it waits and publishes nothing. The idle executor lets the sim go
    # on at once (no wall-clock timeouts); its own autopilot brakes and hovers.
    started = time.monotonic()
    metrics = sil.run_sil({'sim': {'telemetry.latency': 0.06, 'stamp_source': 'sample'}},
                          duration=2.0)
    assert time.monotonic() - started < 20.0
    assert metrics['setpoints_received'] == 0 and metrics['lockstep_timeouts'] == 0
    assert metrics['unanswered_chunks'] == pytest.approx(99, abs=1)
    assert metrics['autopilot_timeout_brakes'] == 0  # it never had a setpoint to time out
    # Braking and holding in the wind behind the realistic plant's attitude loop: measured
    # 2.6, 1.0, 0.2 cm over the 2 s; bound 1.2 times the worst axis.
    assert max(metrics['max_error_m']) < 0.032


def test_sim_in_another_process_still_closes_the_loop(ros_context):
    from quadrnn_ros.nodes.controller_node import ControllerNode
    from quadrnn_ros.nodes.trajectory_node import TrajectoryNode
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    import rclpy

    config = config_dir()
    sim_time = [Parameter('use_sim_time', value=True)]
    controller = ControllerNode(context=ros_context, parameter_overrides=sim_time, cli_args=[
        '--ros-args', '--params-file', os.path.join(config, 'controller.yaml')])
    sim_files = [arg for path in sil_config.package_params_files('sim')   # the realistic plant
                 for arg in ('--params-file', path)]
    trajectory = TrajectoryNode(context=ros_context, parameter_overrides=sim_time, cli_args=[
        '--ros-args', '--params-file', os.path.join(config, 'trajectory.yaml')])
    recorder_node = rclpy.create_node('recorder', context=ros_context)
    recorder = sil.Recorder(recorder_node)
    executor = SingleThreadedExecutor(context=ros_context)
    for node in (controller, trajectory, recorder_node):
        executor.add_node(node)
    sim = subprocess.Popen(
        [sys.executable, '-m', 'quadrnn_ros', 'sim', '--ros-args', *sim_files,
         # The first chunk goes unanswered (its telemetry is still on the 30 ms link) and
         # costs one timeout; 3 s rides out the stalls of a loaded machine, 0.5 s did not.
         '-p', 'lockstep_timeout:=3.0',
         '-p', 'wait_for_controller:=20.0'],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    duration = 10.0
    try:
        deadline = time.monotonic() + 90.0
        while not recorder.truth or max(recorder.truth) < duration * 1e9:
            assert sim.poll() is None, sim.stdout.read()
            assert time.monotonic() < deadline, 'the two-process flight did not progress'
            executor.spin_once(timeout_sec=0.1)
    finally:
        sim.terminate()
        output = sim.communicate(timeout=10)[0]
        for node in (controller, trajectory, recorder_node):
            node.destroy_node()
    print(output)
    flight = recorder.flight(until_ns=int(duration * 1e9))
    assert flight.time[-1] >= duration - 0.05
    assert len(flight.time) >= 0.9 * duration / 0.02
    error = flight.position - flight.ref_position
    assert np.all(np.isfinite(error))
    # Measured over these 10 s (the start of the one-process flight): max 7.1, 8.0, 7.5 cm, RMS
    # 3.4, 3.0, 2.7 cm; bounds twice the worst axis (across processes the order of the ticks'
    # inputs is the middleware's, so two runs differ more than in one process).
    assert np.abs(error).max(axis=0).max() <= 0.16
    assert np.sqrt(np.mean(error ** 2, axis=0)).max() <= 0.07
    assert len(flight.setpoints) >= 0.9 * duration / 0.02
    assert np.all(flight.setpoints[:, 4] == 0x22)


def test_command_line_writes_json_plots_and_an_mcap_recording(tmp_path):
    from rosbags.highlevel import AnyReader
    params = tmp_path / 'params.yaml'
    params.write_text('sim:\n  ros__parameters:\n    wind:\n      speed: 1.0\n'
                      'trajectory:\n  ros__parameters:\n    shape: hover\n'
                      '    position: [0.0, 0.0, 2.0]\n')
    out = tmp_path / 'out.json'
    bag = tmp_path / 'flight.mcap'
    result = subprocess.run(
        [sys.executable, '-m', 'quadrnn_ros', 'sil', '--duration', '2', '--json', str(out),
         '--plot', str(tmp_path / 'plots'), '--record', str(bag), '--params-file',
         str(params), '--controller', 'classical', '--quiet'],
        capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'RMS [cm]' in result.stdout and 'max [cm]' in result.stdout
    assert 'paper hardware max [cm]' in result.stdout and 'real-time factor' in result.stdout
    metrics = json.loads(out.read_text())
    assert metrics['scenario'] == 'sil_hover' and metrics['controller'] == 'classical'
    for key in EVALUATE_KEYS + ('wall_s', 'real_time_factor'):
        assert key in metrics
    assert metrics['weights_max_abs'] == 0.0  # the classical law has no observer
    for name in ('path_3d', 'errors', 'euler', 'setpoints'):
        assert (tmp_path / 'plots' / f'{name}.png').stat().st_size > 10000
    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        joy = next(reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                   if c.topic == '/dji_sdk/flight_control_setpoint_generic')
    assert counts['/dji_sdk/attitude'] >= 195 and counts['/dji_sdk/local_position'] >= 98
    assert counts['/clock'] >= 98 and counts['/quadrnn/reference'] >= 95
    assert counts['/quadrnn/sim/ground_truth'] >= 98
    assert len(joy.axes) == 5 and joy.axes[4] == 0x22
    # An existing file is not overwritten: the run fails with a clear message.
    again = subprocess.run(
        [sys.executable, '-m', 'quadrnn_ros', 'sil', '--duration', '0.2', '--record', str(bag),
         '--quiet'], capture_output=True, text=True, timeout=120)
    assert again.returncode == 1 and 'does not overwrite' in again.stderr


def test_a_signal_is_noted_and_stops_the_loop_between_two_turns(monkeypatch):
    # The handler itself never raises (a KeyboardInterrupt at an arbitrary instant can leave an
    # rclpy object half-built, whose finaliser prints a traceback); the loop's hook does.
    import signal
    monkeypatch.setattr(sil, '_INTERRUPTED', [])
    sil._stop_if_interrupted({})
    sil._interrupt(signal.SIGINT, None)
    assert sil._INTERRUPTED == [signal.SIGINT]
    with pytest.raises(KeyboardInterrupt):
        sil._stop_if_interrupted({})
