"""Trajectory node 'trajectory': the core's Lemniscate, Circle or Hover reference, on topics.

A timer at ``rate`` on the node clock (/clock under use_sim_time) samples the trajectory at the
tick time and publishes it on ``/quadrnn/reference`` (trajectory_msgs/MultiDOFJointTrajectory,
one point, ENU, layout in :func:`quadrnn_ros.nodes.conversions.reference_to_msg`); the whole
path goes out latched on ``/quadrnn/path``. The services ``~/start``, ``~/hold``, ``~/resume``
and ``~/stop`` (std_srvs/Trigger) drive :class:`quadrnn_ros.common.mission.Mission`; with
``wait_for_start`` nothing is published until start.

    ros2 run quadrnn_ros trajectory --ros-args --params-file config/trajectory.yaml

Time base, parameters and the mission commands: docs/interfaces.md, 'Trajectory node'.
"""

import math

from geometry_msgs.msg import PointStamped, PoseStamped
from nav_msgs.msg import Path
import numpy as np
from quadrnn_ros.common import dji
from quadrnn_ros.common.mission import Mission
from quadrnn_ros.common.trajectory import make_trajectory
from quadrnn_ros.control import envelope
from quadrnn_ros.nodes import (apply_changes, cdr, conversions, declare_parameters, run_node,
                               table_usage)
from rcl_interfaces.msg import SetParametersResult
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

NODE_NAME = 'trajectory'
#: What the node does, one line of its ``--help``.
SUMMARY = 'The reference trajectory (lemniscate or hover) on /quadrnn/reference.'
SHAPES = ('lemniscate', 'circle', 'hover')

# name -> (default, description, (min, max) or None, read_only).
PARAMETERS = {
    'shape': ('lemniscate', "'lemniscate' (Gerono figure-eight), 'circle' (counter-clockwise, "
              "starting at centre + (radius, 0)) or 'hover' (fixed point)", None, False),
    'amplitude': (2.0, 'lemniscate half-width A in x [m] (y half-width A/2)', (0.01, 100.0),
                  False),
    'radius': (1.5, "circle radius [m] (shape 'circle')", (0.01, 100.0), False),
    'period': (20.0, 'time of one loop (lemniscate) or lap (circle) at full speed [s]',
               (1.0, 3600.0), False),
    'altitude': (2.0, 'lemniscate or circle altitude [m], ENU z', (-100.0, 1000.0), False),
    'centre': ([0.0, 0.0], 'lemniscate or circle centre (x east, y north) [m], ENU',
               (-1.0e4, 1.0e4), False),
    'position': ([0.0, 0.0, 2.0], "hover point (x, y, z) [m], ENU (shape 'hover')",
                 (-1.0e4, 1.0e4), False),
    'yaw': (0.0, "yaw to hold [rad], ENU (0 = east, counter-clockwise); with heading 'path' "
            'the offset from the direction of the path', (-math.pi, math.pi), False),
    'heading': ('fixed', "lemniscate or circle: 'fixed' (yaw held) or 'path' (the nose "
                'follows the tangent of the path)', None, False),
    'start_time': (0.0, 'clock time [s] at which the lemniscate (circle) starts from its '
                   'centre (its start point)', (0.0, 1.0e10), False),
    'ramp_time': (5.0, 'duration [s] of the smooth speed ramp at the start', (0.0, 600.0),
                  False),
    'relative_start': (False, 'count start_time from the first tick instead of clock zero',
                       None, True),
    'rate': (50.0, 'reference publication rate [Hz] (>= 50: the controller rate)',
             (50.0, 1000.0), True),
    'frame_id': ('world', 'ENU world frame of the reference and the path', None, True),
    'path_points': (200, 'number of poses of the published Path', (2, 10000), False),
    'min_altitude': (0.5, 'floor [m] above the ground (ENU z = 0) the whole path must keep: '
                     'altitude minus the vertical extent of the path (lemniscate) or the hover '
                     'z must be >= it', (-1000.0, 1000.0), False),
    'wait_for_start': (False, 'publish nothing until ~/start (the real drone); false: the path '
                       'plays on the clock from the start (simulation)', None, True),
    'join_speed': (0.5, 'peak speed [m/s] of the join from the vehicle to the path on start and '
                   'resume (the controller ramp_speed)', (0.05, 5.0), False),
    'resume_ramp': (5.0, 'time [s] over which the path speeds up from rest after a resume',
                    (0.0, 600.0), False),
    'position_topic': (dji.TOPIC_LOCAL_POSITION, 'the vehicle position (geometry_msgs/'
                       'PointStamped, ENU [m]) start, hold, resume and stop act from', None,
                       True),
    'position_timeout': (1.0, 'largest age [s] of the vehicle position a command acts from',
                         (0.01, 60.0), False),
}
#: Poses sampled to find the lowest point of a path.
_ALTITUDE_SAMPLES = 400

_SHAPE_PARAMETERS = {
    'lemniscate': ('amplitude', 'period', 'altitude', 'centre', 'yaw', 'start_time',
                   'ramp_time', 'heading'),
    'circle': ('radius', 'period', 'altitude', 'centre', 'yaw', 'start_time', 'ramp_time',
               'heading'),
    'hover': ('position', 'yaw'),
}


def build_trajectory(values):
    """Return the core trajectory of a mapping of parameter values (raises ValueError)."""
    shape = values['shape']
    if shape not in SHAPES:
        raise ValueError(f'shape must be one of {SHAPES}, got {shape!r}')
    for name, size in (('centre', 2), ('position', 3)):
        array = list(values[name])
        low, high = PARAMETERS[name][2]
        if len(array) != size:
            raise ValueError(f'{name} must have {size} entries, got {len(array)}')
        if not all(math.isfinite(v) and low <= v <= high for v in array):
            raise ValueError(f'{name} entries must be in [{low}, {high}], got {array}')
    config = {'shape': shape}
    for name in _SHAPE_PARAMETERS[shape]:
        value = values[name]
        config[name] = list(value) if name in ('centre', 'position') else value
    trajectory = make_trajectory(config)
    problem = envelope.altitude_problem(lowest_altitude(trajectory), values['min_altitude'])
    if problem is not None:
        raise ValueError(problem)
    return trajectory


def lowest_altitude(trajectory):
    """Return the lowest ENU z [m] of a trajectory's path (its hover point for a Hover)."""
    if hasattr(trajectory, 'path'):
        points = np.asarray(trajectory.path(_ALTITUDE_SAMPLES), dtype=float)
        return float(points[:, 2].min())
    return float(trajectory.position[2])


def _path_start(trajectory):
    """Return the time [s] of a trajectory's start point (its start_time; 0 for a hover)."""
    return float(getattr(trajectory, 'start_time', 0.0))


class TrajectoryNode(Node):
    """The 'trajectory' node (see the module docstring and docs/interfaces.md)."""

    def __init__(self, **kwargs):
        """Declare parameters, build the trajectory, create the publishers and the timer."""
        super().__init__(NODE_NAME, **kwargs)
        self._values = declare_parameters(self, PARAMETERS)
        self.trajectory = build_trajectory(self._values)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        self.frame_id = self._values['frame_id']
        self._epoch = None  # clock time [s] of the first tick, with relative_start

        # No QoS event handlers: a reliable publisher (volatile or transient_local) is compatible
        # with every subscriber, and each handler costs time on every executor iteration (the
        # sim-in-the-loop runs all nodes in one executor).
        no_events = PublisherEventCallbacks(use_default_callbacks=False)
        self.reference_pub = self.create_publisher(
            MultiDOFJointTrajectory, dji.TOPIC_REFERENCE,
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
            event_callbacks=no_events)
        self.path_pub = self.create_publisher(
            Path, dji.TOPIC_PATH,
            QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL),
            event_callbacks=no_events)
        self.mission = Mission(self.trajectory, self._values['join_speed'],
                               self._values['resume_ramp'], _path_start(self.trajectory),
                               started=not self._values['wait_for_start'])
        self._vehicle = None  # (position (3,) [m] ENU, node-clock time [s] of reception)
        # Serialized: the reference goes out as the bytes rclpy makes of reference_to_msg's
        # message, and the position is decoded by a few struct reads (lockstep speed).
        self._reference_encoder = cdr.ReferenceEncoder(self.frame_id)
        self.create_subscription(PointStamped, self._values['position_topic'],
                                 self._on_raw_position, qos_profile_sensor_data, raw=True)
        for command in ('start', 'hold', 'resume', 'stop'):
            self.create_service(Trigger, f'~/{command}', self._command_handler(command))
        self.timer = self.create_timer(1.0 / self._values['rate'], self._on_tick)
        self.publish_path()
        self.get_logger().info(f'{self.trajectory!r} at {self._values["rate"]:g} Hz in frame '
                               f"'{self.frame_id}'")

    # -- parameters -------------------------------------------------------------------------
    def _on_set_parameters(self, parameters):
        """Refuse values that do not make a valid trajectory, with the core's reason."""
        values = dict(self._values)
        for parameter in parameters:
            if parameter.name == 'use_sim_time' and \
                    parameter.value != self.get_parameter('use_sim_time').value:
                return SetParametersResult(
                    successful=False, reason='use_sim_time is fixed at start: the reference '
                    'stamps would jump to another clock under a flying controller')
            if parameter.name in PARAMETERS:
                values[parameter.name] = parameter.value
        try:
            build_trajectory(values)
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, parameters):
        changed = apply_changes(self._values, parameters, PARAMETERS)
        if not changed:
            return
        self.trajectory = build_trajectory(self._values)
        self.mission.trajectory = self.trajectory
        self.mission.path_start = _path_start(self.trajectory)
        self.mission.join_speed = self._values['join_speed']
        self.mission.resume_ramp = self._values['resume_ramp']
        self.publish_path()
        self.get_logger().info(f'trajectory changed: {self.trajectory!r}')

    # -- mission commands -------------------------------------------------------------------
    def _on_raw_position(self, data):
        """Decode a serialized PointStamped; drop (and report, throttled) a malformed one."""
        try:
            msg = cdr.decode_point_stamped(data)
        except ValueError as error:
            self.get_logger().warning(f'malformed position message dropped: {error}',
                                      throttle_duration_sec=1.0)
            return
        self._on_position(msg)

    def _on_position(self, msg):
        position = np.array([msg.point.x, msg.point.y, msg.point.z], dtype=float)
        if np.isfinite(position).all():
            self._vehicle = (position, self.get_clock().now().nanoseconds * 1e-9)

    def vehicle_position(self, t):
        """Return (position (3,) [m] ENU, None) of the vehicle at ``t`` [s], or (None, why)."""
        if self._vehicle is None:
            return None, f'no vehicle position on {self._values["position_topic"]} yet'
        position, received = self._vehicle
        age = t - received
        if age > self._values['position_timeout']:
            return None, f'vehicle position {age:.2f} s old'
        return position, None

    def _command_handler(self, command):
        def handle(request, response):
            t = self.get_clock().now().nanoseconds * 1e-9
            position, problem = self.vehicle_position(t)
            if problem is not None:
                response.success, response.message = False, f'{command} refused: {problem}'
            else:
                response.success, response.message = getattr(self.mission, command)(
                    self.trajectory_time(t), position)
            if response.success:
                self.get_logger().info(f'{command}: {response.message}')
            else:
                self.get_logger().warning(f'{command}: {response.message}')
            return response
        return handle

    # -- publication ------------------------------------------------------------------------
    @property
    def values(self):
        """The node's parameter values in force, {name: value} (a copy)."""
        return dict(self._values)

    def trajectory_time(self, clock_seconds):
        """Return the trajectory time [s] of a node-clock time [s] (see relative_start)."""
        if not self._values['relative_start']:
            return clock_seconds
        if self._epoch is None:
            self._epoch = clock_seconds
        return clock_seconds - self._epoch

    def path_msg(self):
        """Return the nav_msgs/Path of the whole trajectory (ENU, frame_id, yaw as orientation)."""
        stamp = self.get_clock().now().to_msg()
        msg = Path()
        msg.header.stamp = stamp
        msg.header.frame_id = self.frame_id
        if hasattr(self.trajectory, 'path'):
            points = self.trajectory.path(int(self._values['path_points']))
        else:
            points = [self.trajectory.position]
        orientation = conversions.yaw_to_quaternion(self._values['yaw'])
        for point in points:
            pose = PoseStamped()
            pose.header = msg.header
            pose.pose.position = conversions.array_to_point(point)
            pose.pose.orientation = orientation
            msg.poses.append(pose)
        return msg

    def publish_path(self):
        """Publish the latched Path (called at start and after every parameter change)."""
        self.path_pub.publish(self.path_msg())

    def _on_tick(self):
        if not self.context.ok():
            return  # shutting down: publishers are no longer valid
        now = self.get_clock().now()
        t = now.nanoseconds * 1e-9
        reference = self.mission.sample(self.trajectory_time(t))
        if reference is None:
            return  # waiting for ~/start: nothing moves
        self.reference_pub.publish(self._reference_encoder.encode(reference, now.nanoseconds))


def main(argv=None):
    """Run the trajectory node until shutdown (``ros2 run quadrnn_ros trajectory``)."""
    return run_node(TrajectoryNode, NODE_NAME, argv, table_usage(NODE_NAME, PARAMETERS, SUMMARY))


if __name__ == '__main__':
    raise SystemExit(main())
