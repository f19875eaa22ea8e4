"""Tests of the sim node through its real topics, services and parameters (real rclpy)."""

import math
import time

from geometry_msgs.msg import PointStamped, QuaternionStamped, Vector3Stamped
import numpy as np
import pytest
from quadrnn_ros.common import dji
from quadrnn_ros.common.rotations import euler_to_matrix
from quadrnn_ros.nodes.sim_node import SimNode
from quadrnn_ros.plant import presets
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, Joy
from std_msgs.msg import Float32, UInt8

pytestmark = pytest.mark.ros

# The ideal plant (the paper's attitude law, perfect sensors) without wind.
CALM = [Parameter('plant', value='ideal'), Parameter('wind.speed', value=0.0),
        Parameter('wind.turbulence', value=0.0)]
PITCH = 0.1
HOVER_PERCENT = 8.945 + 0.7389 * 2.355 * 9.81 / math.cos(PITCH)
NORTH = math.pi / 2


class Responder(Node):
    """Stands in for a controller: answers each /clock with a Joy stamped at that time.

    It counts every telemetry message by its header stamp and keeps the last of each.
    ``axes_for(t)`` gives the axes to send at simulated time t [s].
    """

    def __init__(self, context, axes_for):
        super().__init__('responder', context=context)
        self.axes_for = axes_for
        self.stamps = {}
        self.last = {}
        self.clock = 0.0
        self.clocks = 0
        self.joy = self.create_publisher(Joy, dji.TOPIC_SETPOINT, 10)
        self.create_subscription(Clock, '/clock', self._on_clock, 10)
        for msg_type, topic in ((QuaternionStamped, dji.TOPIC_ATTITUDE), (Imu, dji.TOPIC_IMU),
                                (PointStamped, dji.TOPIC_LOCAL_POSITION),
                                (Vector3Stamped, dji.TOPIC_VELOCITY),
                                (Float32, dji.TOPIC_HEIGHT), (UInt8, dji.TOPIC_FLIGHT_STATUS)):
            self.stamps[topic] = []
            self.create_subscription(msg_type, topic,
                                     lambda msg, topic=topic: self._on_telemetry(topic, msg), 10)

    def _on_telemetry(self, topic, msg):
        stamp = msg.header.stamp if hasattr(msg, 'header') else None
        self.stamps[topic].append(self.clock if stamp is None
                                  else stamp.sec + stamp.nanosec * 1e-9)
        self.last[topic] = msg

    def _on_clock(self, msg):
        self.clock = msg.clock.sec + msg.clock.nanosec * 1e-9
        self.clocks += 1
        joy = Joy(axes=[float(v) for v in self.axes_for(self.clock)])
        joy.header.stamp = msg.clock
        self.joy.publish(joy)


def spin_until(executor, condition, timeout):
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, 'timed out'
        executor.spin_once(timeout_sec=0.05)


def make_sim(context, *parameters):
    return SimNode(context=context, parameter_overrides=CALM + [
        Parameter('wait_for_controller', value=5.0), Parameter('lockstep_timeout', value=3.0),
        *parameters])


def fly_answered(context, sim, axes_for, until):
    """Fly ``sim`` answered by a :class:`Responder` until simulated ``until`` [s]; return it."""
    responder = Responder(context, axes_for)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(sim)
    executor.add_node(responder)
    spin_until(executor, lambda: sim.autopilot.time >= until, timeout=30.0)
    for _ in range(5):
        executor.spin_once(timeout_sec=0.01)
    return responder


def body_x_axis(q):
    """Return the body x axis in the world frame of a geometry_msgs Quaternion."""
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w)])


def forward_north(_t):
    return [0.0, PITCH, HOVER_PERCENT, NORTH, dji.DEFAULT_FLAG]


def test_a_joy_in_gives_telemetry_at_the_m100_rates_and_conventions(ros_context):
    sim = make_sim(ros_context, Parameter('initial_yaw', value=NORTH))
    responder = fly_answered(ros_context, sim, forward_north, 3.0)
    assert sim.lockstep_timeouts == 0
    assert sim.autopilot.stats['accepted'] >= 149 and sim.autopilot.stats['rejected'] == 0
    # Messages per simulated second, counted by stamp over [1, 3) s.
    expected = {dji.TOPIC_ATTITUDE: 100, dji.TOPIC_IMU: 100, dji.TOPIC_LOCAL_POSITION: 50,
                dji.TOPIC_VELOCITY: 50, dji.TOPIC_HEIGHT: 50, dji.TOPIC_FLIGHT_STATUS: 50}
    for topic, rate in expected.items():
        stamps = np.array(responder.stamps[topic])
        count = np.count_nonzero((stamps >= 1.0 - 1e-9) & (stamps < 3.0 - 1e-9))
        assert count == pytest.approx(2 * rate, abs=1 if topic in (
            dji.TOPIC_HEIGHT, dji.TOPIC_FLIGHT_STATUS) else 0), topic
    # One /clock per 20 ms lockstep chunk (plus time 0).
    assert responder.clocks == pytest.approx(151, abs=1)
    # (Its speed against the wall is a benchmark figure, not this test's.)
    # Attitude: body FLU -> world ENU, pitched nose-down, facing north.
    body_x = body_x_axis(responder.last[dji.TOPIC_ATTITUDE].quaternion)
    np.testing.assert_allclose(body_x, euler_to_matrix(0.0, PITCH, NORTH)[:, 0], atol=0.01)
    assert body_x[2] < -0.09  # the nose points down
    assert responder.last[dji.TOPIC_ATTITUDE].header.frame_id == 'body_FLU'
    # dji_sdk 3.8 frame names: '/local' for the local position, 'ground_ENU' for velocity.
    assert responder.last[dji.TOPIC_LOCAL_POSITION].header.frame_id == '/local'
    assert responder.last[dji.TOPIC_VELOCITY].header.frame_id == 'ground_ENU'
    # Velocity and position in ENU: flying forward when facing north is +y.
    velocity = responder.last[dji.TOPIC_VELOCITY].vector
    position = responder.last[dji.TOPIC_LOCAL_POSITION].point
    assert velocity.y > 1.0 and abs(velocity.x) < 0.1 and abs(velocity.z) < 0.2
    assert position.y > 1.0 and abs(position.x) < 0.1
    assert responder.last[dji.TOPIC_HEIGHT].data == pytest.approx(position.z, abs=0.01)
    assert responder.last[dji.TOPIC_FLIGHT_STATUS].data == dji.STATUS_IN_AIR
    imu = responder.last[dji.TOPIC_IMU]
    assert imu.linear_acceleration.z == pytest.approx(9.81 * math.cos(PITCH), abs=0.3)
    sim.destroy_node()
    responder.destroy_node()


MALFORMED = [
    [],
    [0.0, 0.0, 30.0],
    [0.0, 0.0, 30.0, 0.0, 34.0, 1.0, 2.0],
    [math.nan, 0.0, 30.0, 0.0, 34.0],
    [0.0, math.inf, 30.0, 0.0, 34.0],
    [0.0, 0.0, -math.inf, 0.0, 34.0],
    [0.0, 0.0, 30.0, 0.0, math.nan],
    [0.0, 0.0, 30.0, 0.0, 0x80],
    [0.0, 0.0, 30.0, 0.0, 0xC2],
    [0.0, 0.0, 30.0, 0.0, 3.5],
    [0.0, 0.0, 500.0, 0.0, 34.0],
    [1.2, 0.0, 30.0, 0.0, 34.0],
    [3.0e38, -3.0e38, 30.0, 0.0, 34.0],
]


def test_malformed_joys_never_stop_the_sim(ros_context):
    def axes_for(t):
        k = int(round(t / 0.02))
        return forward_north(t) if k < 10 or k % 2 else MALFORMED[(k // 2) % len(MALFORMED)]

    # A rejected setpoint is no answer: each malformed one leaves the wait to the timeout.
    sim = make_sim(ros_context, Parameter('initial_yaw', value=NORTH),
                   Parameter('lockstep_timeout', value=0.05))
    responder = Responder(ros_context, axes_for)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(sim)
    executor.add_node(responder)
    spin_until(executor, lambda: sim.autopilot.time >= 2.0, timeout=30.0)
    stats = sim.autopilot.stats
    assert stats['rejected'] >= 40
    # Every rejected setpoint timed out (a late valid answer on a loaded machine may add one).
    assert stats['rejected'] - 2 <= sim.lockstep_timeouts <= stats['rejected'] + \
        0.2 * stats['accepted']
    assert stats['rejected_by_reason']['nonfinite'] > 0
    assert stats['rejected_by_reason']['axes_count'] > 0
    assert stats['rejected_by_reason']['tilt'] > 0
    state = sim.autopilot.state
    assert np.all(np.isfinite(state.to_vector()))
    assert state.euler[1] == pytest.approx(PITCH, abs=0.01)  # still flying the valid command
    assert sim.published['attitude'] >= 200
    sim.destroy_node()
    responder.destroy_node()


def test_invalid_parameters_are_refused_with_a_reason(ros_context):
    sim = make_sim(ros_context, Parameter('autostart', value=False))
    client_node = Node('param_client', context=ros_context)
    client = client_node.create_client(SetParameters, '/sim/set_parameters')
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(sim)
    executor.add_node(client_node)
    spin_until(executor, client.service_is_ready, timeout=10.0)

    def set_parameter(name, value):
        future = client.call_async(SetParameters.Request(
            parameters=[Parameter(name, value=value).to_parameter_msg()]))
        spin_until(executor, future.done, timeout=10.0)
        return future.result().results[0]

    cases = [
        ('wind.speed', -1.0, 'wind.speed'),
        ('faults.nan.topic', 'gps', 'faults.nan.topic must be one of'),
        ('faults.motor.index', 3, 'faults.motor.fraction must be in (0, 1]'),
        ('stamp_source', 'never', 'stamp_source'),
        ('vehicle', 'literature', 'read-only'),
        ('use_sim_time', True, 'owns /clock'),
        ('thrust_map.slope', 5.0, 'not more than'),
    ]
    for name, value, words in cases:
        result = set_parameter(name, value)
        assert not result.successful, name
        assert words in result.reason, (name, result.reason)
    assert sim.autopilot.config.environment.wind_speed == 0.0
    result = set_parameter('wind.speed', 4.0)
    assert result.successful
    assert sim.autopilot.config.environment.wind_speed == 4.0
    result = set_parameter('faults.motor.fraction', 0.3)
    assert result.successful and set_parameter('faults.motor.index', 3).successful
    assert sim.autopilot.config.faults.motor_index == 3
    sim.destroy_node()
    client_node.destroy_node()


@pytest.mark.parametrize('parameter, words', [
    (Parameter('attitude_emulation', value='magic'), 'attitude_emulation'),
    (Parameter('use_sim_time', value=True), 'owns /clock'),
    (Parameter('lockstep_period', value=0.0105), 'whole multiple'),
])
def test_an_invalid_start_configuration_is_refused(ros_context, parameter, words):
    with pytest.raises(ValueError, match=words):
        SimNode(context=ros_context, parameter_overrides=[parameter])


def test_real_time_mode_follows_the_wall_clock(ros_context):
    # 200 Hz physics: a fifth of the default's CPU, so that a loaded machine can keep pace.
    sim = SimNode(context=ros_context, parameter_overrides=CALM + [
        Parameter('lockstep', value=False), Parameter('real_time_factor', value=2.0),
        Parameter('physics_rate_hz', value=200.0)])
    counter = Node('counter', context=ros_context)
    clocks = []
    counter.create_subscription(Clock, '/clock', lambda msg: clocks.append(
        msg.clock.sec + msg.clock.nanosec * 1e-9), 10)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(sim)
    executor.add_node(counter)
    spin_until(executor, lambda: sim.wall_started is not None, timeout=5.0)
    started = time.monotonic()
    while time.monotonic() - started < 1.0:
        executor.spin_once(timeout_sec=0.01)
    elapsed = time.monotonic() - started
    # Paced by the wall clock: never ahead of real_time_factor x wall time (a lockstep or
    # free-running sim would be far ahead), and well above 1 x (the idle pace of lockstep)
    # once the time it gave up to catch up after a stall is counted (a 2-core machine loaded
    # with other test runs was seen 31 % behind at 1 kHz physics).
    assert sim.autopilot.time <= 2.0 * elapsed + 0.1
    assert sim.autopilot.time + sim.real_time_skipped >= 0.6 * 2.0 * elapsed
    assert clocks and clocks == sorted(clocks)
    # With no setpoint at all the autopilot brakes and hovers where it started.
    assert sim.autopilot.mode == 'brake'
    assert abs(sim.autopilot.state.position[2] - 2.0) < 0.05
    sim.destroy_node()
    counter.destroy_node()


#: What a sim on the realistic plant reads back: its attitude loop, noise and latency.
REALISTIC_READBACK = {
    'plant': 'realistic', 'attitude_emulation': 'second_order', 'attitude.noise': 0.003,
    'velocity.noise': 0.02, 'local_position.noise': 0.025, 'imu.accel_noise': 0.3,
    'telemetry.latency': 0.03, 'attitude.delay': presets.REALISTIC_M100['attitude.delay']}


def get_parameters(executor, client_node, node_name, names):
    """Return {name: value} read through the GetParameters service of ``node_name``."""
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python
    client = client_node.create_client(GetParameters, f'/{node_name}/get_parameters')
    spin_until(executor, client.service_is_ready, timeout=20.0)
    future = client.call_async(GetParameters.Request(names=list(names)))
    spin_until(executor, future.done, timeout=20.0)
    return {name: parameter_value_to_python(value)
            for name, value in zip(names, future.result().values)}


def test_a_sim_without_parameters_flies_the_realistic_plant(ros_context):
    sim = SimNode(context=ros_context)
    client_node = Node('param_reader', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(sim)
    executor.add_node(client_node)
    try:
        values = get_parameters(executor, client_node, 'sim', list(REALISTIC_READBACK))
        assert values == pytest.approx(REALISTIC_READBACK)
        # The vehicle it built is the preset's, value for value.
        from quadrnn_ros.plant.autopilot_config import config_from_params
        assert sim.autopilot.config == config_from_params(presets.realistic_params())
        assert sim.autopilot.config.channel('attitude').noise == 0.003
    finally:
        executor.shutdown()
        sim.destroy_node()
        client_node.destroy_node()


def test_the_ideal_plant_is_asked_for_by_name_and_any_setting_overrides_a_plant(ros_context):
    from quadrnn_ros.plant.autopilot_config import config_from_params
    ideal = SimNode(context=ros_context, parameter_overrides=[
        Parameter('plant', value='ideal'), Parameter('autostart', value=False)])
    assert ideal.autopilot.config == config_from_params({})
    assert ideal.get_parameter('attitude_emulation').value == 'backstepping'
    assert ideal.get_parameter('attitude.noise').value == 0.0
    ideal.destroy_node()
    noisy = SimNode(context=ros_context, parameter_overrides=[
        Parameter('attitude.noise', value=0.01), Parameter('autostart', value=False)])
    assert noisy.autopilot.config.channel('attitude').noise == 0.01
    assert noisy.autopilot.config.attitude_emulation == 'second_order'
    noisy.destroy_node()
    with pytest.raises(ValueError, match="plant must be one of \\['realistic', 'ideal'\\]"):
        SimNode(context=ros_context, parameter_overrides=[Parameter('plant', value='kind')])


def test_python_m_sim_without_arguments_flies_the_realistic_plant():
    """``python -m quadrnn_ros sim`` (what ``ros2 run quadrnn_ros sim`` runs), no argument."""
    import os
    import subprocess
    import sys

    import rclpy
    from rclpy.context import Context
    from ros_helpers import own_domain, release_context

    domain = own_domain(5)
    sim = subprocess.Popen([sys.executable, '-m', 'quadrnn_ros', 'sim'],
                           env=dict(os.environ, ROS_DOMAIN_ID=str(domain)),
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    client_node = Node('param_reader', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(client_node)
    try:
        values = get_parameters(executor, client_node, 'sim', list(REALISTIC_READBACK))
        assert values == pytest.approx(REALISTIC_READBACK)
    finally:
        executor.shutdown()
        client_node.destroy_node()
        release_context(context)
        sim.terminate()
        _, stderr = sim.communicate(timeout=20)
    assert sim.returncode == 0, stderr
    assert 'plant realistic, attitude second_order' in stderr


def test_the_help_gives_the_realistic_defaults_and_names_the_ideal_plant():
    from quadrnn_ros.nodes.sim_node import help_text
    text = help_text()
    assert "plant (default 'realistic')" in text
    assert "attitude_emulation (default 'second_order')" in text
    assert 'plant:=ideal' in text


def test_the_realistic_preset_is_accepted_as_node_parameters(ros_context):
    overrides = [Parameter(name, value=value)
                 for name, value in presets.realistic_params().items()]
    sim = make_sim(ros_context, Parameter('autostart', value=False), *overrides)
    config = sim.autopilot.config
    assert config.attitude_emulation == 'second_order'
    assert config.attitude_gain == tuple(presets.REALISTIC_M100['attitude.gain'])
    assert config.motor_time_constant == 0.03
    assert config.channel('local_position').noise_correlation_time == 1.5
    assert (list(sim.get_parameter('attitude.natural_frequency').value)
            == presets.REALISTIC_M100['attitude.natural_frequency'])
    # Drag may change while running (it is environment); the inner loop and motors may not.
    results = sim.set_parameters([Parameter('drag.rotor_coefficient', value=1.0e-4)])
    assert results[0].successful and sim.autopilot.model.rotor_drag == 1.0e-4
    results = sim.set_parameters([Parameter('motor.time_constant', value=0.05)])
    assert not results[0].successful and 'read-only' in results[0].reason
    sim.destroy_node()


class Forger(Responder):
    """A responder that can stop answering, or answer once with a forged stamp."""

    def __init__(self, context):
        super().__init__(context, forward_north)
        self.answering = True
        self.forge = None   # axes to send once, stamped 2^31 - 1 s

    def _on_clock(self, msg):
        self.clock = msg.clock.sec + msg.clock.nanosec * 1e-9
        self.clocks += 1
        if self.forge is not None:
            joy = Joy(axes=[float(v) for v in self.forge])
            joy.header.stamp.sec = 2 ** 31 - 1
            self.forge = None
            self.joy.publish(joy)
        if self.answering:
            joy = Joy(axes=[float(v) for v in self.axes_for(self.clock)])
            joy.header.stamp = msg.clock
            self.joy.publish(joy)


@pytest.mark.parametrize('axes', [[math.nan, 0.0, 30.0, 0.0, 34.0], [0.0, 0.0, 90.0, 0.0, 34.0]],
                         ids=['rejected', 'valid'])
def test_a_setpoint_stamped_in_the_future_never_releases_lockstep(ros_context, axes):
    # 1 s: long enough that a stall of a loaded machine is not a timeout of its own.
    sim = make_sim(ros_context, Parameter('lockstep_timeout', value=1.0))
    forger = Forger(ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(sim)
    executor.add_node(forger)
    spin_until(executor, lambda: sim.autopilot.time >= 0.5, timeout=30.0)
    assert sim.lockstep_timeouts == 0
    forger.forge = axes
    spin_until(executor, lambda: sim.autopilot.time >= 1.0, timeout=30.0)
    accepted = sim.autopilot.stats['accepted']
    # The forged stamp counts for nothing: it is refused before the autopilot sees it (a valid
    # 90 % thrust would climb) and, once the answers stop, every chunk waits for its timeout.
    assert sim.future_setpoints == 1
    forger.answering = False
    # Once the answers stop the sim waits one lockstep_timeout, then advances at its idle pace
    # (1 x real time): the forged stamp does not release it to run free.
    spin_until(executor, lambda: sim.idle, timeout=10.0)
    assert sim.lockstep_timeouts == 1
    started = time.monotonic()
    time_before = sim.autopilot.time
    spin_until(executor, lambda: time.monotonic() - started >= 1.0, timeout=10.0)
    wall = time.monotonic() - started
    assert sim.autopilot.stats['accepted'] == accepted
    assert sim.autopilot.time - time_before <= 1.5 * wall
    assert abs(sim.autopilot.state.velocity[2]) < 0.5
    sim.destroy_node()
    forger.destroy_node()


def test_another_clock_publisher_is_an_error_with_a_diagnostics_entry_in_both_modes(
        ros_context):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    for lockstep in (True, False):
        sim = make_sim(ros_context, Parameter('lockstep', value=lockstep),
                       Parameter('wait_for_controller', value=0.0))
        other = Node('other_sim', context=ros_context)
        other.create_publisher(Clock, '/clock', 10)
        statuses = []
        other.create_subscription(DiagnosticArray, '/diagnostics',
                                  lambda msg: statuses.extend(msg.status), 10)
        executor = SingleThreadedExecutor(context=ros_context)
        executor.add_node(sim)
        executor.add_node(other)
        spin_until(executor, lambda: any(s.level == DiagnosticStatus.ERROR for s in statuses),
                   timeout=10.0)
        assert sim.other_clock_publishers == 1 and sim.clock_conflicts == 1
        error = next(s for s in statuses if s.level == DiagnosticStatus.ERROR)
        assert 'other /clock publisher' in error.message and error.name.startswith('sim')
        assert {v.key: v.value for v in error.values}['other_clock_publishers'] == '1'
        executor.shutdown()
        sim.destroy_node()
        other.destroy_node()


def test_a_malformed_serialized_joy_is_dropped_and_reported_under_its_name(ros_context, capfd):
    import struct
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    sim = make_sim(ros_context, Parameter('autostart', value=False))
    sender = Node('sender', context=ros_context)
    joy = sender.create_publisher(Joy, dji.TOPIC_SETPOINT,
                                  QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(sim)
    executor.add_node(sender)
    spin_until(executor, lambda: sim._setpoint_sub.get_publisher_count() > 0, timeout=5.0)
    good = serialize_message(Joy(axes=[0.0, 0.0, 40.0, 0.0, float(dji.DEFAULT_FLAG)]))
    bad = good[:20] + struct.pack('<I', 10 ** 6) + good[24:]   # axes: a million floats
    for _ in range(5):
        joy.publish(bad)
    spin_until(executor, lambda: sim.malformed_setpoints == 5, timeout=5.0)
    joy.publish(good)
    spin_until(executor, lambda: sim.autopilot.stats['received'] == 1, timeout=5.0)
    assert sim.autopilot.stats['accepted'] == 1 and sim.malformed_setpoints == 5
    err = capfd.readouterr().err
    lines = [line for line in err.splitlines() if 'malformed setpoint message dropped' in line]
    assert len(lines) == 1 and '[sim]' in lines[0] and 'axes length 1000000' in lines[0]
    assert 'sequence size exceeds remaining buffer' not in err
    sim.destroy_node()
    sender.destroy_node()


class Ground(Responder):
    """A responder that also records flight status, GPS health, the remote and local_position."""

    def __init__(self, context, axes_for):
        super().__init__(context, axes_for)
        self.statuses, self.gps, self.rc, self.positions = [], [], [], []
        self.create_subscription(UInt8, dji.TOPIC_FLIGHT_STATUS, self._on_status, 10)
        self.create_subscription(UInt8, dji.TOPIC_GPS_HEALTH,
                                 lambda msg: self.gps.append(msg.data), 10)
        self.create_subscription(Joy, dji.TOPIC_RC, lambda msg: self.rc.append(msg), 10)
        self.create_subscription(PointStamped, dji.TOPIC_LOCAL_POSITION,
                                 lambda msg: self.positions.append(msg), 10)

    def _on_status(self, msg):
        if not self.statuses or self.statuses[-1] != msg.data:
            self.statuses.append(msg.data)


def hover(_t):
    return [0.0, 0.0, 8.945 + 0.7389 * 2.355 * 9.81, 0.0, dji.DEFAULT_FLAG]


def call(executor, node, kind, name, request):
    client = node.create_client(kind, name)
    spin_until(executor, client.service_is_ready, timeout=10.0)
    future = client.call_async(request)
    spin_until(executor, future.done, timeout=10.0)
    return future.result()


def test_bring_up_through_the_services_and_topics_from_the_ground(ros_context):
    from std_srvs.srv import SetBool, Trigger
    sim = make_sim(ros_context, Parameter('start_in_air', value=False),
                   Parameter('initial_position', value=[0.0, 0.0, 0.0]),
                   Parameter('gps.health', value=3), Parameter('rc.mode', value='P'))
    ground = Ground(ros_context, hover)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(sim)
    executor.add_node(ground)
    spin_until(executor, lambda: sim.autopilot.time >= 0.5, timeout=30.0)
    assert ground.statuses == [dji.STATUS_ON_GROUND]
    assert ground.gps[-1] == 3 and len(ground.gps) == pytest.approx(26, abs=2)  # 50 Hz
    assert list(ground.rc[-1].axes) == [0.0, 0.0, 0.0, 0.0, dji.RC_MODE_P, dji.RC_GEAR_DOWN]
    assert ground.positions == []  # no local_position before set_local_pos_ref
    assert sim.ignored_setpoints > 0 and sim.autopilot.stats['received'] == 0
    assert call(executor, ground, Trigger, dji.SERVICE_TAKEOFF, Trigger.Request()).message \
        == 'takeoff: no control authority'
    refused = call(executor, ground, SetBool, dji.SERVICE_AUTHORITY, SetBool.Request(data=True))
    assert not refused.success and 'F' in refused.message
    sim.set_parameters([Parameter('rc.mode', value='F')])
    assert call(executor, ground, SetBool, dji.SERVICE_AUTHORITY,
                SetBool.Request(data=True)).success
    refused = call(executor, ground, Trigger, dji.SERVICE_LOCAL_POS_REF, Trigger.Request())
    assert not refused.success and 'GPS health 3' in refused.message
    sim.set_parameters([Parameter('gps.health', value=5)])
    assert call(executor, ground, Trigger, dji.SERVICE_LOCAL_POS_REF, Trigger.Request()).success
    spin_until(executor, lambda: ground.positions, timeout=10.0)
    assert ground.positions[-1].header.frame_id == '/local'
    assert call(executor, ground, Trigger, dji.SERVICE_TAKEOFF, Trigger.Request()).success
    spin_until(executor, lambda: ground.statuses[-1] == dji.STATUS_IN_AIR, timeout=30.0)
    assert ground.statuses == [1, 2, 3]
    assert ground.positions[-1].point.z == pytest.approx(1.15, abs=0.1)
    # In the air the local origin stays where it is: refused, with the reason.
    origin = sim.tasks.local_ref.copy()
    moved = call(executor, ground, Trigger, dji.SERVICE_LOCAL_POS_REF, Trigger.Request())
    assert not moved.success and 'only on the ground' in moved.message
    assert (sim.tasks.local_ref == origin).all()
    flown = sim.tasks.counts['setpoints_flown']
    spin_until(executor, lambda: sim.tasks.counts['setpoints_flown'] > flown + 10, timeout=10.0)
    assert call(executor, ground, Trigger, dji.SERVICE_LAND, Trigger.Request()).success
    spin_until(executor, lambda: ground.statuses[-1] == dji.STATUS_ON_GROUND, timeout=30.0)
    assert ground.statuses == [1, 2, 3, 4, 5, 1]
    assert sim.autopilot.state.position[2] < 0.02
    assert not call(executor, ground, Trigger, dji.SERVICE_GO_HOME, Trigger.Request()).success
    assert sim.lockstep_timeouts == 0
    sim.destroy_node()
    ground.destroy_node()


def test_a_ground_frame_roll_at_yaw_90_deg_pitches_and_limits_apply_on_the_topic(ros_context):
    roll = 0.1
    ground_flag = dji.VERTICAL_THRUST | dji.HORIZONTAL_ANGLE | dji.YAW_ANGLE

    def axes_for(t):
        if 1.0 <= t < 1.2:  # 31 deg: beyond the M100's 30 deg, rejected
            return [math.radians(31.0), 0.0, 40.0, NORTH, ground_flag]
        return [roll, 0.0, HOVER_PERCENT, NORTH, ground_flag]

    sim = make_sim(ros_context, Parameter('initial_yaw', value=NORTH),
                   Parameter('attitude_emulation', value='first_order'),
                   Parameter('lockstep_timeout', value=0.05))
    responder = fly_answered(ros_context, sim, axes_for, 2.5)
    body_x = body_x_axis(responder.last[dji.TOPIC_ATTITUDE].quaternion)
    # Facing north, a ground-frame roll of +0.1 rad pitches the nose up by 0.1 rad (the thrust
    # leans south), it does not roll the vehicle.
    np.testing.assert_allclose(body_x, euler_to_matrix(0.0, -roll, NORTH)[:, 0], atol=0.01)
    assert responder.last[dji.TOPIC_VELOCITY].vector.y < -0.3
    stats = sim.autopilot.stats
    assert stats['rejected_by_reason']['tilt'] == pytest.approx(10, abs=1)
    sim.destroy_node()
    responder.destroy_node()
