"""What the sim node publishes: the dji_sdk telemetry, the ground truth, /clock, GPS and remote.

:class:`SimPublishers` creates the sim node's publishers (reliable, depth 10, no QoS event
handlers) and turns the autopilot's :class:`~quadrnn_ros.plant.sensors.TelemetrySample` s into
the dji_sdk messages (frames as dji_sdk 3.8 writes them), reusing one message per topic. The
ground truth goes out as nav_msgs/Odometry (REP-105: ENU pose, FLU twist), the applied wind as
Vector3Stamped (ENU) and the rotor inputs as WrenchStamped (body FLU: force.z = u1 [N], torque =
(u2, u3, u4) [N m]); ``/dji_sdk/gps_health`` and ``/dji_sdk/rc`` go out with ``/clock`` every
:data:`AUX_PERIOD` of simulated time. A message that no subscriber is matched to is not published
(not serialized; ``published`` still counts the samples offered): in a lockstep SIL run the
wind and the height. :func:`diagnostic_array` is the sim's /diagnostics entry.
"""

import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, QuaternionStamped, Vector3Stamped, WrenchStamped
from nav_msgs.msg import Odometry
from quadrnn_ros.common import dji
from quadrnn_ros.nodes import cdr, conversions
from quadrnn_ros.plant import sensors
from rclpy.event_handler import PublisherEventCallbacks
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, Joy
from std_msgs.msg import Float32, UInt8

#: geometry_msgs/WrenchStamped of the inputs the rotors produced (see the module docstring).
TOPIC_SIM_INPUTS = '/quadrnn/sim/inputs'
#: Frame ids as dji_sdk 3.8 writes them: 'body_FLU' on attitude and imu, '/local' on
#: local_position (the ENU frame at the local reference), 'ground_ENU' on velocity.
FRAME_BODY = 'body_FLU'
FRAME_GROUND = '/local'
FRAME_VELOCITY = 'ground_ENU'
#: Period [s] of simulated time of /dji_sdk/gps_health and /dji_sdk/rc (dji_sdk: 50 Hz).
AUX_PERIOD = 0.02

_NANO = 1_000_000_000


#: sensor_msgs/Imu's three covariances as the sim sends them (unknown: all zero).
_ZERO_COVARIANCE = (0.0,) * 9


def _nanoseconds(seconds):
    """Return float seconds (>= 0) as whole nanoseconds, as :func:`set_stamp` rounds them."""
    return int(round(seconds * _NANO))


def _floats(values):
    """Return the values of a sequence (list, tuple, numpy array) as Python floats."""
    return [float(value) for value in values]


def set_stamp(stamp, seconds):
    """Write float seconds (>= 0) into a builtin_interfaces/Time in place."""
    nanoseconds = int(round(seconds * _NANO))
    stamp.sec = nanoseconds // _NANO
    stamp.nanosec = nanoseconds % _NANO


def diagnostic_array(sim, state, hardware_id):
    """Return the DiagnosticArray of a sim node (ERROR while another /clock publisher exists).

    ``sim``: the :class:`~quadrnn_ros.nodes.sim_node.SimNode` (its vehicle, bring-up and
    counters); ``state``: its lockstep state; ``hardware_id``: the vehicle parameter set.
    """
    stats = sim.autopilot.stats
    tasks = sim.tasks
    if sim.other_clock_publishers > 0:
        level = DiagnosticStatus.ERROR
        message = (f'{sim.other_clock_publishers} other /clock publisher(s): another '
                   'simulator on this ROS domain')
    else:
        level, message = DiagnosticStatus.OK, state
    values = {'state': state, 'sim_time_s': f'{sim.autopilot.time:.3f}',
              'other_clock_publishers': str(sim.other_clock_publishers),
              'clock_conflicts': str(sim.clock_conflicts),
              'setpoints_received': str(stats['received']),
              'setpoints_rejected': str(stats['rejected']),
              'future_setpoints': str(sim.future_setpoints),
              'setpoints_ignored': str(sim.ignored_setpoints),
              'flight_status': str(tasks.status),
              'task': str(tasks.task or ''),
              'authority': str(tasks.authority),
              'local_reference_set': str(tasks.local_ref is not None),
              'gps_health': str(tasks.gps_health),
              'rc_mode': tasks.rc_mode,
              'lockstep_timeouts': str(sim.lockstep_timeouts)}
    status = DiagnosticStatus(level=level, name=f'{sim.get_name()}: simulated M100',
                              message=message, hardware_id=hardware_id)
    status.values = [KeyValue(key=key, value=value) for key, value in values.items()]
    msg = DiagnosticArray(status=[status])
    set_stamp(msg.header.stamp, sim.autopilot.time)
    return msg


class SimPublishers:
    """The sim node's publishers and the messages they reuse.

    Args:
        node: the sim node (an rclpy Node; its context tells when publishing must stop).
        qos: the QoS profile of every topic.
        dt: physics tick [s] (the auxiliary topics go out every :data:`AUX_PERIOD`).

    Attributes:
        telemetry: {topic: publisher} of the dji_sdk telemetry (short names of
            :data:`~quadrnn_ros.plant.sensors.TELEMETRY_TOPICS`).
        clock: the /clock publisher.
        published: {topic: messages published}, the telemetry topics and the ground truth.
        clock_ns: the latest /clock published [ns].
    """

    def __init__(self, node, qos, dt):
        """Create the publishers (in the order dji_sdk's topics come first) and the messages."""
        self._node = node

        def publisher(msg_type, topic):
            # No QoS event handlers on the publishers: each would be one more waitable in
            # every executor turn (lockstep speed); subscribers report QoS mismatches.
            return node.create_publisher(
                msg_type, topic, qos,
                event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))

        self.telemetry = {
            'attitude': publisher(QuaternionStamped, dji.TOPIC_ATTITUDE),
            'imu': publisher(Imu, dji.TOPIC_IMU),
            'local_position': publisher(PointStamped, dji.TOPIC_LOCAL_POSITION),
            'velocity': publisher(Vector3Stamped, dji.TOPIC_VELOCITY),
            'height_above_takeoff': publisher(Float32, dji.TOPIC_HEIGHT),
            'flight_status': publisher(UInt8, dji.TOPIC_FLIGHT_STATUS),
        }
        self._truth_pub = publisher(Odometry, dji.TOPIC_SIM_GROUND_TRUTH)
        self._wind_pub = publisher(Vector3Stamped, dji.TOPIC_SIM_WIND)
        self._inputs_pub = publisher(WrenchStamped, TOPIC_SIM_INPUTS)
        self.clock = publisher(Clock, '/clock')
        self._gps_pub = publisher(UInt8, dji.TOPIC_GPS_HEALTH)
        self._rc_pub = publisher(Joy, dji.TOPIC_RC)
        self._rc_frame = 'rc'
        self._aux_period_ticks = int(round(AUX_PERIOD / dt))
        self._next_aux_tick = 0
        # The telemetry, /clock, GPS health, the remote, the wind, the inputs and the ground
        # truth are serialized here (CDR by struct) and published as bytes:
        # cdr.StampedEncoder and friends.
        self._encoder = {
            'attitude': cdr.StampedEncoder(FRAME_BODY, '4d'),
            'imu': cdr.StampedEncoder(FRAME_BODY, '4d9d3d9d3d9d'),
            'local_position': cdr.StampedEncoder(FRAME_GROUND, '3d'),
            'velocity': cdr.StampedEncoder(FRAME_VELOCITY, '3d'),
            'wind': cdr.StampedEncoder(FRAME_GROUND, '3d'),
            'inputs': cdr.StampedEncoder(FRAME_BODY, '6d'),  # force, torque
        }
        # The ground truth: the bytes rclpy makes of conversions.state_to_odometry.
        self._odometry = cdr.OdometryEncoder(FRAME_GROUND, FRAME_BODY)
        self.published = dict.fromkeys(sensors.TELEMETRY_TOPICS + (sensors.GROUND_TRUTH,), 0)
        self.clock_ns = 0

    def publish_clock(self, autopilot, tasks):
        """Publish /clock at the autopilot's time, with GPS health and the remote when due."""
        if not self._node.context.ok():
            return  # shutting down: publishers are no longer valid
        nanoseconds = _nanoseconds(autopilot.time)
        if autopilot.tick >= self._next_aux_tick:
            self._next_aux_tick = autopilot.tick + self._aux_period_ticks
            self._gps_pub.publish(cdr.encode_uint8(int(tasks.gps_health)))
            self._rc_pub.publish(cdr.encode_joy(nanoseconds, self._rc_frame, tasks.rc_axes()))
        self.clock_ns = nanoseconds
        self.clock.publish(cdr.encode_clock(nanoseconds))

    def publish(self, samples, use_arrival, tasks):
        """Turn telemetry samples into dji_sdk messages and publish them.

        ``use_arrival``: stamp with the arrival time (else the sample time); ``tasks``: the
        :class:`~quadrnn_ros.plant.flight_tasks.FlightTasks` (local position reference).
        """
        if not self._node.context.ok():
            return
        for sample in samples:
            topic, data = sample.topic, sample.data
            stamp = sample.arrival_time if use_arrival else sample.sample_time
            if topic == sensors.GROUND_TRUTH:
                self.published[topic] += 1
                self._publish_truth(sample.sample_time, data)
                continue
            if topic == 'local_position':
                local = tasks.local_position(data['position'])
                if local is None:
                    continue  # dji_sdk publishes it only after set_local_pos_ref
            self.published[topic] += 1
            publisher = self.telemetry[topic]
            if publisher.get_subscription_count() == 0:
                continue
            if topic == 'attitude':
                msg = self._encoder[topic].encode(_nanoseconds(stamp), *_floats(
                    data['quaternion']))
            elif topic == 'imu':
                msg = self._encoder[topic].encode(
                    _nanoseconds(stamp), *_floats(data['quaternion']), *_ZERO_COVARIANCE,
                    *_floats(data['angular_velocity']), *_ZERO_COVARIANCE,
                    *_floats(data['linear_acceleration']), *_ZERO_COVARIANCE)
            elif topic == 'local_position':
                msg = self._encoder[topic].encode(_nanoseconds(stamp), *_floats(local))
            elif topic == 'velocity':
                msg = self._encoder[topic].encode(_nanoseconds(stamp), *_floats(
                    data['velocity']))
            elif topic == 'height_above_takeoff':
                msg = cdr.encode_float32(float(data['height'][0]))
            else:
                msg = cdr.encode_uint8(int(data['status'][0]))
            publisher.publish(msg)

    def _publish_truth(self, stamp, data):
        euler = data['euler']
        if not all(math.isfinite(v) for v in data['position'] + euler):
            return
        if self._truth_pub.get_subscription_count() > 0:
            self._truth_pub.publish(self._odometry.encode(
                _nanoseconds(stamp), conversions.odometry_values(
                    data['position'], data['velocity'], euler, data['euler_rate'])))
        if self._wind_pub.get_subscription_count() > 0:
            self._wind_pub.publish(self._encoder['wind'].encode(
                _nanoseconds(stamp), *_floats(data['wind'])))
        if self._inputs_pub.get_subscription_count() > 0:
            u1, u2, u3, u4 = _floats(data['inputs'])
            self._inputs_pub.publish(self._encoder['inputs'].encode(
                _nanoseconds(stamp), 0.0, 0.0, u1, u2, u3, u4))
