"""Converters between ROS messages and the core's types (no rclpy node API, only messages).

Frames: the world frame is ENU (x east, y north, z up), the body frame FLU (x forward, y left,
z up); attitude quaternions rotate body FLU into world ENU (dji_sdk's ``/dji_sdk/attitude``),
Euler angles are ZYX ``(roll, pitch, yaw)`` [rad]. Times are float seconds on the clock that
stamped the message (ROS time, or simulated time under ``use_sim_time``).

Every function that builds a message takes the stamp as float seconds and never reads a clock.
The same messages as raw CDR bytes (what the nodes publish and take serialized) are in
:mod:`quadrnn_ros.nodes.cdr`.
"""

import math

from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, Quaternion, Transform, Twist, Vector3
from nav_msgs.msg import Odometry
import numpy as np
from quadrnn_ros.common import rotations
from quadrnn_ros.common.dji import Setpoint
from quadrnn_ros.common.trajectory import Reference
from sensor_msgs.msg import Joy
from std_msgs.msg import Header
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

_NANO = 1_000_000_000

#: joint_names[0] of the published reference trajectory.
REFERENCE_JOINT_NAME = 'base_link'


# --- time ----------------------------------------------------------------------------------------
def stamp_to_seconds(stamp):
    """Return a builtin_interfaces Time or Duration as float seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def seconds_to_stamp(seconds):
    """Return float seconds (finite, >= 0) as a builtin_interfaces/Time.

    Raises:
        ValueError: for a non-finite or negative time (a clock never stamps before zero).

    """
    seconds = float(seconds)
    if not math.isfinite(seconds) or seconds < 0.0:
        raise ValueError(f'stamp must be finite and >= 0 s, got {seconds}')
    nanoseconds = int(round(seconds * _NANO))
    return Time(sec=nanoseconds // _NANO, nanosec=nanoseconds % _NANO)


def seconds_to_duration(seconds):
    """Return float seconds (finite, >= 0) as a builtin_interfaces/Duration."""
    seconds = float(seconds)
    if not math.isfinite(seconds) or seconds < 0.0:
        raise ValueError(f'duration must be finite and >= 0 s, got {seconds}')
    nanoseconds = int(round(seconds * _NANO))
    return Duration(sec=nanoseconds // _NANO, nanosec=nanoseconds % _NANO)


def make_header(seconds, frame_id=''):
    """Return a std_msgs/Header stamped ``seconds`` [s] with ``frame_id``."""
    return Header(stamp=seconds_to_stamp(seconds), frame_id=frame_id)


# --- vectors and attitude ------------------------------------------------------------------------
def vector3_to_array(vector):
    """Return a geometry_msgs Vector3 or Point as a (3,) float array (units of the message)."""
    return np.array([vector.x, vector.y, vector.z], dtype=float)


def array_to_vector3(values):
    """Return a (3,) sequence as a geometry_msgs/Vector3 (units of the values)."""
    x, y, z = values
    return Vector3(x=float(x), y=float(y), z=float(z))


def array_to_point(values):
    """Return a (3,) sequence [m] as a geometry_msgs/Point [m]."""
    x, y, z = values
    return Point(x=float(x), y=float(y), z=float(z))


def quaternion_to_euler(quaternion):
    """Return ZYX Euler angles (roll, pitch, yaw) [rad] of a geometry_msgs/Quaternion.

    The quaternion rotates body FLU into world ENU; it need not be normalised.

    Raises:
        ValueError: for a zero or non-finite quaternion.

    """
    return rotations.quaternion_to_euler(quaternion.x, quaternion.y, quaternion.z, quaternion.w)


def euler_to_quaternion(roll, pitch, yaw):
    """Return the geometry_msgs/Quaternion (body FLU -> world ENU) of ZYX Euler angles [rad]."""
    x, y, z, w = (float(value) for value in rotations.euler_to_quaternion(roll, pitch, yaw))
    return Quaternion(x=x, y=y, z=z, w=w)


def yaw_to_quaternion(yaw):
    """Return the geometry_msgs/Quaternion of a pure ENU yaw [rad] about world z."""
    return Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw))


def angular_velocity_to_euler_rates(angular_velocity, euler):
    """Return ZYX Euler-angle rates [rad/s] from a body angular velocity.

    Args:
        angular_velocity: geometry_msgs/Vector3 (e.g. ``Imu.angular_velocity``), body FLU
            rates (p, q, r) [rad/s].
        euler: (roll, pitch, yaw) [rad], the current attitude.

    Returns:
        (3,) array of (roll_rate, pitch_rate, yaw_rate) [rad/s].

    """
    return rotations.body_rates_to_euler_rates(euler[0], euler[1],
                                               vector3_to_array(angular_velocity))


def euler_rates_to_angular_velocity(euler, euler_rates):
    """Return a geometry_msgs/Vector3 of body FLU rates (p, q, r) [rad/s].

    Args:
        euler: (roll, pitch, yaw) [rad], the current attitude.
        euler_rates: (roll_rate, pitch_rate, yaw_rate) [rad/s].

    """
    return array_to_vector3(rotations.euler_rates_to_body_rates(euler[0], euler[1], euler_rates))


# --- reference <-> MultiDOFJointTrajectory -------------------------------------------------------
def reference_to_msg(reference, stamp, frame_id='world', joint_name=REFERENCE_JOINT_NAME):
    """Return a MultiDOFJointTrajectory with one point that carries ``reference``.

    Layout (all ENU world frame ``frame_id``, time_from_start = 0, so the point is valid at the
    header stamp): ``transforms[0].translation`` = position [m], ``transforms[0].rotation`` =
    yaw quaternion (about world z), ``velocities[0].linear`` = velocity [m/s],
    ``velocities[0].angular.z`` = yaw rate [rad/s], ``accelerations[0].linear`` = acceleration
    [m/s^2], ``accelerations[0].angular.z`` = yaw acceleration [rad/s^2]. The jerk is not carried.

    Args:
        reference: a core :class:`~quadrnn_ros.common.trajectory.Reference`.
        stamp: time [s] at which the reference is valid.
        frame_id: world frame name of the header.
        joint_name: name of the one multi-DOF joint.

    """
    px, py, pz = (float(value) for value in reference.position)
    transform = Transform()
    transform.translation = Vector3(x=px, y=py, z=pz)
    transform.rotation = yaw_to_quaternion(reference.yaw)
    velocity = Twist(linear=array_to_vector3(reference.velocity),
                     angular=Vector3(x=0.0, y=0.0, z=float(reference.yaw_rate)))
    acceleration = Twist(linear=array_to_vector3(reference.acceleration),
                         angular=Vector3(x=0.0, y=0.0, z=float(reference.yaw_acceleration)))
    point = MultiDOFJointTrajectoryPoint(transforms=[transform], velocities=[velocity],
                                         accelerations=[acceleration],
                                         time_from_start=Duration(sec=0, nanosec=0))
    return MultiDOFJointTrajectory(header=make_header(stamp, frame_id), joint_names=[joint_name],
                                   points=[point])


def msg_to_reference(msg):
    """Return ``(Reference, stamp [s])`` of the first point of a MultiDOFJointTrajectory.

    The stamp is ``header.stamp + points[0].time_from_start``. Missing velocities or
    accelerations are taken as zero; the jerk is zero (not carried by the message); the yaw is the
    ZYX yaw of ``transforms[0].rotation``.

    Raises:
        ValueError: if the message has no point or no transform, or a value is not finite.

    """
    if not msg.points:
        raise ValueError('reference trajectory has no points')
    point = msg.points[0]
    if not point.transforms:
        raise ValueError('reference point has no transform')
    transform = point.transforms[0]
    yaw = quaternion_to_euler(transform.rotation)[2]
    zero = np.zeros(3)
    velocity, yaw_rate = zero, 0.0
    if point.velocities:
        velocity = vector3_to_array(point.velocities[0].linear)
        yaw_rate = point.velocities[0].angular.z
    acceleration, yaw_acceleration = zero, 0.0
    if point.accelerations:
        acceleration = vector3_to_array(point.accelerations[0].linear)
        yaw_acceleration = point.accelerations[0].angular.z
    reference = Reference(position=vector3_to_array(transform.translation), velocity=velocity,
                          acceleration=acceleration, jerk=zero, yaw=yaw, yaw_rate=yaw_rate,
                          yaw_acceleration=yaw_acceleration)
    stamp = stamp_to_seconds(msg.header.stamp) + stamp_to_seconds(point.time_from_start)
    return reference, stamp


# --- odometry ------------------------------------------------------------------------------------
def odometry_to_state(msg):
    """Return ``(position, velocity, euler, euler_rate)`` of a nav_msgs/Odometry.

    Assumes REP-105: ``pose`` is in the world frame ``header.frame_id`` (ENU), and ``twist`` is
    in the body frame ``child_frame_id`` (FLU). The linear twist is rotated into ENU with the
    pose's attitude; the angular twist (p, q, r) is mapped to ZYX Euler-angle rates.

    Returns:
        position (3,) [m] ENU, velocity (3,) [m/s] ENU, euler (3,) (roll, pitch, yaw) [rad],
        euler_rate (3,) [rad/s].

    Raises:
        ValueError: for a zero or non-finite orientation quaternion.

    """
    pose = msg.pose.pose
    euler = np.array(quaternion_to_euler(pose.orientation))
    rotation = rotations.euler_to_matrix(*euler)
    velocity = rotation @ vector3_to_array(msg.twist.twist.linear)
    euler_rate = angular_velocity_to_euler_rates(msg.twist.twist.angular, euler)
    return vector3_to_array(pose.position), velocity, euler, euler_rate


def state_to_odometry(position, velocity, euler, euler_rate, stamp, frame_id='world',
                      child_frame_id='base_link'):
    """Return a nav_msgs/Odometry (REP-105) of a state.

    Args:
        position: (3,) [m] ENU.
        velocity: (3,) [m/s] ENU; published rotated into the body FLU frame.
        euler: (roll, pitch, yaw) [rad], ZYX.
        euler_rate: (3,) Euler-angle rates [rad/s]; published as body rates (p, q, r).
        stamp: header time [s].
        frame_id: world frame (pose frame).
        child_frame_id: body frame (twist frame).

    """
    values = odometry_values(position, velocity, euler, euler_rate)
    msg = Odometry(header=make_header(stamp, frame_id), child_frame_id=child_frame_id)
    pose, twist = msg.pose.pose, msg.twist.twist
    pose.position = Point(x=values[0], y=values[1], z=values[2])
    pose.orientation = Quaternion(x=values[3], y=values[4], z=values[5], w=values[6])
    twist.linear = Vector3(x=values[7], y=values[8], z=values[9])
    twist.angular = Vector3(x=values[10], y=values[11], z=values[12])
    return msg


def odometry_values(position, velocity, euler, euler_rate):
    """Return the 13 floats of :func:`state_to_odometry`'s pose and twist.

    Position [m] (3), orientation quaternion (x, y, z, w), body FLU velocity [m/s] (3) and
    body rates (p, q, r) [rad/s], computed as :func:`state_to_odometry` fills them.
    """
    roll, pitch, yaw = (float(value) for value in euler)
    px, py, pz = position
    qx, qy, qz, qw = rotations.euler_to_quaternion(roll, pitch, yaw)
    rotation = rotations.euler_to_matrix(roll, pitch, yaw)
    vx, vy, vz = rotation.T @ np.asarray(velocity, dtype=float)
    wx, wy, wz = rotations.euler_rates_to_body_rates(roll, pitch, euler_rate)
    return (float(px), float(py), float(pz), float(qx), float(qy), float(qz), float(qw),
            float(vx), float(vy), float(vz), float(wx), float(wy), float(wz))


# --- setpoint <-> Joy ----------------------------------------------------------------------------
def setpoint_to_joy(setpoint, stamp, frame_id=''):
    """Return the sensor_msgs/Joy of a :class:`~quadrnn_ros.common.dji.Setpoint`.

    ``stamp`` is seconds [s] or a builtin_interfaces/Time; ``axes = [x, y, z, yaw, flag]``
    (see :mod:`quadrnn_ros.common.dji` for units per flag).
    """
    header = (make_header(stamp, frame_id) if isinstance(stamp, (int, float))
              else Header(stamp=stamp, frame_id=frame_id))
    return Joy(header=header, axes=setpoint.to_axes(), buttons=[])


def joy_to_setpoint(msg):
    """Return the :class:`~quadrnn_ros.common.dji.Setpoint` of a sensor_msgs/Joy.

    Raises:
        ValueError: for a wrong number of axes, a non-finite axis or an unknown/unsupported flag.

    """
    return Setpoint.from_axes(msg.axes)
