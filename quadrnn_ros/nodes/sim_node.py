"""The sim node ('sim'): a simulated DJI Matrice 100 on the dji_sdk topics, and /clock.

Thin glue around :class:`quadrnn_ros.plant.autopilot.Autopilot` and
:class:`quadrnn_ros.plant.flight_tasks.FlightTasks`: it publishes every M100 topic the
controller reads (names, types and rates of :mod:`quadrnn_ros.common.dji`), ``/clock``, the
ground truth, the wind and the applied rotor inputs, flies the setpoints of
``/dji_sdk/flight_control_setpoint_generic`` and offers dji_sdk's bring-up services under the
names the bridge offers too. It runs on wall time and owns ``/clock`` (``use_sim_time`` stays
false). In lockstep (the default) simulated time advances one control period at a time, once
the controller has answered; otherwise at ``real_time_factor`` x wall time.

Settings: :mod:`quadrnn_ros.nodes.sim_params`; publishers and messages:
:mod:`quadrnn_ros.nodes.sim_publishers`. Topics, services, lockstep and stamps:
docs/interfaces.md, 'Simulator node'.
"""

import math
import time

from diagnostic_msgs.msg import DiagnosticArray
from quadrnn_ros.common import dji
from quadrnn_ros.nodes import cdr, run_node, spec_descriptor, usage
from quadrnn_ros.nodes.sim_params import check_node_params, NODE_PARAMETERS, NODE_SPECS
from quadrnn_ros.nodes.sim_publishers import diagnostic_array, SimPublishers
from quadrnn_ros.plant import autopilot as ap_core
from quadrnn_ros.plant import presets
from quadrnn_ros.plant.autopilot_config import config_from_params
from quadrnn_ros.plant.autopilot_params import PARAMETER_SPECS, PARAMETERS
from quadrnn_ros.plant.flight_tasks import FlightTasks
from rcl_interfaces.msg import SetParametersResult
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Joy
from std_srvs.srv import SetBool, Trigger

#: Wall period [s] of the check for other /clock publishers and of /diagnostics.
CHECK_PERIOD = 1.0
#: Wall period [s] at which the error about another /clock publisher repeats while it lasts.
CLOCK_ERROR_PERIOD = 10.0
_NANO = 1_000_000_000


class SimNode(Node):
    """A simulated M100 on the dji_sdk topics (see the module docstring)."""

    def __init__(self, node_name='sim', **kwargs):
        """Declare the parameters, build the vehicle and start (lockstep or real time).

        Keyword arguments go to :class:`rclpy.node.Node` (e.g. ``context``,
        ``parameter_overrides``).

        Raises:
            ValueError: if the parameters do not make a valid vehicle (the reason is given).
        """
        super().__init__(node_name, **kwargs)
        self._declare_parameters()
        self.autopilot = ap_core.Autopilot(config_from_params(self._params))
        self.tasks = FlightTasks(self.autopilot)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._set_lockstep_grid()
        self._create_interfaces()
        self._reset_counters()
        self._create_timers()
        if self._node_params['lockstep']:
            timing = f'lockstep {self._node_params["lockstep_period"]} s'
        else:
            timing = f'real time x{self._node_params["real_time_factor"]}'
        self.get_logger().info(f'sim ready: vehicle {self._params["vehicle"]}, plant '
                               f'{self._node_params["plant"]}, attitude '
                               f'{self._params["attitude_emulation"]}, {timing}')

    def _declare_parameters(self):
        """Declare every parameter, the autopilot's with the defaults of the chosen ``plant``."""
        plant_spec = NODE_SPECS['plant']
        self.declare_parameter(plant_spec.name, plant_spec.default, spec_descriptor(plant_spec))
        defaults = presets.plant_params(self.get_parameter('plant').value)
        for spec in PARAMETERS:
            self.declare_parameter(spec.name, defaults[spec.name], spec_descriptor(spec))
        for spec in NODE_PARAMETERS:
            if spec is not plant_spec:
                self.declare_parameter(spec.name, spec.default, spec_descriptor(spec))
        if self.get_parameter('use_sim_time').value:
            raise ValueError('the sim owns /clock: use_sim_time must be false')
        self._node_params = {spec.name: self.get_parameter(spec.name).value
                             for spec in NODE_PARAMETERS}
        check_node_params(self._node_params)
        self._params = {spec.name: self.get_parameter(spec.name).value
                        for spec in PARAMETERS}

    def _set_lockstep_grid(self):
        """Check that a lockstep chunk is whole physics steps; keep its length in ticks."""
        dt = self.autopilot.dt
        period_ticks = self._node_params['lockstep_period'] / dt
        if abs(period_ticks - round(period_ticks)) > 1e-6:
            raise ValueError(f'lockstep_period ({self._node_params["lockstep_period"]} s) must '
                             f'be a whole multiple of the physics step ({dt} s)')
        self._period_ticks = int(round(period_ticks))
        self._dt_ns = int(round(dt * _NANO))

    def _create_interfaces(self):
        """Create the publishers, the bring-up services and the setpoint subscription."""
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self._publishing = SimPublishers(self, qos, self.autopilot.dt)
        self._pub = self._publishing.telemetry
        self._clock_pub = self._publishing.clock
        self.ignored_setpoints = 0
        self.create_service(SetBool, dji.SERVICE_AUTHORITY, self._on_authority)
        self.create_service(Trigger, dji.SERVICE_LOCAL_POS_REF, self._on_local_pos_ref)
        for name, service in (('takeoff', dji.SERVICE_TAKEOFF), ('land', dji.SERVICE_LAND),
                              ('go_home', dji.SERVICE_GO_HOME)):
            self.create_service(Trigger, service, self._task_handler(name))
        # Raw: the sim decodes the Joy itself, so a malformed one is dropped and reported under
        # this node's name (the middleware would print an error without it on every message).
        self._setpoint_sub = self.create_subscription(
            Joy, dji.TOPIC_SETPOINT, self._on_raw_setpoint, qos, raw=True)
        self.malformed_setpoints = 0
        self.published = self._publishing.published

    def _reset_counters(self):
        """Set the counters and the lockstep state of a sim that has not started."""
        self.lockstep_timeouts = 0
        self.unanswered_chunks = 0
        self.future_setpoints = 0        # setpoints stamped after the latest /clock (refused)
        self.other_clock_publishers = 0  # other /clock publishers at the latest check
        self.clock_conflicts = 0         # times another /clock publisher appeared
        self.wall_started = None
        self.real_time_skipped = 0.0     # simulated s given up to catch up with the wall
        self._latest_stamp_ns = -1
        self._state = 'starting'
        self._chunk_end_tick = 0
        self._wait_started = 0.0
        self._created = time.monotonic()
        self._last_clock_error = -math.inf
        self.idle = False               # lockstep, nobody answering: advancing at idle pace
        self.idle_periods = 0
        self._idle_timer = None
        self._idle_stamp_ns = -1

    def _create_timers(self):
        """Create the stepping guard condition, the mode's wall timer and /diagnostics."""
        self._continue = self.create_guard_condition(self._advance)
        if self._node_params['lockstep']:
            timeout = self._node_params['lockstep_timeout']
            self._watchdog = self.create_timer(min(0.05, max(timeout / 4.0, 0.001)),
                                               self._on_watchdog)
        else:
            self._rt_wall0 = None
            self._rt_tick0 = 0
            self._watchdog = self.create_timer(self._node_params['real_time_step'],
                                               self._on_real_time)
        self._diagnostics_pub = self.create_publisher(
            DiagnosticArray, '/diagnostics', 10,
            event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))
        self._last_check = -math.inf    # time.monotonic() of the last _on_check

    # -- parameters ------------------------------------------------------------------------------
    def _on_set_parameters(self, parameters):
        """Refuse invalid changes with a reason; apply valid ones to the running vehicle."""
        params = dict(self._params)
        node_params = dict(self._node_params)
        for parameter in parameters:
            if parameter.name == 'use_sim_time' and parameter.value:
                return SetParametersResult(
                    successful=False, reason='the sim owns /clock: use_sim_time must be false')
            if parameter.name in PARAMETER_SPECS:
                params[parameter.name] = parameter.value
            elif parameter.name in NODE_SPECS:
                node_params[parameter.name] = parameter.value
        try:
            check_node_params(node_params)
            config = config_from_params(params)
            if params != self._params:
                self.autopilot.reconfigure(config)
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        self._params, self._node_params = params, node_params
        return SetParametersResult(successful=True)

    # -- setpoints -------------------------------------------------------------------------------
    def _on_raw_setpoint(self, data):
        """Decode a serialized Joy; drop (and report, throttled) a malformed one."""
        try:
            sec, nanosec, axes = cdr.decode_joy(data)
        except ValueError as error:
            self.malformed_setpoints += 1
            self.get_logger().warn(f'malformed setpoint message dropped: {error}',
                                   throttle_duration_sec=2.0)
            return
        self._on_setpoint(sec * _NANO + nanosec, axes)

    def _on_setpoint(self, stamp_ns, axes):
        """Fly a Joy setpoint (bring-up gate, autopilot checks); release a lockstep wait.

        A setpoint stamped after the latest /clock cannot answer any state the sim published
        (a controller on another clock, or a forged stamp): it is refused, not flown, and
        logged. An accepted setpoint, or one DJI ignores (no authority, not in air, a task
        flying), counts as the controller's answer for lockstep; a rejected one does not.
        """
        clock_ns = self._publishing.clock_ns
        if stamp_ns > clock_ns:
            self.future_setpoints += 1
            self.get_logger().warn(
                f'setpoint refused: stamped {stamp_ns * 1e-9:.3f} s, after the simulated time '
                f'{clock_ns * 1e-9:.3f} s (does the controller run with use_sim_time?)',
                throttle_duration_sec=2.0)
            return
        try:
            result = self.tasks.setpoint(axes)
        except Exception as error:  # noqa: BLE001 - a message must never stop the sim
            self.get_logger().warn(f'setpoint ignored: {error!r}', throttle_duration_sec=2.0)
            return
        if result is None:
            # As DJI: not flown (no authority, not in air, a task flies). It still answers the
            # latest state, so lockstep goes on.
            self.ignored_setpoints += 1
            self.get_logger().warn(f'setpoint ignored: {self.tasks.ignore_reason}',
                                   throttle_duration_sec=2.0)
        elif not result.accepted:
            self.get_logger().warn(f'setpoint rejected, holding the last valid one: '
                                   f'{result.reason}', throttle_duration_sec=2.0)
            return
        self._latest_stamp_ns = max(self._latest_stamp_ns, stamp_ns)
        if self._state == 'waiting':
            self._try_release()

    def _try_release(self, defer=False):
        """Start the next chunk if the controller answered the state at the chunk end.

        With ``defer`` the chunk starts on the next executor turn (from the guard condition)
        instead of inside this call.
        """
        end_ns = self._chunk_end_tick * self._dt_ns
        period_ns = self._period_ticks * self._dt_ns
        if self._latest_stamp_ns >= end_ns - period_ns + self._dt_ns:
            self._start_chunk(defer)

    # -- bring-up services -----------------------------------------------------------------------
    def _on_authority(self, request, response):
        result = self.tasks.request_authority(bool(request.data))
        response.success, response.message = result.success, result.message
        self.get_logger().info(f'sdk_control_authority({bool(request.data)}): {result.message}')
        return response

    def _on_local_pos_ref(self, request, response):
        refusal = dji.local_pos_ref_refusal(self.tasks.status)
        if refusal is not None:
            response.success, response.message = False, refusal
            self.get_logger().warning(refusal)
            return response
        result = self.tasks.set_local_pos_ref()
        response.success, response.message = result.success, result.message
        self.get_logger().info(f'set_local_pos_ref: {result.message}')
        return response

    def _task_handler(self, name):
        def handler(request, response):
            result = self.tasks.call_task(name)
            response.success, response.message = result.success, result.message
            self.get_logger().info(f'drone_task_control {name}: {result.message}')
            return response
        return handler

    # -- lockstep --------------------------------------------------------------------------------
    def _on_watchdog(self):
        """Wall timer: start-up handshake and the lockstep timeout."""
        now = time.monotonic()
        if self._state == 'starting':
            if not self._node_params['autostart']:
                return
            wait = self._node_params['wait_for_controller']
            ready = (self._setpoint_sub.get_publisher_count() > 0
                     and self._clock_pub.get_subscription_count() > 0
                     and all(pub.get_subscription_count() >= self.count_subscribers(
                         pub.topic_name) for pub in self._pub.values()))
            if ready or now - self._created >= wait:
                if not ready:
                    self.get_logger().warn(f'no controller after {wait} s; starting anyway')
                self._begin()
            return
        if now - self._last_check >= CHECK_PERIOD:
            self._on_check()
        if self._state == 'waiting' and not self.idle and now - self._wait_started > \
                self._node_params['lockstep_timeout']:
            self.lockstep_timeouts += 1
            self._enter_idle()
            self._start_chunk()

    def _enter_idle(self):
        """Nobody answers: advance at lockstep_idle_pace x real time until setpoints resume."""
        pace = self._node_params['lockstep_idle_pace']
        self.idle = True
        self.idle_periods += 1
        self._idle_stamp_ns = self._latest_stamp_ns
        self.get_logger().warn(
            f'no setpoint stamped {self._chunk_end_tick * self.autopilot.dt:.3f} s within '
            f'{self._node_params["lockstep_timeout"]} s (wall): no controller answers (absent '
            f'or disabled); advancing at {pace:g} x real time with the last command (the '
            'autopilot brakes and holds after setpoint_timeout) until setpoints resume')
        period = self._period_ticks * self.autopilot.dt / pace
        self._idle_timer = self.create_timer(period, self._on_idle_pace)

    def _on_idle_pace(self):
        """Idle wall timer: leave idle on a new setpoint, else advance one chunk."""
        if not self.idle:
            return
        if self._latest_stamp_ns > self._idle_stamp_ns:
            self.idle = False
            self._idle_timer.cancel()
            self.destroy_timer(self._idle_timer)
            self._idle_timer = None
            self.get_logger().info(
                f'setpoints resumed at {self.autopilot.time:.3f} s: lockstep again')
            self._wait_started = time.monotonic()
            if self._state == 'waiting':
                self._try_release()
            return
        if self._state == 'waiting':
            self._start_chunk()

    @property
    def waiting(self):
        """True while lockstep waits for the controller's answer to the latest state."""
        return self._state == 'waiting'

    @property
    def tick_ns(self):
        """Length of one physics step [ns] (simulated time)."""
        return self._dt_ns

    @property
    def now_ns(self):
        """Simulated time [ns] of the latest physics step (the time on /clock)."""
        return self.autopilot.tick * self._dt_ns

    def connected(self):
        """Return True once the sim's topics are matched (in-process discovery).

        That is: a setpoint publisher, two /clock subscribers and, on every telemetry topic,
        each subscriber that the graph knows of.
        """
        return (self._setpoint_sub.get_publisher_count() > 0
                and self._clock_pub.get_subscription_count() >= 2
                and all(pub.get_subscription_count() >= self.count_subscribers(pub.topic_name)
                        for pub in self._pub.values()))

    def advance_unanswered(self):
        """Advance the next chunk now, holding the last command (no answer will come).

        For an owner that knows the controller chose not to answer (the SIL runner, when its
        single-process executor has nothing left to run); counted in ``unanswered_chunks``.
        """
        if self._state == 'waiting':
            self.unanswered_chunks += 1
            self._start_chunk()

    def start(self):
        """Start simulating now (lockstep: publish time 0 and run); no-op once started."""
        if self._state == 'starting' and self._node_params['lockstep']:
            self._begin()

    def _warn_if_not_alone(self):
        """Log an error if another node publishes /clock: two sims on one domain.

        Checked at start and every CHECK_PERIOD wall seconds in both modes; the error is
        logged when the conflict appears and every CLOCK_ERROR_PERIOD s while it lasts.
        """
        others = max(0, self.count_publishers('/clock') - 1)
        if others > 0 and self.other_clock_publishers == 0:
            self.clock_conflicts += 1
            self._last_clock_error = -math.inf
        self.other_clock_publishers = others
        now = time.monotonic()
        if others > 0 and now - self._last_clock_error >= CLOCK_ERROR_PERIOD:
            self._last_clock_error = now
            self.get_logger().error(
                f'{others} other /clock publisher(s) on this ROS domain: another simulator '
                'shares it, /clock is not this vehicle time and both runs are meaningless '
                '(give each a distinct ROS_DOMAIN_ID)')

    def _on_check(self):
        """Check for other /clock publishers and publish /diagnostics (every CHECK_PERIOD s)."""
        self._last_check = time.monotonic()
        self._warn_if_not_alone()
        self._diagnostics_pub.publish(self.diagnostics())

    def diagnostics(self):
        """Return the sim's DiagnosticArray (ERROR while another /clock publisher exists)."""
        return diagnostic_array(self, self._state, str(self._params['vehicle']))

    def _begin(self):
        """Publish the telemetry of time 0; the first chunk follows without waiting."""
        self._warn_if_not_alone()
        self.wall_started = time.monotonic()
        self._publish(self.autopilot.pop_telemetry())
        self._publish_clock()
        self._start_chunk(defer=True)

    def _start_chunk(self, defer=False):
        """Make the next lockstep_period of simulated time the current chunk and advance it."""
        self._chunk_end_tick = self.autopilot.tick + self._period_ticks
        self._state = 'running'
        if defer:
            self._continue.trigger()
        else:
            self._advance()

    def _advance(self):
        """Step to the next telemetry instant of the chunk, publish it and yield."""
        if self._state != 'running':
            return
        autopilot = self.autopilot
        end = self._chunk_end_tick
        while autopilot.tick < end:
            target = min(max(autopilot.next_event_tick(), autopilot.tick + 1), end)
            self.tasks.step_ticks(target - autopilot.tick)
            samples = autopilot.pop_telemetry()
            if autopilot.tick == end:
                self._publish(samples)
                self._publish_clock()
            elif samples:
                self._publish(samples)
                self._continue.trigger()
                return
        self._state = 'waiting'
        self._wait_started = time.monotonic()
        self._try_release(defer=True)

    # -- real time -------------------------------------------------------------------------------
    def _on_real_time(self):
        """Wall timer: advance simulated time by real_time_factor x the wall time elapsed."""
        now = time.monotonic()
        autopilot = self.autopilot
        if self._rt_wall0 is None:
            self.wall_started = now
            self._rt_wall0, self._rt_tick0 = now, autopilot.tick
            self._state = 'real_time'
            self._publish(autopilot.pop_telemetry())
            self._publish_clock()
            return
        if now - self._last_check >= CHECK_PERIOD:
            self._on_check()
        rtf = self._node_params['real_time_factor']
        target = self._rt_tick0 + int((now - self._rt_wall0) * rtf / autopilot.dt)
        behind = target - autopilot.tick
        if behind * autopilot.dt > 0.25:
            self.get_logger().warn(f'real time: {behind * autopilot.dt:.2f} s behind; '
                                   'skipping ahead', throttle_duration_sec=2.0)
            self.real_time_skipped += (behind - 1) * autopilot.dt
            self._rt_wall0, self._rt_tick0 = now, autopilot.tick
            target = autopilot.tick + 1
        while autopilot.tick < target:
            step_to = min(max(autopilot.next_event_tick(), autopilot.tick + 1), target)
            self.tasks.step_ticks(step_to - autopilot.tick)
            self._publish(autopilot.pop_telemetry())
        self._publish_clock()

    # -- publishing -------------------------------------------------------------------------------
    def _publish_clock(self):
        self._publishing.publish_clock(self.autopilot, self.tasks)

    def _publish(self, samples):
        """Turn telemetry samples into dji_sdk messages and publish them."""
        self._publishing.publish(samples, self._node_params['stamp_source'] == 'arrival',
                                 self.tasks)


def help_text():
    """Return the ``--help`` text: usage and every parameter with its default."""
    defaults = presets.plant_params()
    parameters = [(spec.name, spec.default, spec.description) for spec in NODE_PARAMETERS[:1]]
    parameters += [(spec.name, defaults[spec.name], spec.description)
                   for spec in PARAMETERS]
    parameters += [(spec.name, spec.default, spec.description) for spec in NODE_PARAMETERS[1:]]
    return usage('sim', parameters,
                 'A simulated DJI Matrice 100 on the dji_sdk topics; it publishes /clock.\n'
                 'services: /dji_sdk/sdk_control_authority (SetBool), '
                 '/dji_sdk/set_local_pos_ref,\n  /dji_sdk/drone_task_control/takeoff, /land, '
                 '/go_home (Trigger); start_in_air:=false starts on the ground.\n'
                 f'Defaults: the {presets.DEFAULT_PLANT} plant; -p plant:=ideal flies the '
                 "paper's attitude law with perfect sensors.")


def main(argv=None):
    """Run the sim node: ``ros2 run quadrnn_ros sim [--ros-args --params-file sim.yaml]``."""
    return run_node(SimNode, 'sim', argv, help_text())


if __name__ == '__main__':
    raise SystemExit(main())
