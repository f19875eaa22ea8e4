"""The ROS 2 messages the bridge republishes dji_sdk's telemetry as (filled from rosbridge JSON).

:func:`fill_message` builds the common_interfaces message of one telemetry type from the fields
:func:`quadrnn_ros.common.rosbridge.telemetry_from_json` returns (stamps already in this
machine's clock, frames unchanged: ENU world, FLU body).
"""

from geometry_msgs.msg import PointStamped, QuaternionStamped, Vector3Stamped
from quadrnn_ros.common import rosbridge
from sensor_msgs.msg import Imu, Joy
from std_msgs.msg import Float32, UInt8

#: rosbridge type constant -> the ROS 2 message class.
MSG_CLASSES = {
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
    msg = MSG_CLASSES[ros_type]()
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
