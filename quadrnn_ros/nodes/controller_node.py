"""Controller node 'controller': the position law with its RNN observer, in the dji_sdk layout.

Thin glue around :class:`~quadrnn_ros.control.supervisor.OffboardSupervisor`: subscription
callbacks store the latest measurements (ENU position and velocity, FLU -> ENU attitude, FLU body
rates, flight status) with their header stamps; a timer on the node clock (so /clock under
use_sim_time) calls the supervisor once per control period and publishes the setpoint it returns
as ``sensor_msgs/Joy`` on ``/dji_sdk/flight_control_setpoint_generic`` (stamped with the tick
time), then the tuning topics. See docs/interfaces.md for every topic, unit and parameter.

    ros2 run quadrnn_ros controller --ros-args --params-file config/controller.yaml
"""

import math
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, QuaternionStamped, Vector3Stamped
from nav_msgs.msg import Odometry
import numpy as np
from quadrnn_ros.common import dji, param_schema
from quadrnn_ros.control.supervisor import Measurements, MODE_ACTIVE, MODE_FAILSAFE, Sample
from quadrnn_ros.nodes import apply_changes, cdr, conversions, declare_specs, run_node, usage
from quadrnn_ros.nodes.controller_params import build_nominal, build_supervisor, PARAMETERS, SPECS
from rcl_interfaces.msg import SetParametersResult
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, Joy
from std_msgs.msg import Float64MultiArray, UInt8
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

NODE_NAME = 'controller'
#: What the node does, one line of its ``--help``.
SUMMARY = 'The adaptive backstepping + RNN position controller on the dji_sdk topics.'
#: frame_id of the tuning topics (ENU world frame of dji_sdk's local position).
WORLD_FRAME = 'world'
#: /diagnostics publication period [s].
DIAGNOSTICS_PERIOD = 1.0
#: Period [s] of the throttled warnings about stale state or a failsafe.
WARN_PERIOD = 1.0
#: Parameters outside PARAMETERS that must not change while enabled (they would break a
#: flying vehicle: the clock source of every stamp and tick).
PROTECTED_WHILE_ENABLED = ('use_sim_time',)
#: Disagreement [s] between the newest state stamp and the node clock above which the node
#: warns (once) that the clocks differ: use_sim_time unset beside a sim, or unsynchronised.
CLOCK_MISMATCH = 1.0


def _no_events(callbacks_class):
    """Return the keyword arguments of a subscription or publisher without QoS event handlers.

    No event handlers (rclpy's default incompatible-QoS/-type loggers) except on the reference
    subscription, the one QoS a publisher can get wrong (it must be reliable): every handler is
    re-added to the wait set on every executor iteration, about 10 us each here, and the
    state-to-setpoint latency pays for them several times per tick. The sensor-data
    subscriptions accept any publisher, the reliable volatile publishers any subscriber.
    """
    return {'event_callbacks': callbacks_class(use_default_callbacks=False)}


def _vector3_stamped(values, stamp_msg):
    msg = Vector3Stamped()
    msg.header.stamp = stamp_msg
    msg.header.frame_id = WORLD_FRAME
    msg.vector = conversions.array_to_vector3(values)
    return msg


class ControllerNode(Node):
    """The 'controller' node (see the module docstring and docs/interfaces.md)."""

    def __init__(self, **kwargs):
        """Declare parameters, build the supervisor, create the interfaces."""
        super().__init__(NODE_NAME, **kwargs)
        self._declare_and_build()
        self._reset_statistics()
        self._subscribe()
        self._advertise()
        self._start()

    def _declare_and_build(self):
        """Declare the schema's parameters; build the nominal vehicle and the supervisor."""
        self._values = declare_specs(self, SPECS)
        self._nominal = build_nominal(self._values)
        self.supervisor, warning = build_supervisor(self._values, self._nominal)
        if warning is not None:
            self.get_logger().warning(warning)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)

    def _reset_statistics(self):
        """Start the measurements, the reference and the tick statistics empty."""
        self.measurements = Measurements()
        self.reference = None
        self._last_result = None
        self._ticks = 0
        self._published = 0
        # perf_counter_ns() of the newest state message, and the time [ns] from it to the
        # publication of the setpoint that used it (None until a tick has published one):
        # the latency "state message arriving -> setpoint published" inside the node.
        self._state_arrival_ns = None
        self.last_state_to_setpoint_ns = None
        self._compute_seconds = 0.0
        self._compute_max = 0.0
        self._saturated_ticks = 0
        self._last_warn = -math.inf
        self._clock_warned = False
        self.rc_mode = 'unknown'

    def _subscribe_raw(self, msg_type, topic, decode, callback):
        """Subscribe to ``topic`` serialized and decode it with ``decode`` (a conversions one).

        The dji_sdk telemetry is taken serialized and decoded by cdr.decode_* (a few
        struct reads; the middleware's conversion into a Python message cost more than the
        callback, and builds three numpy covariances per Imu). The callbacks read the same
        fields of the decoded view; a malformed message is dropped and reported under this
        node's name.
        """
        def on_raw(data):
            try:
                msg = decode(data)
            except ValueError as error:
                self.get_logger().warning(f'malformed {topic} message dropped: {error}',
                                          throttle_duration_sec=1.0)
                return
            callback(msg)
        self.create_subscription(msg_type, topic, on_raw, qos_profile_sensor_data, raw=True,
                                 **_no_events(SubscriptionEventCallbacks))

    def _subscribe(self):
        """Subscribe to the state (dji_sdk topics or odometry), status, remote and reference."""
        if self._values['use_odometry']:
            self.create_subscription(Odometry, self._values['expert.odometry_topic'],
                                     self._on_odometry, qos_profile_sensor_data,
                                     **_no_events(SubscriptionEventCallbacks))
        else:
            raw = self._subscribe_raw
            raw(PointStamped, dji.TOPIC_LOCAL_POSITION, cdr.decode_point_stamped,
                self._on_position)
            raw(Vector3Stamped, dji.TOPIC_VELOCITY, cdr.decode_vector3_stamped,
                self._on_velocity)
            raw(QuaternionStamped, dji.TOPIC_ATTITUDE, cdr.decode_quaternion_stamped,
                self._on_attitude)
            raw(Imu, dji.TOPIC_IMU, cdr.decode_imu, self._on_imu)
        # flight_status has no header: it is stamped with the node clock on arrival.
        self._subscribe_raw(UInt8, dji.TOPIC_FLIGHT_STATUS, cdr.decode_uint8,
                            self._on_flight_status)
        # GPS health (failsafe: DJI's brake needs >= 3) and the remote (its mode switch is
        # reported in /diagnostics: API control needs F).
        self._subscribe_raw(UInt8, dji.TOPIC_GPS_HEALTH, cdr.decode_uint8,
                            self._on_gps_health)
        self._subscribe_raw(Joy, dji.TOPIC_RC, cdr.decode_joy_view, self._on_rc)
        # Serialized too (a Python MultiDOFJointTrajectory is some 20 nested messages); it
        # keeps rclpy's QoS event handlers (see _no_events).
        self.create_subscription(MultiDOFJointTrajectory, dji.TOPIC_REFERENCE,
                                 self._on_raw_reference,
                                 QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE),
                                 raw=True)

    def _advertise(self):
        """Create the setpoint, tuning and diagnostics publishers and the services."""
        pub_events = _no_events(PublisherEventCallbacks)
        command_qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.setpoint_pub = self.create_publisher(Joy, dji.TOPIC_SETPOINT, command_qos,
                                                  **pub_events)
        tuning = {name: self.create_publisher(Vector3Stamped, topic, 10, **pub_events)
                  for name, topic in (('error', dji.TOPIC_POSITION_ERROR),
                                      ('estimate', dji.TOPIC_UNCERTAINTY_ESTIMATE),
                                      ('robust', dji.TOPIC_ROBUST_TERM),
                                      ('thrust', dji.TOPIC_THRUST_VECTOR))}
        self.error_pub, self.estimate_pub = tuning['error'], tuning['estimate']
        self.robust_pub, self.thrust_pub = tuning['robust'], tuning['thrust']
        self.weights_pub = self.create_publisher(Float64MultiArray, dji.TOPIC_WEIGHT_NORMS, 10,
                                                 **pub_events)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10,
                                                     **pub_events)
        self.create_service(SetBool, '~/enable', self._on_enable)
        self.create_service(Trigger, '~/reset_observer', self._on_reset_observer)

    def _start(self):
        """Start the control and diagnostics timers; enable if auto_enable; log the setup."""
        period = 1.0 / self._values['control_rate']
        self.timer = self.create_timer(period, self._on_tick)
        self.diagnostics_timer = self.create_timer(DIAGNOSTICS_PERIOD, self._on_diagnostics)
        if self._values['auto_enable']:
            self.supervisor.enable(True)
        self.get_logger().info(
            f"controller '{self._values['controller']}' at {self._values['control_rate']:g} Hz, "
            f'nominal {self._nominal.name}, flag 0x{self.supervisor.config.flag:02X}, '
            f"{'enabled' if self.supervisor.enabled else 'disabled (call ~/enable)'}")

    # -- parameters -------------------------------------------------------------------------------
    def _on_set_parameters(self, parameters):
        """Refuse out-of-range or cross-field-invalid values, and changes while enabled."""
        values = dict(self._values)
        for parameter in parameters:
            protected = parameter.name in PROTECTED_WHILE_ENABLED
            if parameter.name not in PARAMETERS and not protected:
                continue
            if self.supervisor.enabled:
                return SetParametersResult(
                    successful=False,
                    reason=f'{parameter.name}: disable the controller (~/enable false) before '
                           'changing it while it may fly')
            if not protected:
                values[parameter.name] = parameter.value
        try:
            _, warning = build_supervisor(values, self._nominal)
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        if warning is not None:
            self.get_logger().warning(warning)
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, parameters):
        """Rebuild the supervisor (and its observer) from the accepted values."""
        changed = apply_changes(self._values, parameters, PARAMETERS)
        if not changed:
            return
        self.supervisor, _ = build_supervisor(self._values, self._nominal)
        self.get_logger().info('parameters changed ({}); supervisor rebuilt'.format(
            ', '.join(p.name for p in changed)))

    # -- subscriptions ----------------------------------------------------------------------------
    def _on_position(self, msg):
        self._on_vector('position', msg.point, msg.header.stamp)

    def _on_velocity(self, msg):
        self._on_vector('velocity', msg.vector, msg.header.stamp)

    def _on_vector(self, name, vector, stamp):
        """Store the ENU ``name`` ('position' or 'velocity') measured at ``stamp``."""
        self._state_arrival_ns = time.perf_counter_ns()
        sample = Sample(conversions.vector3_to_array(vector), conversions.stamp_to_seconds(stamp))
        setattr(self.measurements, name, sample)
        self.supervisor.note_sample(name, *sample)

    def _on_attitude(self, msg):
        self._state_arrival_ns = time.perf_counter_ns()
        try:
            euler = np.array(conversions.quaternion_to_euler(msg.quaternion))
        except ValueError as error:
            euler = np.full(3, math.nan)  # the supervisor brakes on it
            self.get_logger().warning(f'attitude dropped: {error}', throttle_duration_sec=1.0)
        sample = Sample(euler, conversions.stamp_to_seconds(msg.header.stamp))
        self.measurements.euler = sample
        self.supervisor.note_sample('euler', *sample)

    def _on_imu(self, msg):
        stamp = conversions.stamp_to_seconds(msg.header.stamp)
        self.measurements.specific_force = Sample(
            conversions.vector3_to_array(msg.linear_acceleration), stamp)
        attitude = self.measurements.euler
        if attitude is None:
            return
        rates = conversions.angular_velocity_to_euler_rates(msg.angular_velocity,
                                                            attitude.value)
        self.measurements.euler_rate = Sample(rates, stamp)

    def _on_odometry(self, msg):
        self._state_arrival_ns = time.perf_counter_ns()
        stamp = conversions.stamp_to_seconds(msg.header.stamp)
        try:
            position, velocity, euler, euler_rate = conversions.odometry_to_state(msg)
        except ValueError as error:
            position = velocity = euler = euler_rate = np.full(3, math.nan)
            self.get_logger().warning(f'odometry dropped: {error}', throttle_duration_sec=1.0)
        for name, value in (('position', position), ('velocity', velocity), ('euler', euler)):
            self.supervisor.note_sample(name, value, stamp)
        self.measurements.position = Sample(position, stamp)
        self.measurements.velocity = Sample(velocity, stamp)
        self.measurements.euler = Sample(euler, stamp)
        self.measurements.euler_rate = Sample(euler_rate, stamp)

    def _on_flight_status(self, msg):
        self.measurements.flight_status = Sample(int(msg.data), self._now())

    def _on_gps_health(self, msg):
        self.measurements.gps_health = Sample(int(msg.data), self._now())

    def _on_rc(self, msg):
        axes = msg.axes
        self.rc_mode = (dji.rc_mode_name(axes[dji.RC_AXIS_MODE])
                        if len(axes) > dji.RC_AXIS_MODE else 'unknown')

    def _on_raw_reference(self, data):
        try:
            msg = cdr.decode_reference(data)
        except ValueError as error:
            self.get_logger().warning(f'malformed {dji.TOPIC_REFERENCE} message dropped: '
                                      f'{error}', throttle_duration_sec=1.0)
            return
        self._on_reference(msg)

    def _on_reference(self, msg):
        try:
            self.reference = Sample(*conversions.msg_to_reference(msg))
        except ValueError as error:
            self.get_logger().warning(f'reference dropped: {error}', throttle_duration_sec=1.0)

    # -- services ---------------------------------------------------------------------------------
    def _on_enable(self, request, response):
        was = self.supervisor.enabled
        response.success, response.message = self.supervisor.request_enable(request.data,
                                                                            self._now())
        if not response.success:
            self.get_logger().warning(f'~/enable {bool(request.data)} {response.message}',
                                      throttle_duration_sec=1.0)
        elif self.supervisor.enabled != was:
            self.get_logger().info(f'controller {response.message}')
        return response

    def _on_reset_observer(self, request, response):
        response.success, response.message = self.supervisor.request_reset(self._now())
        if not response.success:
            self.get_logger().warning(f'~/reset_observer {response.message}',
                                      throttle_duration_sec=1.0)
        return response

    # -- the control tick -------------------------------------------------------------------------
    def _now(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_tick(self):
        if not self.context.ok():
            return  # shutting down: publishers are no longer valid
        now = self.get_clock().now()
        t = now.nanoseconds * 1e-9
        if not self._clock_warned:
            self._check_clock(t)
        start = time.perf_counter()
        result = self.supervisor.step(t, self.measurements, self.reference)
        if result.setpoint is not None:
            self.setpoint_pub.publish(self._setpoint_bytes(now, result.setpoint))
            self._published += 1
            if self._state_arrival_ns is not None:
                self.last_state_to_setpoint_ns = time.perf_counter_ns() - self._state_arrival_ns
        self._state_arrival_ns = None
        elapsed = time.perf_counter() - start
        self._ticks += 1
        self._compute_seconds += elapsed
        self._compute_max = max(self._compute_max, elapsed)
        self._last_result = result
        diag = result.diagnostics
        if diag.mode == MODE_ACTIVE:
            self._saturated_ticks += int(diag.saturated)
            self._publish_tuning(diag, now)
        elif diag.mode == MODE_FAILSAFE:
            self._warn(f'failsafe (brake): {diag.reason}')
        if diag.reference_rejected:
            self.get_logger().warning(f'reference dropped: {diag.reference_rejected}',
                                      throttle_duration_sec=1.0)
        if diag.geofence:
            self.get_logger().warning(f'geofence: {diag.geofence}', throttle_duration_sec=1.0)
        if diag.guard:
            self.get_logger().warning(f'guard: {diag.guard}', throttle_duration_sec=1.0)

    def _check_clock(self, t):
        """Warn once when the state stamps and the node clock disagree by > CLOCK_MISMATCH."""
        sample = self.measurements.position or self.measurements.euler
        if sample is None or not math.isfinite(sample.stamp):
            return
        lag = t - sample.stamp
        if abs(lag) <= CLOCK_MISMATCH:
            return
        self._clock_warned = True
        side = 'behind' if lag > 0.0 else 'ahead of'
        clock = 'simulated time (/clock)' if self.get_parameter('use_sim_time').value \
            else 'system time'
        self.get_logger().warning(
            f'state stamps are {abs(lag):.3g} s {side} the node clock ({clock}): is '
            'use_sim_time set (true beside the sim, false on the drone), or are the clocks '
            'synchronised? Every state counts as stale and the controller only brakes.')

    @staticmethod
    def _setpoint_bytes(now, setpoint):
        """Return the setpoint Joy stamped ``now`` as CDR bytes (the message if not float32)."""
        try:
            return cdr.encode_setpoint_joy(now.nanoseconds, setpoint)
        except OverflowError:
            return conversions.setpoint_to_joy(setpoint, now.to_msg())  # rclpy's own refusal

    def _publish_tuning(self, diag, now):
        # A tuning message nobody subscribes to is neither built nor serialized (four of the
        # six messages of a tick in a SIL run; a late subscriber gets the next tick's).
        stamp = None
        for publisher, values in ((self.error_pub, diag.position_error),
                                  (self.estimate_pub, diag.uncertainty_estimate),
                                  (self.robust_pub, diag.robust_term),
                                  (self.thrust_pub, diag.thrust_vector)):
            if publisher.get_subscription_count() > 0:
                stamp = now.to_msg() if stamp is None else stamp
                publisher.publish(_vector3_stamped(values, stamp))
        if diag.weight_norms and self.weights_pub.get_subscription_count() > 0:
            # Serialized here: the bytes rclpy makes of the Float64MultiArray of the norms.
            self.weights_pub.publish(cdr.encode_float64_array(
                [float(diag.weight_norms[key]) for key in dji.WEIGHT_NORMS_LAYOUT],
                ','.join(dji.WEIGHT_NORMS_LAYOUT)))

    def _warn(self, text):
        now = time.monotonic()
        if now - self._last_warn >= WARN_PERIOD:
            self._last_warn = now
            self.get_logger().warning(text)

    @property
    def values(self):
        """The node's parameter values in force, {name: value} (a copy)."""
        return dict(self._values)

    @property
    def last_result(self):
        """The supervisor's StepResult of the latest tick, or None before the first."""
        return self._last_result

    # -- diagnostics ------------------------------------------------------------------------------
    def diagnostic_status(self):
        """Return the DiagnosticStatus of the controller (level by mode, key values)."""
        result = self._last_result
        mode = self.supervisor.mode if result is None else result.diagnostics.mode
        reason = 'no tick yet' if result is None else result.diagnostics.reason
        level = {MODE_ACTIVE: DiagnosticStatus.OK,
                 MODE_FAILSAFE: DiagnosticStatus.ERROR}.get(mode, DiagnosticStatus.WARN)
        values = {
            'mode': mode,
            'reason': reason,
            'controller': self._values['controller'],
            'enabled': str(self.supervisor.enabled),
            'ticks': str(self._ticks),
            'setpoints_published': str(self._published),
            'saturated_ticks': str(self._saturated_ticks),
            'failsafe_activations': str(self.supervisor.failsafe_activations),
            'nonfinite_rejected': str(self.supervisor.nonfinite_rejected),
            'compute_mean_ms': f'{1e3 * self._compute_seconds / max(self._ticks, 1):.3f}',
            'compute_max_ms': f'{1e3 * self._compute_max:.3f}',
            'rc_mode': self.rc_mode,
            'gps_health': str(self.supervisor.gps_health),
            'geofence': ('' if result is None else result.diagnostics.geofence) or 'inside',
            'guard': ('' if result is None else result.diagnostics.guard) or 'none',
            'frame_jumps': str(self.supervisor.frame_jumps),
        }
        observer = self.supervisor.observer
        if observer is not None:
            values['rnn_backend'] = observer.backend
        estimate = self.supervisor.thrust_estimate
        if estimate is not None:
            values['thrust_effectiveness'] = f'{estimate.value:.4f}'
            values['thrust_samples_used'] = str(estimate.samples_used)
            values['thrust_samples_rejected'] = str(estimate.samples_rejected)
        lag = self.supervisor.attitude_lag
        if lag is not None:
            values['attitude_lag_s'] = f'{lag.lag:.3f}'
            values['attitude_gain'] = f'{lag.gain:.3f}'
            if self.supervisor.lag_schedule:
                values['adaptation_scale'] = f'{lag.scale:.3f}'
        residual = self.supervisor.residual
        if residual is not None:
            values['residual_samples_used'] = str(residual.samples_used)
        lead = self.supervisor.reference_lead
        if lead is not None:
            values['reference_lead_s'] = f'{lead.theta[0]:.3f} {lead.theta[1]:.3f}'
        if result is not None:
            for name, age in result.diagnostics.state_ages.items():
                values[f'age_{name}_s'] = f'{age:.3f}'
            values['reference_age_s'] = f'{result.diagnostics.reference_age:.3f}'
            values['reference_source'] = result.diagnostics.reference_source
            norms = result.diagnostics.weight_norms
            if norms:
                values['weights_max_abs'] = f"{norms['max_abs']:.4f}"
        status = DiagnosticStatus(level=level, name=f'{self.get_name()}: offboard supervisor',
                                  message=f'{mode}: {reason}',
                                  hardware_id=self._values['vehicle'])
        status.values = [KeyValue(key=key, value=value) for key, value in values.items()]
        return status

    def _on_diagnostics(self):
        if not self.context.ok():
            return
        msg = DiagnosticArray(status=[self.diagnostic_status()])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(msg)


def help_text():
    """Return the node's ``--help`` text: the usage and every parameter of the schema."""
    return '\n'.join([usage(NODE_NAME, [], SUMMARY)] + param_schema.help_lines(SPECS))


def main(argv=None):
    """Run the controller node until shutdown (``ros2 run quadrnn_ros controller``)."""
    return run_node(ControllerNode, NODE_NAME, argv, help_text())


if __name__ == '__main__':
    raise SystemExit(main())
