"""Closed loop through the bridge: sim -> rosbridge (test server) -> bridge -> controller -> back.

The test server (a subprocess) steps the simulated M100 in real time with the section VI wind
and the -20 % model error (the SIL setup); the controller and trajectory nodes run as
``python -m quadrnn_ros ...`` processes with config/controller.yaml and config/trajectory.yaml
(the lemniscate, started 3 s after the trajectory node), and the bridge in this process. The
tracking error is the true position (server) minus the reference (recorded), from half a second
after the controller engaged. Bars: test_sil.py's (max 10 cm, RMS 5 cm per axis) with 10 ms of
link latency each way, twice those with 30 ms + up to 10 ms of jitter each way.

Over a network link the controller's ``state_timeout`` must cover the link latency plus two
position periods (docs/deployment.md): 0.1 s and 0.12 s here.
"""

import signal
import subprocess
import sys
import time

from bridge_harness import Flight, make_server
import numpy as np
import pytest
from quadrnn_ros.common import dji
from std_srvs.srv import SetBool

# Real-time flights of four processes on wall time: on a 2-core machine that the rest of the
# suite loads they failed in about 2 of 7 full runs (process stalls of 150-480 ms read as stale
# state), and passed alone. They run with `make bench` (marker long), not in `make test`.
pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.long]

CONTROL_PERIOD = 0.02
#: The physics runs at 500 Hz in these real-time flights (half the SIL's CPU).
PHYSICS = {'physics_rate_hz': 500.0}


def fly(ros_context, latency, jitter, state_timeout, duration, during=None):
    """Fly the lemniscate through the bridge; return (flight, engaged wall time, end)."""
    flight = Flight(ros_context, make_server(latency, jitter, params=PHYSICS),
                    controller={'state_timeout': state_timeout},
                    trajectory={'start_time': 3.0})
    try:
        flight.wait_for(lambda: flight.bridge.link_up, 20, 'the rosbridge link')
        response = flight.call(SetBool, '/bridge/obtain_authority', SetBool.Request(data=True))
        assert response.success, response.message
        flight.wait_for(lambda: flight.bridge.setpoints_forwarded > 0, 30, 'the controller')
        engaged = time.time()
        if during is not None:
            during(flight, engaged)
        remaining = engaged + duration - time.time()
        if remaining > 0:
            time.sleep(remaining)
        return flight, engaged, time.time()
    except BaseException:
        flight.close()
        raise


def errors(flight, start, end, seconds=5.0):
    """Return (max |error|, RMS error) per axis [m] over [start, end] (>= seconds of truth)."""
    error = flight.tracking_error(start, end)
    assert len(error) >= seconds / 0.02, f'{len(error)} samples of truth and reference'
    assert np.all(np.isfinite(error))
    return np.abs(error).max(axis=0), np.sqrt(np.mean(error ** 2, axis=0))


@pytest.mark.parametrize('latency, jitter, state_timeout, scale', [
    (0.010, 0.0, 0.10, 1.0),
    (0.030, 0.010, 0.20, 2.0),
])
def test_lemniscate_through_the_bridge_within_the_sil_bars(ros_context, latency, jitter,
                                                           state_timeout, scale):
    flight, engaged, end = fly(ros_context, latency, jitter, state_timeout, duration=8.0)
    try:
        max_error, rms_error = errors(flight, engaged + 0.5, end)
        snapshot = flight.server.snapshot()
        offset = flight.bridge.clock_offset_ns * 1e-9
    finally:
        flight.close()
    brakes = sum(1 for _, axes in flight.setpoints if axes[dji.AXIS_FLAG] == dji.BRAKE_FLAG)
    print(f'latency {latency} s jitter {jitter} s: max {max_error} m, rms {rms_error} m, '
          f"{brakes} brake setpoints, {snapshot['m100_counts'].get('skipped_ticks', 0)} "
          'physics ticks skipped')
    assert max_error.max() <= 0.10 * scale
    assert rms_error.max() <= 0.05 * scale
    assert snapshot['m100_counts'].get('setpoints_accepted', 0) >= 0.9 * 8.0 / CONTROL_PERIOD
    assert snapshot['m100_counts'].get('setpoints_rejected', 0) == 0
    assert offset == pytest.approx(1234.5, abs=max(0.005, jitter))


def test_link_loss_mid_flight_brakes_the_controller_and_recovers(ros_context):
    def cut(flight, engaged):
        time.sleep(4.0)
        flight.server.link_down(0.5, mode='disconnect')

    flight, engaged, end = fly(ros_context, 0.01, 0.0, 0.1, duration=12.0, during=cut)
    try:
        snapshot = flight.server.snapshot()
        down = snapshot['link_down_at'][0]
        setpoints = list(flight.setpoints)
        max_error, rms_error = errors(flight, down + 3.0, end, seconds=3.0)
        losses, connects = flight.bridge.link_losses, flight.bridge.connects
    finally:
        flight.close()
    # The controller brakes on its stale state: DJI's brake setpoint within 3 control periods
    # of the state timeout running out after the cut.
    brakes = [t for t, axes in setpoints if t > down and axes[dji.AXIS_FLAG] == dji.BRAKE_FLAG]
    assert brakes, 'the controller never braked'
    assert brakes[0] - down <= 0.1 + 3 * CONTROL_PERIOD
    assert losses >= 1 and connects >= 2
    # Recovery: the controller flies again (angle/thrust setpoints) after the link is back.
    resumed = [t for t, axes in setpoints if t > brakes[0]
               and axes[dji.AXIS_FLAG] == dji.DEFAULT_FLAG]
    assert resumed and resumed[0] - down < 4.0
    print(f'brake after {brakes[0] - down:.3f} s, flying again after {resumed[0] - down:.3f} s; '
          f'afterwards max {max_error} m, rms {rms_error} m')
    assert max_error.max() <= 0.2 and rms_error.max() <= 0.1


DIRECT_PUBLISHER = """
import time, rclpy
from geometry_msgs.msg import PointStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
rclpy.init()
node = rclpy.create_node('direct_publisher')
pub = node.create_publisher(PointStamped, '/direct/local_position',
                            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
def tick():
    msg = PointStamped()
    msg.header.stamp = node.get_clock().now().to_msg()
    pub.publish(msg)
node.create_timer(0.02, tick)
try:
    rclpy.spin(node)
except KeyboardInterrupt:
    pass
"""


def test_bridge_latency_against_direct_ros2(ros_context):
    """Telemetry age on arrival (arrival - stamp), through the bridge and ROS 2 to ROS 2."""
    from geometry_msgs.msg import PointStamped

    flight = Flight(ros_context, make_server(0.0, 0.0, params=PHYSICS), fly=False)
    direct = subprocess.Popen([sys.executable, '-c', DIRECT_PUBLISHER])
    ages = {'bridge': [], 'direct': []}

    def record(key):
        def callback(msg):
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            ages[key].append((time.time_ns() - stamp) * 1e-9)
        return callback

    flight.probe.create_subscription(PointStamped, dji.TOPIC_LOCAL_POSITION,
                                     record('bridge'), 10)
    flight.probe.create_subscription(PointStamped, '/direct/local_position',
                                     record('direct'), 10)
    try:
        flight.wait_for(lambda: len(ages['bridge']) > 20 and len(ages['direct']) > 20, 30,
                        'both streams')
        for values in ages.values():
            values.clear()
        time.sleep(6.0)
    finally:
        direct.send_signal(signal.SIGINT)
        direct.wait(10)
        flight.close()
    result = {key: (1e3 * np.median(values), 1e3 * np.percentile(values, 99), len(values))
              for key, values in ages.items()}
    for key, (median, p99, count) in result.items():
        print(f'{key}: median {median:.2f} ms, p99 {p99:.2f} ms over {count} messages')
    assert result['bridge'][2] >= 200 and result['direct'][2] >= 200
    assert result['bridge'][0] < 30.0  # loopback, no injected latency
