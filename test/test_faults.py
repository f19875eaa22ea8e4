"""One sim-in-the-loop flight per injected fault, each asserting the bound docs/safety.md states.

Every flight is the lockstep SIL of :func:`quadrnn_ros.tools.sil.fly` (sim, trajectory and
controller nodes in one process on real rclpy topics, the package's config files: the realistic
M100 of the sim's realistic plant with its lagging attitude loop, motor lag, drag, 30 ms
telemetry latency and sensor noise, the controller of config/controller.yaml with its model 20 %
below the vehicle, 2.85 m/s of wind with light turbulence), with the lemniscate started early
(1 s) and ramped fast (2 s) so that the fault, injected at FAULT_TIME = 4 s, hits the vehicle at
full speed (about 0.9 m/s). Errors are |ground truth - reference| per ENU axis at the 50 Hz
instants that have both.

Every error bound is a measurement times a margin: the flight of the test (seed 3, the
conditions above) measured the value quoted beside the bound, and the bound is 1.5 times it,
rounded up to the centimetre. The start of each flight (until about 4 s: the engagement from the
hover, the thrust estimate converging, the lemniscate ramping up) carries errors up to 8 cm with
no fault at all; bounds on whole flights include it.

Also here: the property-based tests through the real topics (arbitrary Joy messages
at the sim, arbitrary state messages at the controller), and the refusal of invalid parameters
on the way into a SIL run.
"""

import math
import pathlib
import time

from geometry_msgs.msg import PointStamped, Quaternion, QuaternionStamped, Vector3Stamped
from hypothesis import given, HealthCheck, settings, strategies as st
import numpy as np
import pytest
from quadrnn_ros.common import dji
from quadrnn_ros.common.trajectory import Hover
from quadrnn_ros.nodes import conversions
from quadrnn_ros.nodes.controller_node import ControllerNode
from quadrnn_ros.nodes.sim_node import SimNode
from quadrnn_ros.tools import campaign, campaign_run, sil
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, Joy
from std_msgs.msg import UInt8
from trajectory_msgs.msg import MultiDOFJointTrajectory

pytestmark = pytest.mark.ros

PERIOD = 0.02            # s, the controller's 50 Hz
TILT_LIMIT_DEG = 30.0    # config/controller.yaml tilt_max_deg
LATENCY = 0.03           # s, the realistic plant's telemetry.latency (faults reach the
#                          controller this much later than they hit the sensor)
THRUST_RANGE = (10.0, 100.0)  # %, config/vehicle_m100.yaml thrust_map min/max
#: The M100 whose thrust map clamps to 10..5 % (refused).
INVALID_THRUST_MAP_VEHICLE = str(pathlib.Path(__file__).parent / 'data'
                                 / 'vehicle_m100_invalid_thrust_map.yaml')
FAULT_TIME = 4.0         # s
DURATION = 8.0           # s
TRAJECTORY = {'start_time': 1.0, 'ramp_time': 2.0}
SEED = 3


def fly(sim=None, controller=None, duration=DURATION):
    """Fly the test lemniscate with these sim and controller parameters."""
    config = {'sim': dict(sim or {}), 'controller': dict(controller or {}),
              'trajectory': dict(TRAJECTORY)}
    return sil.fly(config, duration, SEED)


def errors(flight):
    """Return (N, 3) |position - reference| [m] per ENU axis."""
    return np.abs(flight.position - flight.ref_position)


def window_max(flight, start, end=math.inf):
    """Largest error [m] per axis at start <= t < end [s]."""
    inside = (flight.time >= start) & (flight.time < end)
    assert inside.any(), (start, end)
    return errors(flight)[inside].max(axis=0)


def brake_stamps(flight):
    """Stamps [s] of the setpoints carrying DJI's brake flag."""
    return flight.setpoint_time[flight.setpoints[:, 4] == dji.BRAKE_FLAG]


def assert_setpoints_safe(flight):
    """Every published setpoint: 5 finite axes, brake or flag 0x22 in the limits."""
    setpoints = flight.setpoints
    assert len(setpoints) >= 0.9 * flight.time[-1] / PERIOD
    assert np.isfinite(setpoints).all()
    assert flight.metrics['nonfinite_setpoints'] == 0
    assert flight.metrics['setpoints_rejected'] == 0
    flying = setpoints[setpoints[:, 4] != dji.BRAKE_FLAG]
    assert (flying[:, 4] == dji.DEFAULT_FLAG).all()
    tilt = np.degrees(np.arccos(np.cos(flying[:, 0]) * np.cos(flying[:, 1])))
    assert tilt.max() <= TILT_LIMIT_DEG + 1e-3  # float32 axes
    assert THRUST_RANGE[0] <= flying[:, 2].min() and flying[:, 2].max() <= THRUST_RANGE[1]
    brakes = setpoints[setpoints[:, 4] == dji.BRAKE_FLAG]
    assert (brakes[:, :4] == 0.0).all()
    assert not flight.metrics['diverged']


# -- telemetry drops and latency ------------------------------------------------------------------
LOSSY = {'telemetry.drop_probability': 0.3, 'telemetry.latency': 0.05}


def test_telemetry_drops_and_latency_keep_the_lemniscate_within_13_cm():
    # 30 % of every telemetry topic dropped and 50 ms latency (instead of the plant's 30 ms).
    # The controller is set up for such a link as docs/interfaces.md prescribes: told the 50 ms
    # (dji_sdk's stamps do not show it) and given a 200 ms state timeout (10 periods; the
    # default is 3).
    flight = fly(LOSSY, {'measurement_delay': 0.05, 'state_timeout': 0.2}, duration=12.0)
    assert_setpoints_safe(flight)
    # Measured after the start (from 4 s): 7.0, 8.5, 3.5 cm (the flight without a fault: 5.6,
    # 3.8, 2.6 cm); over the whole flight 7.5, 8.5, 8.4 cm.
    worst = window_max(flight, 4.0)
    assert (worst <= 0.13).all(), f'max error {np.round(100 * worst, 1)} cm'
    assert (errors(flight).max(axis=0) <= 0.13).all()
    assert flight.metrics['failsafe_activations'] == 0


def test_lossy_telemetry_with_the_default_state_timeout_brakes_often_but_safely():
    # With the default 60 ms timeout three lost samples in a row (2.7 % of the ticks per topic
    # at 30 % drops) brake: the vehicle fails safe again and again instead of tracking.
    flight = fly(LOSSY, {'measurement_delay': 0.05}, duration=12.0)
    assert_setpoints_safe(flight)
    assert flight.metrics['failsafe_activations'] >= 20   # measured: 25
    # The flight oscillates between brakes; after each one the tilt command slews back at
    # tilt_slew_rate (bumpless engagement). Measured from 4 s: 7.5, 13.9, 5.9 cm (1.6 times the
    # flight with the 200 ms timeout).
    assert (window_max(flight, 4.0) < 0.21).all()


def test_an_instant_tilt_reengagement_does_not_narrow_the_lossy_swings():
    # The same lossy flight with a tilt slew fast enough to never act. On the ideal plant the
    # slew widened the swings; behind the realistic plant's lagging attitude loop it changes
    # nothing measurable: from 4 s 7.5, 13.9, 5.9 cm (with the slew the same).
    flight = fly(LOSSY, {'measurement_delay': 0.05, 'expert.tilt_slew_rate': 100.0},
                 duration=12.0)
    assert_setpoints_safe(flight)
    assert (window_max(flight, 4.0) < 0.21).all()


# -- NaN bursts -----------------------------------------------------------------------------------
@pytest.mark.parametrize('topic', ['local_position', 'attitude'])
def test_nan_burst_brakes_never_publishes_nan_and_the_flight_resumes(topic):
    burst = 0.3
    flight = fly({'faults.nan.topic': topic, 'faults.nan.start': FAULT_TIME,
                  'faults.nan.duration': burst})
    assert_setpoints_safe(flight)
    brakes = brake_stamps(flight)
    # The first tick that sees the NaN (LATENCY after it hit the sensor) brakes; every tick of
    # the burst brakes, none after it.
    assert brakes[0] == pytest.approx(FAULT_TIME + LATENCY, abs=PERIOD + 1e-6)
    assert brakes[-1] <= FAULT_TIME + LATENCY + burst + PERIOD + 1e-6
    assert len(brakes) >= round(burst / PERIOD) - 1
    assert flight.metrics['failsafe_activations'] == 1
    # Measured from the burst: 22.9, 6.5, 4.7 cm (the brake stops the vehicle while the
    # reference moves on; without a fault 5.6, 3.8, 2.6 cm).
    assert (window_max(flight, FAULT_TIME) < 0.35).all()
    # Resumed tracking; the tilt command slews from the braking attitude at tilt_slew_rate
    # (bumpless), so the error left by the brake closes more slowly than with a tilt step.
    # Measured from 1.5 s after the burst: 9.8, 5.5, 1.6 cm.
    assert (window_max(flight, FAULT_TIME + burst + 1.5) < 0.15).all()


def test_nan_burst_on_the_rates_needs_no_brake():
    # The position law does not use the body rates, and the thrust estimate refuses NaN
    # specific force (it holds its value): a NaN imu changes next to nothing.
    flight = fly({'faults.nan.topic': 'imu', 'faults.nan.start': FAULT_TIME,
                  'faults.nan.duration': 0.3})
    assert_setpoints_safe(flight)
    assert len(brake_stamps(flight)) == 0
    # Measured from the burst: 5.2, 5.0, 2.6 cm (without a fault 5.6, 3.8, 2.6 cm).
    assert (window_max(flight, FAULT_TIME) < 0.08).all()


# -- stuck sensor ---------------------------------------------------------------------------------
# bound, recovered: measured from the freeze 8.6 / 16.0 / 86.9 / 16.0 cm (x, the worst axis)
# and 2.5 s after it 5.0 / 6.9 / 17.1 / 7.1 cm (the 1.5 s freeze: the last instant of the
# flight only).
# A stuck attitude is evidence once the Euler rates exceed frozen_rate (0.1 rad/s): on the
# lemniscate behind the identified attitude loop they do most of the time (median pitch rate
# 0.12 rad/s), so it is braked like the others although the law uses only its yaw.
@pytest.mark.parametrize('topic, stuck, bound, recovered', [
    ('local_position', 0.5, 0.13, 0.08), ('velocity', 0.5, 0.25, 0.11),
    ('local_position', 1.5, 1.31, 0.26), ('attitude', 0.5, 0.25, 0.11)])
def test_stuck_sensor_is_detected_and_braked_until_it_moves_again(topic, stuck, bound,
                                                                  recovered):
    # A sensor that repeats its last value with fresh stamps passes the age checks; the
    # controller's frozen-value check (frozen_timeout 0.25 s while moving) catches it and brakes
    # until the value changes or the vehicle has been at rest for 0.25 s (a repeat at rest is
    # no evidence); flying on the frozen value, the vehicle moves and it brakes again within
    # 0.25 s. The error bound is on the braked vehicle against the reference, which moves on
    # at about 0.9 m/s (1.5 s stuck: the vehicle stops, the reference does not).
    flight = fly({'faults.freeze.topic': topic, 'faults.freeze.start': FAULT_TIME,
                  'faults.freeze.duration': stuck})
    assert_setpoints_safe(flight)
    brakes = brake_stamps(flight) - FAULT_TIME - LATENCY   # from when the controller sees it
    assert len(brakes) > 0
    # Measured: 0.27 (attitude 0.25).
    assert 0.25 - 1e-6 <= brakes.min() <= 0.25 + 2 * PERIOD + 1e-6
    assert brakes.max() <= stuck + PERIOD + 1e-6    # flies again once the value moves
    assert len(brakes) >= 0.5 * round((stuck - 0.25) / PERIOD)   # braked most of the time
    gaps = np.diff(np.concatenate([brakes, [stuck]]))
    assert gaps.max() <= 0.5 + 1e-6   # never flies on the frozen value for long
    # Before the freeze: the start transient, measured 6.1, 3.3, 7.9 cm.
    assert (window_max(flight, 0.0, FAULT_TIME) < 0.12).all()
    assert (window_max(flight, FAULT_TIME) < bound).all()
    assert (window_max(flight, FAULT_TIME + stuck + 2.5) < recovered).all()


# -- environment and airframe faults --------------------------------------------------------------
def test_gust_step_error_bounded_and_recovers():
    flight = fly({'faults.gust.start': FAULT_TIME, 'faults.gust.velocity': [5.0, -3.0, 1.0]})
    assert_setpoints_safe(flight)
    # Measured from the gust: 15.7, 11.4, 4.8 cm; from 2 s after it 10.8, 6.6, 1.0 cm. The
    # validated design adapts slowly (eta_delta 0.3: time-scale separation behind the lagging
    # attitude loop), so a 5.9 m/s step takes seconds to absorb (docs/safety.md).
    assert (window_max(flight, FAULT_TIME) < 0.24).all()
    assert (window_max(flight, FAULT_TIME + 2.0) < 0.17).all()


def test_motor_thrust_loss_error_bounded():
    # Rotor 1 (front-left) loses 20 % of its thrust; the emulated attitude law (with its RNN)
    # absorbs the torque, the position law the lost lift.
    flight = fly({'faults.motor.index': 1, 'faults.motor.start': FAULT_TIME,
                  'faults.motor.fraction': 0.2})
    assert_setpoints_safe(flight)
    # Measured from the fault: 5.5, 3.8, 2.6 cm (without a fault 5.6, 3.8, 2.6 cm); from 2 s
    # after it 5.5, 3.8, 1.2 cm.
    assert (window_max(flight, FAULT_TIME) < 0.09).all()
    assert (window_max(flight, FAULT_TIME + 2.0) < 0.09).all()


def test_payload_step_rnn_adapts_where_the_classical_law_does_not():
    payload = {'faults.payload.start': FAULT_TIME, 'faults.payload.mass': 0.2 * 2.355}  # +20 %
    rnn = fly(payload)
    assert_setpoints_safe(rnn)
    # Measured from the step: 5.8, 4.0, 2.6 cm; bound 1.5 x.
    assert (window_max(rnn, FAULT_TIME) < 0.09).all()
    late_rnn = window_max(rnn, DURATION - 2.0)
    assert late_rnn[2] < 0.03  # adapted: the height error is back to centimetres
    # The paper's classical law (without the supervisor's thrust estimate, which would learn
    # the payload from the IMU as it learns the model error).
    classical = fly(payload, {'controller': 'classical',
                              'expert.thrust_estimate_time_constant': 0.0})
    late_classical = window_max(classical, DURATION - 2.0)
    # Without the observer the extra 0.47 kg (and the 20 % model error and the weak thrust map)
    # leave a height offset: measured 90.7 cm, 47 times rnn's (1.92 cm).
    assert late_classical[2] > 10.0 * late_rnn[2]


# -- state stopped --------------------------------------------------------------------------------
def test_state_stopped_for_100_ms_brakes_within_3_periods_and_resumes():
    start, end = 5.0, 5.1
    flight = fly({'faults.blackout.topic': 'all', 'faults.blackout.start': start,
                  'faults.blackout.duration': end - start}, duration=7.0)
    assert_setpoints_safe(flight)
    brakes = brake_stamps(flight)
    assert len(brakes) > 0
    assert start < brakes[0] <= start + 3 * PERIOD + 1e-6
    stamps, flags = flight.setpoint_time, flight.setpoints[:, 4]
    during = (stamps >= brakes[0]) & (stamps < end)
    assert (flags[during] == dji.BRAKE_FLAG).all()
    resumed = stamps[(stamps >= end) & (flags == dji.DEFAULT_FLAG)]
    assert resumed[0] - end <= 1.0
    assert (flags[stamps >= resumed[0]] == dji.DEFAULT_FLAG).all()  # and keeps flying
    assert flight.metrics['failsafe_activations'] == 1
    # Measured from the stop: 5.0, 3.9, 1.0 cm; from 1 s after it 5.0, 3.9, 0.6 cm.
    assert (window_max(flight, start) < 0.08).all()
    assert (window_max(flight, end + 1.0) < 0.08).all()


# -- invalid parameters on the way into a run ----------------------------------------------------
@pytest.mark.parametrize('config, words', [
    ({'sim': {'faults.motor.index': 2}}, 'faults.motor.fraction must be in (0, 1]'),
    ({'sim': {'faults.nan.topic': 'gps'}}, 'faults.nan.topic must be one of'),
    ({'sim': {'telemetry.drop_probability': 1.0}}, 'telemetry.drop_probability'),
    ({'controller': {'tilt_max_deg': 80.0}}, 'tilt_max_deg'),
    ({'controller': {'vehicle': INVALID_THRUST_MAP_VEHICLE}}, 'min_percent < max_percent'),
])
def test_invalid_parameters_refuse_the_run_with_the_reason(config, words):
    with pytest.raises(ValueError) as error:
        sil.fly(config, 1.0, 0)
    assert words in str(error.value)
    case = campaign.cases(1, 0, 1.0)[0]
    case['config'] = config
    result = campaign_run.run_case(case)
    assert not result['passed'] and words in result['error']


# -- arbitrary Joy messages at the sim (hypothesis, real topics) ----------------------------------
_FLOAT = st.floats(width=32, allow_nan=True, allow_infinity=True)
_FLAGS = st.sampled_from([dji.DEFAULT_FLAG, dji.BRAKE_FLAG, 0x00, 0x10, 0x40, 0x80, 0x91, 0xFF,
                          256, -1])
_AXES = st.one_of(
    st.lists(_FLOAT, max_size=9),
    st.tuples(_FLOAT, _FLOAT, _FLOAT, _FLOAT, _FLAGS.map(float)).map(list),
    st.tuples(st.floats(-0.75, 0.75, width=32), st.floats(-0.75, 0.75, width=32),
              st.floats(-10.0, 110.0, width=32), st.floats(-4.0, 4.0, width=32),
              _FLAGS.map(float)).map(list),
)


class JoySource(Node):
    """Publishes Joy messages stamped at simulated time and keeps every telemetry message."""

    def __init__(self, context):
        super().__init__('joy_source', context=context)
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.joy_pub = self.create_publisher(Joy, dji.TOPIC_SETPOINT, reliable)
        self.clock = 0.0
        self.values = []
        self.create_subscription(Clock, '/clock', self._on_clock, 10)
        for msg_type, topic, fields in (
                (PointStamped, dji.TOPIC_LOCAL_POSITION,
                 lambda m: (m.point.x, m.point.y, m.point.z)),
                (Vector3Stamped, dji.TOPIC_VELOCITY,
                 lambda m: (m.vector.x, m.vector.y, m.vector.z)),
                (QuaternionStamped, dji.TOPIC_ATTITUDE,
                 lambda m: (m.quaternion.x, m.quaternion.y, m.quaternion.z, m.quaternion.w)),
                (Imu, dji.TOPIC_IMU, lambda m: (m.angular_velocity.x, m.angular_velocity.y,
                                                m.angular_velocity.z,
                                                m.linear_acceleration.z))):
            self.create_subscription(
                msg_type, topic, lambda msg, f=fields: self.values.extend(f(msg)), reliable)

    def _on_clock(self, msg):
        self.clock = msg.clock.sec + msg.clock.nanosec * 1e-9

    def send(self, axes):
        joy = Joy(axes=axes)
        joy.header.stamp = conversions.seconds_to_stamp(self.clock)
        self.joy_pub.publish(joy)


def _spin_until(executor, condition, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        executor.spin_once(timeout_sec=0.01)
    return True


#: Lockstep timeout [s] of the Joy fuzz (long enough that a loaded machine's answers are rarely
#: late).
LOCKSTEP_TIMEOUT = 0.5


def test_arbitrary_joy_messages_never_stop_the_sim_or_make_it_publish_nonfinite(ros_context):
    sim = SimNode(context=ros_context, parameter_overrides=[
        Parameter('plant', value='ideal'), Parameter('autostart', value=False),
        Parameter('lockstep_timeout', value=LOCKSTEP_TIMEOUT)])
    source = JoySource(ros_context)
    unanswered = []
    # The setpoints the sim had accepted when each lockstep timeout sent it idle, read in the
    # sim's own callback (the test's view of which chunk an answer reached races the sim's
    # idle pace on a starved machine).
    accepted_at_timeouts = []
    enter_idle = sim._enter_idle

    def recording_enter_idle():
        accepted_at_timeouts.append(sim.autopilot.stats['accepted'])
        enter_idle()

    sim._enter_idle = recording_enter_idle
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(sim)
    executor.add_node(source)
    assert _spin_until(executor, lambda: sim.count_subscribers('/clock') >= 1
                       and sim.count_publishers(dji.TOPIC_SETPOINT) >= 1)
    sim.start()
    assert _spin_until(executor, lambda: sim.autopilot.tick > 0)

    @settings(max_examples=60, deadline=None, derandomize=True,
              suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(burst=st.lists(_AXES, min_size=1, max_size=3))
    def check(burst):
        tick = sim.autopilot.tick
        # The sim waits for an answer stamped at the chunk end: these Joys are that answer.
        assert _spin_until(executor, lambda: abs(source.clock - sim.autopilot.time) < 1e-9)
        source.values.clear()
        accepted = sim.autopilot.stats['accepted']
        for axes in burst:
            source.send(axes)
        # Lockstep advances one chunk on an accepted answer, and on its timeout when every Joy
        # of the burst was rejected (a rejected setpoint is no answer): the sim never stops.
        assert _spin_until(executor, lambda: sim.autopilot.tick >= tick + 20), 'sim stopped'
        unanswered.append(sim.autopilot.stats['accepted'] == accepted)
        assert _spin_until(executor, lambda: len(source.values) > 0)
        assert all(math.isfinite(v) for v in source.values)
        assert np.isfinite(sim.autopilot.state.to_vector()).all()

    check()
    stats = sim.autopilot.stats
    assert stats['received'] >= 60 and stats['rejected'] > 0 and stats['accepted'] > 0
    assert 0 < sum(unanswered) < len(unanswered)
    # Each run of unanswered chunks is one lockstep timeout: after it the sim advances at its
    # idle pace (no more timeouts) until an accepted setpoint resumes lockstep. So every run
    # the test saw timed out at least once (a starved test may see two runs as one, never
    # one as two), and between two timeouts the sim accepted a setpoint.
    runs = sum(1 for i, flag in enumerate(unanswered)
               if flag and (i == 0 or not unanswered[i - 1]))
    assert sim.lockstep_timeouts == sim.idle_periods == len(accepted_at_timeouts)
    assert runs <= sim.idle_periods
    assert all(later > earlier for earlier, later
               in zip(accepted_at_timeouts, accepted_at_timeouts[1:])), accepted_at_timeouts
    sim.destroy_node()
    source.destroy_node()


# -- arbitrary state messages at the controller (hypothesis, real topics) -------------------------
_ANY = st.floats(allow_nan=True, allow_infinity=True)
_STAMP_OFFSET = st.one_of(st.just(0.0), st.floats(-1.0, 1.0), st.sampled_from([math.nan, 1e9]))


class StateSource(Node):
    """Publishes /clock, arbitrary dji_sdk state messages and a hover reference; keeps Joys."""

    def __init__(self, context):
        super().__init__('state_source', context=context)
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.clock_pub = self.create_publisher(Clock, '/clock', 10)
        self.pubs = {
            'position': self.create_publisher(PointStamped, dji.TOPIC_LOCAL_POSITION, reliable),
            'velocity': self.create_publisher(Vector3Stamped, dji.TOPIC_VELOCITY, reliable),
            'attitude': self.create_publisher(QuaternionStamped, dji.TOPIC_ATTITUDE, reliable),
            'imu': self.create_publisher(Imu, dji.TOPIC_IMU, reliable),
            'status': self.create_publisher(UInt8, dji.TOPIC_FLIGHT_STATUS, reliable),
            'reference': self.create_publisher(MultiDOFJointTrajectory, dji.TOPIC_REFERENCE,
                                               reliable),
        }
        self.joys = []
        self.create_subscription(Joy, dji.TOPIC_SETPOINT,
                                 lambda msg: self.joys.append(list(msg.axes)), reliable)
        self.t = 0.0

    def publish(self, position, velocity, quaternion, rates, status, offset):
        stamp = self.t + offset
        stamp = conversions.seconds_to_stamp(stamp) if math.isfinite(stamp) and stamp >= 0 \
            else conversions.seconds_to_stamp(self.t)
        position_msg = PointStamped()
        position_msg.header.stamp = stamp
        position_msg.point.x, position_msg.point.y, position_msg.point.z = position
        velocity_msg = Vector3Stamped()
        velocity_msg.header.stamp = stamp
        velocity_msg.vector.x, velocity_msg.vector.y, velocity_msg.vector.z = velocity
        attitude_msg = QuaternionStamped(quaternion=Quaternion(
            x=quaternion[0], y=quaternion[1], z=quaternion[2], w=quaternion[3]))
        attitude_msg.header.stamp = stamp
        imu_msg = Imu()
        imu_msg.header.stamp = stamp
        (imu_msg.angular_velocity.x, imu_msg.angular_velocity.y,
         imu_msg.angular_velocity.z) = rates
        for name, msg in (('position', position_msg), ('velocity', velocity_msg),
                          ('attitude', attitude_msg), ('imu', imu_msg),
                          ('status', UInt8(data=status))):
            self.pubs[name].publish(msg)
        self.pubs['reference'].publish(conversions.reference_to_msg(
            Hover((0.0, 0.0, 2.0), 0.0).sample(self.t), self.t))

    def tick(self):
        self.t += PERIOD
        self.clock_pub.publish(Clock(clock=conversions.seconds_to_stamp(self.t)))


_VALID = st.floats(-3.0, 3.0)
_FIELDS = ('position', 'velocity', 'attitude', 'imu', 'status', 'stamp')


def test_arbitrary_state_messages_never_give_an_invalid_setpoint(ros_context):
    controller = ControllerNode(context=ros_context, parameter_overrides=[
        Parameter('use_sim_time', value=True), Parameter('auto_enable', value=True)])
    source = StateSource(ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(controller)
    executor.add_node(source)
    assert _spin_until(executor, lambda: controller.count_publishers(dji.TOPIC_REFERENCE) >= 1
                       and source.count_subscribers(dji.TOPIC_LOCAL_POSITION) >= 1)

    # Each tick's messages are valid except the fields drawn as corrupted, which get arbitrary
    # values (NaN, inf, huge, zero quaternion, any status, stamps off or in the future).
    @settings(max_examples=80, deadline=None, derandomize=True,
              suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(corrupted=st.sets(st.sampled_from(_FIELDS), max_size=3),
           valid=st.tuples(*[_VALID] * 9), wild=st.tuples(*[_ANY] * 10),
           status=st.integers(0, 255), offset=_STAMP_OFFSET)
    def check(corrupted, valid, wild, status, offset):
        position, velocity, rates = valid[0:3], valid[3:6], valid[6:9]
        quaternion = (0.0, 0.0, math.sin(0.5 * valid[0]), math.cos(0.5 * valid[0]))
        if 'position' in corrupted:
            position = wild[0:3]
        if 'velocity' in corrupted:
            velocity = wild[3:6]
        if 'attitude' in corrupted:
            quaternion = wild[6:10]
        if 'imu' in corrupted:
            rates = wild[0:3]
        count = len(source.joys)
        source.publish(position, velocity, quaternion, rates,
                       status if 'status' in corrupted else dji.STATUS_IN_AIR,
                       offset if 'stamp' in corrupted else 0.0)
        _spin_until(executor, lambda: False, timeout=0.003)
        source.tick()
        _spin_until(executor, lambda: len(source.joys) > count, timeout=0.05)
        for axes in source.joys[count:]:
            setpoint = dji.Setpoint.from_axes(axes)  # raises on a non-finite axis or bad flag
            assert len(axes) == dji.AXES_COUNT
            if not setpoint.is_brake:
                assert setpoint.flag == dji.DEFAULT_FLAG
                assert THRUST_RANGE[0] <= setpoint.z <= THRUST_RANGE[1]
                tilt = math.degrees(math.acos(math.cos(setpoint.roll) * math.cos(setpoint.pitch)))
                assert tilt <= TILT_LIMIT_DEG + 1e-3

    check()
    kinds = [dji.Setpoint.from_axes(axes).is_brake for axes in source.joys]
    assert any(kinds) and not all(kinds)  # it both flew and braked over the examples
    assert controller.supervisor.failsafe_activations > 0
    controller.destroy_node()
    source.destroy_node()
