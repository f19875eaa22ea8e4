"""The bridge node ('bridge'): DJI's ROS 1 ``dji_sdk`` on the Jazzy side, over rosbridge.

DJI's Onboard-SDK-ROS 3.8.1 for the Matrice 100 runs on ROS 1 only. On the Manifold run
``dji_sdk`` and ``rosbridge_server`` (rosbridge v2 protocol: JSON over a websocket, port 9090);
this node connects to it with ``roslibpy`` and makes the drone look, to the controller, exactly
like the sim node (same topic names, types and QoS: reliable, depth 10):

* **Telemetry in**: ``/dji_sdk/attitude``, ``imu``, ``velocity``, ``local_position``,
  ``height_above_takeoff``, ``flight_status``, ``gps_health`` and ``rc`` are subscribed over
  rosbridge (per-topic ``throttle_rate.<key>`` [ms] and ``queue_length.<key>``) and republished
  under the same names with common_interfaces types. Header stamps are moved from the
  Manifold's clock into this machine's (``stamp + clock offset``, see below), or replaced by the
  arrival time (``stamp_source: arrival``). Frames are carried unchanged (dji_sdk: ENU world,
  FLU body). A message that does not parse (not JSON, no op, unknown topic, missing field,
  wrong type, out of range, oversized, bad fragment) is dropped and counted per kind; each kind
  is logged at most once per ``log_period``.
* **Setpoints out**: ``/dji_sdk/flight_control_setpoint_generic`` (sensor_msgs/Joy, axes
  ``[x, y, z, yaw, flag]``) is validated with :meth:`quadrnn_ros.common.dji.Setpoint.from_axes`
  (5 finite axes, a supported flag) and published to ROS 1; nothing non-finite is forwarded.
  Watchdog: while control authority is held (obtained through this node) and the controller
  had been sending setpoints, ``setpoint_timeout`` seconds without a valid one make the node
  send DJI's brake setpoint (axes ``[0, 0, 0, 0, 0x49]``: zero ground velocity and yaw rate) at
  ``brake_rate`` until setpoints come back, or a land / go-home / release ends it. Setpoints
  are never queued across a link loss.
* **Bring-up services** (each answers DJI's result and a readable message; an unreachable
  link or no answer within ``service_timeout`` gives success false):
  ``/bridge/obtain_authority`` (std_srvs/SetBool; true obtains, false releases;
  ``/dji_sdk/sdk_control_authority``), ``/bridge/set_local_pos_ref`` (Trigger), and
  ``/bridge/takeoff``, ``/bridge/land``, ``/bridge/go_home`` (Trigger;
  ``/dji_sdk/drone_task_control`` task 4, 6, 1). The same services are also offered under the
  names the sim node uses (:mod:`quadrnn_ros.common.dji`: ``/dji_sdk/sdk_control_authority``,
  ``/dji_sdk/set_local_pos_ref``, ``/dji_sdk/drone_task_control/takeoff``, ``/land``,
  ``/go_home``), so a user or a script sees one interface on the sim and on the drone.
* **Time**: every ``time_sync_period`` seconds ``/rosapi/get_time`` is called; the offset
  ``local - Manifold`` and the round trip are estimated NTP-style
  (:class:`quadrnn_ros.common.rosbridge.ClockSync`). Telemetry is held back until the first
  estimate (``stamp_source: manifold``).
* **Link**: roslibpy reconnects with exponential back-off (``reconnect_initial_delay`` doubling
  up to ``reconnect_max_delay``); a link silent for ``link_timeout`` is dropped and reconnected.
  While it is down the controller's state goes stale and the controller brakes by itself.
* **/diagnostics** (diagnostic_msgs, every ``diagnostics_period``): link state, connects and
  losses, clock offset, round trip and one-way latency, per-topic message rates, drops per kind,
  setpoints forwarded / rejected, watchdog brakes, authority.

    ros2 run quadrnn_ros bridge --ros-args -p host:=192.168.1.10 -p port:=9090

roslibpy runs its Twisted reactor on a thread of its own: telemetry is converted and published
from that thread; setpoints, timers and services run on the executor (a MultiThreadedExecutor,
so a service waiting for dji_sdk never stalls the watchdog). The parameter table and its checks
are :mod:`quadrnn_ros.nodes.bridge_params`, the roslibpy connection
:mod:`quadrnn_ros.nodes.bridge_link`.
"""

import functools
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, QuaternionStamped, Vector3Stamped
from quadrnn_ros.common import dji, rosbridge
from quadrnn_ros.common.rosbridge import MessageError
from quadrnn_ros.nodes import declare_parameters, run_node, table_usage
from quadrnn_ros.nodes.bridge_link import RosbridgeLink, stop_reactor
from quadrnn_ros.nodes.bridge_params import (  # noqa: F401 - the schema, re-exported
    check_values, PARAMETERS, SERVICES_HELP, STAMP_SOURCES)
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, Joy
from std_msgs.msg import Float32, UInt8
from std_srvs.srv import SetBool, Trigger

NODE_NAME = 'bridge'

_MSG_CLASSES = {
    rosbridge.QUATERNION_STAMPED: QuaternionStamped, rosbridge.IMU: Imu,
    rosbridge.VECTOR3_STAMPED: Vector3Stamped, rosbridge.POINT_STAMPED: PointStamped,
    rosbridge.FLOAT32: Float32, rosbridge.UINT8: UInt8, rosbridge.JOY: Joy,
}


def _stamp(header, stamp_ns):
    sec, nanosec = rosbridge.ns_to_ros2_time(stamp_ns)
    header.stamp.sec, header.stamp.nanosec = sec, nanosec


def _vector(target, values):
    target.x, target.y, target.z = values


def _quaternion(target, values):
    target.x, target.y, target.z, target.w = values


def fill_message(ros_type, fields):
    """Return the ROS 2 message of ``ros_type`` built from rosbridge.telemetry_from_json fields."""
    msg = _MSG_CLASSES[ros_type]()
    if ros_type in (rosbridge.FLOAT32, rosbridge.UINT8):
        msg.data = fields['data']
        return msg
    _stamp(msg.header, fields['stamp_ns'])
    msg.header.frame_id = fields['frame_id']
    if ros_type == rosbridge.QUATERNION_STAMPED:
        _quaternion(msg.quaternion, fields['quaternion'])
    elif ros_type == rosbridge.IMU:
        _quaternion(msg.orientation, fields['orientation'])
        _vector(msg.angular_velocity, fields['angular_velocity'])
        _vector(msg.linear_acceleration, fields['linear_acceleration'])
        msg.orientation_covariance = list(fields['orientation_covariance'])
        msg.angular_velocity_covariance = list(fields['angular_velocity_covariance'])
        msg.linear_acceleration_covariance = list(fields['linear_acceleration_covariance'])
    elif ros_type == rosbridge.VECTOR3_STAMPED:
        _vector(msg.vector, fields['vector'])
    elif ros_type == rosbridge.POINT_STAMPED:
        _vector(msg.point, fields['point'])
    else:
        msg.axes = list(fields['axes'])
        msg.buttons = list(fields['buttons'])
    return msg


class BridgeNode(Node):
    """The 'bridge' node (see the module docstring and docs/deployment.md)."""

    def __init__(self, node_name=NODE_NAME, **kwargs):
        """Declare and check the parameters, create the ROS 2 side, start connecting.

        Raises:
            ValueError: an invalid parameter value (the reason is given).
        """
        super().__init__(node_name, **kwargs)
        values = declare_parameters(self, PARAMETERS)
        if self.get_parameter('use_sim_time').value:
            raise ValueError('the bridge stamps telemetry in wall-clock ROS time: '
                             'use_sim_time must be false')
        check_values(values)
        self._values = values

        self._lock = threading.Lock()
        self._sync = rosbridge.ClockSync(values['time_sync_window'])
        self._drops = rosbridge.DropLog(values['log_period'])
        self._reassembler = rosbridge.Reassembler(values['max_message_bytes'])
        self.received = {entry.key: 0 for entry in rosbridge.TELEMETRY}
        self._received_at_diag = dict(self.received)
        self._diag_time = time.monotonic()
        self.status_messages = {}
        self.setpoints_forwarded = 0
        self.setpoints_rejected = 0
        self.brakes_sent = 0
        self.brake_silence_s = None  # s without a valid setpoint when the latest braking began
        self.authority_held = False
        self._controller_active = False
        self._braking = False
        self._last_valid_setpoint = -float('inf')
        self._link = RosbridgeLink(values, self._lock, self.get_logger(), self._intake,
                                   self._on_time_sync)
        self._seq = 0

        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self._pubs = {entry.topic: self.create_publisher(_MSG_CLASSES[entry.ros_type],
                                                         entry.topic, qos)
                      for entry in rosbridge.TELEMETRY}
        self.create_subscription(Joy, dji.TOPIC_SETPOINT, self._on_setpoint, qos)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        services = MutuallyExclusiveCallbackGroup()
        for name in ('~/obtain_authority', dji.SERVICE_AUTHORITY):
            self.create_service(SetBool, name, self._on_authority, callback_group=services)
        for name in ('~/set_local_pos_ref', dji.SERVICE_LOCAL_POS_REF):
            self.create_service(Trigger, name, self._on_local_pos_ref, callback_group=services)
        for name, shared, task in (
                ('takeoff', dji.SERVICE_TAKEOFF, rosbridge.TASK_TAKEOFF),
                ('land', dji.SERVICE_LAND, rosbridge.TASK_LAND),
                ('go_home', dji.SERVICE_GO_HOME, rosbridge.TASK_GO_HOME)):
            for service in ('~/' + name, shared):
                self.create_service(Trigger, service, self._task_handler(task),
                                    callback_group=services)
        self.create_timer(1.0 / values['brake_rate'], self._on_watchdog)
        self.create_timer(values['time_sync_period'], self._on_time_sync)
        self.create_timer(min(0.1, values['link_timeout'] / 2.0), self._link.check)
        self.create_timer(values['diagnostics_period'], self._on_diagnostics)
        self._link.connect()
        self.get_logger().info(f"bridge to rosbridge at {values['host']}:{values['port']}, "
                               f"stamps {values['stamp_source']}")

    # -- link -----------------------------------------------------------------------------------
    @property
    def link_up(self):
        """True while a rosbridge connection is open."""
        return self._link.proto is not None

    connects = property(lambda self: self._link.connects,
                        doc='Connections to rosbridge taken so far.')
    link_losses = property(lambda self: self._link.losses,
                           doc='Connections to rosbridge lost after they were taken.')

    @property
    def clock_offset_ns(self):
        """Estimated offset local - Manifold clock [ns], or None before the first sample."""
        with self._lock:
            return self._sync.offset_ns

    @property
    def drops(self):
        """Dropped incoming messages per kind (a copy)."""
        with self._lock:
            return dict(self._drops.counts)

    def _now_ns(self):
        return self.get_clock().now().nanoseconds

    def _drop(self, kind, text):
        with self._lock:
            log = self._drops.note(kind, time.monotonic())
        if log:
            self.get_logger().warning(f'dropped a rosbridge message ({kind}): {text}')

    # -- incoming ---------------------------------------------------------------------------------
    def _intake(self, payload, proto, original, depth=0):
        """Reactor thread: one websocket message from rosbridge."""
        if self._link.closing or not self.context.ok():
            return  # shutting down (Ctrl-C shuts the context down before the node is destroyed)
        self._link.last_rx = time.monotonic()
        try:
            message = rosbridge.parse_incoming(payload, self._values['max_message_bytes'])
            op = message['op']
            if op == 'publish':
                self._on_publish(message)
            elif op == 'fragment' and depth == 0:
                with self._lock:
                    text = self._reassembler.add(message)
                if text is not None:
                    self._intake(text, proto, original, depth + 1)
            elif op == 'service_response':
                original(payload if isinstance(payload, bytes) else payload.encode('utf-8'))
            elif op == 'status':
                level = str(message.get('level', 'none'))
                with self._lock:
                    self.status_messages[level] = self.status_messages.get(level, 0) + 1
                    log = self._drops.note('status_' + level, time.monotonic())
                if log:
                    self.get_logger().warning(f"rosbridge status {level}: {message.get('msg')}")
            else:
                raise MessageError('op', f'unexpected op {op!r}')
        except MessageError as error:
            self._drop(error.kind, str(error))
        except Exception as error:  # noqa: BLE001 - nothing from the link may stop the bridge
            self._drop('other', repr(error))

    def _on_publish(self, message):
        topic = message.get('topic')
        entry = rosbridge.TELEMETRY_BY_TOPIC.get(topic) if isinstance(topic, str) else None
        if entry is None:
            raise MessageError('topic', f'not a subscribed topic: {topic!r}')
        arrival = self._values['stamp_source'] == 'arrival'
        with self._lock:
            offset = self._sync.offset_ns
        if not arrival and offset is None:
            raise MessageError('unsynced', 'no clock offset yet: telemetry held back')
        fields = rosbridge.telemetry_from_json(entry.ros_type, message.get('msg'),
                                               None if arrival else offset)
        if arrival and 'stamp_ns' in fields:
            fields['stamp_ns'] = self._now_ns()
        self._pubs[entry.topic].publish(fill_message(entry.ros_type, fields))
        with self._lock:
            self.received[entry.key] += 1
        if entry.key == 'flight_status':
            self.flight_status = fields['data']   # set_local_pos_ref is refused unless 1

    # -- clock ------------------------------------------------------------------------------------
    def _on_time_sync(self):
        """Send one /rosapi/get_time call; its answer adds a clock sample."""
        proto = self._link.proto
        if proto is None:
            return
        t0 = self._now_ns()

        def callback(values):
            t3 = self._now_ns()
            try:
                remote = rosbridge.time_to_ns(dict(values).get('time'), 'time')
                with self._lock:
                    self._sync.add(t0, remote, t3)
            except (MessageError, TypeError, ValueError) as error:
                self._drop('time', f'/rosapi/get_time answer unusable: {error}')

        def errback(values):
            self._drop('time', f'/rosapi/get_time failed: {values}')

        self._link.call(proto, rosbridge.SERVICE_GET_TIME, {}, callback, errback)

    # -- setpoints --------------------------------------------------------------------------------
    def _remote_stamp_ns(self, stamp_ns):
        with self._lock:
            offset = self._sync.offset_ns
        stamp_ns = stamp_ns or self._now_ns()
        return max(0, stamp_ns - offset) if offset is not None else stamp_ns

    def _on_setpoint(self, msg):
        """Validate a controller setpoint and forward it (never a non-finite one)."""
        stamp_ns = msg.header.stamp.sec * rosbridge.NANO + msg.header.stamp.nanosec
        try:
            body = rosbridge.setpoint_to_json(list(msg.axes), self._seq,
                                              self._remote_stamp_ns(stamp_ns))
        except ValueError as error:
            self.setpoints_rejected += 1
            self.get_logger().warning(f'setpoint not forwarded: {error}',
                                      throttle_duration_sec=self._values['log_period'])
            return
        self._last_valid_setpoint = time.monotonic()
        if self.authority_held:
            self._controller_active = True
        if self._send_setpoint(body):
            self.setpoints_forwarded += 1

    def _send_setpoint(self, body):
        proto = self._link.proto
        if proto is None:
            return False
        self._seq += 1
        self._link.send(proto, {'op': 'publish', 'topic': dji.TOPIC_SETPOINT, 'msg': body})
        return True

    def _on_watchdog(self):
        """Brake when the controller went silent while authority is held."""
        silent = time.monotonic() - self._last_valid_setpoint > self._values['setpoint_timeout']
        if not (self.authority_held and self._controller_active and silent):
            self._braking = False
            return
        if not self._braking:
            self._braking = True
            self.brake_silence_s = time.monotonic() - self._last_valid_setpoint
            self.get_logger().warning(
                f"no valid setpoint for {self._values['setpoint_timeout']} s with authority "
                'held: sending the brake setpoint')
        body = rosbridge.setpoint_to_json(dji.Setpoint.brake().to_axes(), self._seq,
                                          self._remote_stamp_ns(0))
        if self._send_setpoint(body):
            self.brakes_sent += 1

    # -- services ---------------------------------------------------------------------------------
    def call_dji(self, service, args, what):
        """Call a dji_sdk service over rosbridge and wait; return ``(success, message)``."""
        proto = self._link.proto
        if proto is None:
            return False, f'{what}: the rosbridge link is down'
        done = threading.Event()
        box = {}

        def callback(values):
            box['values'] = values
            done.set()

        def errback(values):
            box['error'] = values
            done.set()

        self._link.call(proto, service, args, callback, errback)
        timeout = self._values['service_timeout']
        if not done.wait(timeout):
            return False, f'{what}: no answer from {service} within {timeout} s'
        if 'error' in box:
            return False, f"{what}: {service} failed: {box['error']}"
        try:
            return rosbridge.describe_response(what, dict(box['values']))
        except (MessageError, TypeError, ValueError) as error:
            return False, str(error)

    def _on_authority(self, request, response):
        enable = bool(request.data)
        what = 'obtain control authority' if enable else 'release control authority'
        ok, text = self.call_dji(rosbridge.SERVICE_AUTHORITY,
                                 rosbridge.authority_request(enable), what)
        if ok:
            self.authority_held = enable
            self._controller_active = False
        response.success, response.message = ok, text
        self.get_logger().info(text)
        return response

    def _on_local_pos_ref(self, request, response):
        status = getattr(self, 'flight_status', None)
        if status != dji.STATUS_ON_GROUND:
            # dji_sdk moves the local origin in flight too: the controller would fly its
            # reference offset by the move (a climb of the height flown).
            name = dji.FLIGHT_STATUS_NAMES.get(status, 'unknown')
            response.success = False
            response.message = (f'refused: flight status {status} ({name}); set_local_pos_ref '
                                'moves the local origin, only on the ground (status 1)')
            self.get_logger().warning(response.message)
            return response
        ok, text = self.call_dji(rosbridge.SERVICE_LOCAL_POS_REF, {},
                                 'set the local position reference')
        if not ok:
            text += ' (dji_sdk needs GPS health > 3)'
        response.success, response.message = ok, text
        self.get_logger().info(text)
        return response

    def _task_handler(self, task):
        def handler(request, response):
            ok, text = self.call_dji(rosbridge.SERVICE_TASK, rosbridge.task_request(task),
                                     rosbridge.TASK_NAMES[task])
            if ok:
                # The task flies now: the watchdog must not override it with brakes.
                self._controller_active = False
            response.success, response.message = ok, text
            self.get_logger().info(text)
            return response
        return handler

    # -- diagnostics ------------------------------------------------------------------------------
    def diagnostic_status(self):
        """Return the DiagnosticStatus of the link (level by link and clock state)."""
        now = time.monotonic()
        with self._lock:
            elapsed = max(now - self._diag_time, 1e-9)
            rates = {key: (count - self._received_at_diag[key]) / elapsed
                     for key, count in self.received.items()}
            self._received_at_diag = dict(self.received)
            self._diag_time = now
            offset, rtt = self._sync.offset_ns, self._sync.rtt_ns
            latest_rtt = self._sync.latest_rtt_ns
            drops = dict(self._drops.counts)
            state = self._link.state
            samples = self._sync.count
            silence = now - self._link.last_rx
        if state != 'up':
            level, text = DiagnosticStatus.ERROR, f'link {state}'
        elif offset is None and self._values['stamp_source'] == 'manifold':
            level, text = DiagnosticStatus.WARN, 'link up, clock not synchronised yet'
        else:
            level, text = DiagnosticStatus.OK, 'link up'
        values = {
            'url': f"ws://{self._values['host']}:{self._values['port']}",
            'link': state, 'connects': str(self.connects), 'link_losses': str(self.link_losses),
            'silence_s': f'{silence:.3f}', 'stamp_source': self._values['stamp_source'],
            'clock_offset_s': 'unknown' if offset is None else f'{offset * 1e-9:.6f}',
            'round_trip_s': 'unknown' if rtt is None else f'{rtt * 1e-9:.6f}',
            'latest_round_trip_s': 'unknown' if latest_rtt is None else f'{latest_rtt * 1e-9:.6f}',
            'one_way_latency_s': 'unknown' if rtt is None else f'{rtt * 0.5e-9:.6f}',
            'clock_samples': str(samples),
            'setpoints_forwarded': str(self.setpoints_forwarded),
            'setpoints_rejected': str(self.setpoints_rejected),
            'watchdog_brakes': str(self.brakes_sent),
            'brake_after_silence_s': ('none' if self.brake_silence_s is None
                                      else f'{self.brake_silence_s:.3f}'),
            'authority_held': str(self.authority_held),
            'drops_total': str(sum(drops.values())),
        }
        for key, rate in rates.items():
            values[f'rate_{key}_hz'] = f'{rate:.1f}'
        for kind, count in sorted(drops.items()):
            values[f'drops_{kind}'] = str(count)
        status = DiagnosticStatus(level=level, name=f'{self.get_name()}: rosbridge link',
                                  message=text, hardware_id=values['url'])
        status.values = [KeyValue(key=key, value=value) for key, value in values.items()]
        return status

    def _on_diagnostics(self):
        msg = DiagnosticArray(status=[self.diagnostic_status()])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(msg)

    def destroy_node(self):
        """Stop reconnecting, close the link, then destroy the node."""
        link = getattr(self, '_link', None)
        if link is not None:
            link.close()
        return super().destroy_node()


def help_text():
    """Return the ``--help`` text: usage, every parameter with its default, the services."""
    text = table_usage(NODE_NAME, PARAMETERS,
                       "Carry the M100's dji_sdk 3.8.1 telemetry, setpoints and bring-up "
                       'services between rosbridge_server on the Manifold (ROS 1) and ROS 2, '
                       'same names.')
    return text + SERVICES_HELP


def main(argv=None):
    """Run the bridge node until shutdown (``ros2 run quadrnn_ros bridge``); return the status.

    ``argv`` is the whole command line (``sys.argv`` by default, program name first).
    """
    from rclpy.executors import MultiThreadedExecutor

    try:
        return run_node(BridgeNode, NODE_NAME, argv, help_text(),
                        functools.partial(MultiThreadedExecutor, num_threads=3))
    finally:
        stop_reactor()


if __name__ == '__main__':
    raise SystemExit(main())
