"""The struct CDR codecs of ``nodes.conversions`` against rclpy's own serialization.

The sim publishes its telemetry as bytes packed by :class:`~quadrnn_ros.nodes.conversions.
StampedEncoder` and friends; the controller decodes the dji_sdk telemetry with
``conversions.decode_*``. Each must agree with what rclpy serializes and deserializes, for
frame ids of every length modulo the alignment (the padding after the header differs).
"""

import random

import pytest
from quadrnn_ros.nodes import conversions

pytestmark = pytest.mark.ros

FRAMES = ('', 'a', 'ab', 'abc', 'abcd', 'abcdefg', 'body_FLU', '/local', 'ground_ENU', 'rc')
NANOSECONDS = 12_345_678_901


def _stamp(msg, frame):
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(NANOSECONDS, 1_000_000_000)
    return msg


@pytest.mark.parametrize('frame', FRAMES)
def test_the_decoders_read_what_rclpy_serializes(frame):
    from geometry_msgs.msg import PointStamped, QuaternionStamped, Vector3Stamped
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu, Joy
    from std_msgs.msg import UInt8
    rng = random.Random(len(frame))

    def values(n):
        return [rng.uniform(-5.0, 5.0) for _ in range(n)]

    msg = _stamp(PointStamped(), frame)
    msg.point.x, msg.point.y, msg.point.z = values(3)
    view = conversions.decode_point_stamped(serialize_message(msg))
    assert tuple(view.point) == (msg.point.x, msg.point.y, msg.point.z)
    assert view.header.stamp == (12, 345678901) and view.header.frame_id == frame
    msg = _stamp(Vector3Stamped(), frame)
    msg.vector.x, msg.vector.y, msg.vector.z = values(3)
    view = conversions.decode_vector3_stamped(serialize_message(msg))
    assert tuple(view.vector) == (msg.vector.x, msg.vector.y, msg.vector.z)
    msg = _stamp(QuaternionStamped(), frame)
    q = msg.quaternion
    q.x, q.y, q.z, q.w = values(4)
    view = conversions.decode_quaternion_stamped(serialize_message(msg))
    assert tuple(view.quaternion) == (q.x, q.y, q.z, q.w)
    assert conversions.quaternion_to_euler(view.quaternion) == \
        conversions.quaternion_to_euler(q)
    msg = _stamp(Imu(), frame)
    o, w, a = msg.orientation, msg.angular_velocity, msg.linear_acceleration
    o.x, o.y, o.z, o.w = values(4)
    w.x, w.y, w.z = values(3)
    a.x, a.y, a.z = values(3)
    msg.orientation_covariance[4] = 7.0
    msg.angular_velocity_covariance[8] = 8.0
    msg.linear_acceleration_covariance[0] = 9.0
    view = conversions.decode_imu(serialize_message(msg))
    assert tuple(view.orientation) == (o.x, o.y, o.z, o.w)
    assert tuple(view.angular_velocity) == (w.x, w.y, w.z)
    assert tuple(view.linear_acceleration) == (a.x, a.y, a.z)
    assert view.header.stamp.nanosec == 345678901
    assert conversions.decode_uint8(serialize_message(UInt8(data=4))).data == 4
    joy = _stamp(Joy(axes=[0.5, -1.0, 8000.0]), frame)
    assert conversions.decode_joy_view(serialize_message(joy)).axes == (0.5, -1.0, 8000.0)


@pytest.mark.parametrize('frame', FRAMES)
def test_the_encoders_write_what_rclpy_deserializes(frame):
    from geometry_msgs.msg import PointStamped, QuaternionStamped, WrenchStamped
    from rclpy.serialization import deserialize_message, serialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, Joy
    from std_msgs.msg import Float32, UInt8
    data = conversions.StampedEncoder(frame, '4d').encode(NANOSECONDS, 0.1, -0.2, 0.3, 0.9)
    msg = deserialize_message(data, QuaternionStamped)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 345678901)
    assert msg.header.frame_id == frame
    assert (msg.quaternion.x, msg.quaternion.y, msg.quaternion.z, msg.quaternion.w) == \
        (0.1, -0.2, 0.3, 0.9)
    # The same bytes as rclpy's but for the padding after the header (Fast CDR leaves it as
    # it finds it).
    reference = serialize_message(msg)
    assert len(reference) == len(data)
    assert deserialize_message(reference, QuaternionStamped) == msg
    data = conversions.StampedEncoder(frame, '3d').encode(5, 1.0, 2.0, 3.0)
    assert deserialize_message(data, PointStamped).point.z == 3.0
    zeros = (0.0,) * 9
    data = conversions.StampedEncoder(frame, '4d9d3d9d3d9d').encode(
        NANOSECONDS, 0.0, 0.0, 0.6, 0.8, *zeros, 1.0, 2.0, 3.0, *zeros, 4.0, 5.0, 6.0, *zeros)
    imu = deserialize_message(data, Imu)
    assert (imu.orientation.w, imu.angular_velocity.y, imu.linear_acceleration.z) == \
        (0.8, 2.0, 6.0)
    assert not imu.orientation_covariance.any() and imu.header.frame_id == frame
    data = conversions.StampedEncoder(frame, '6d').encode(NANOSECONDS, 0.0, 0.0, 22.5, 0.1,
                                                          0.2, 0.3)
    wrench = deserialize_message(data, WrenchStamped).wrench
    assert (wrench.force.z, wrench.torque.x, wrench.torque.z) == (22.5, 0.1, 0.3)
    joy = deserialize_message(conversions.encode_joy(NANOSECONDS, frame, [0.0, 8000.0, -4545.0]),
                              Joy)
    assert list(joy.axes) == [0.0, 8000.0, -4545.0] and list(joy.buttons) == []
    assert joy.header.frame_id == frame and joy.header.stamp.nanosec == 345678901
    clock = deserialize_message(conversions.encode_clock(NANOSECONDS), Clock).clock
    assert (clock.sec, clock.nanosec) == (12, 345678901)
    assert conversions.encode_clock(NANOSECONDS) == serialize_message(
        deserialize_message(conversions.encode_clock(NANOSECONDS), Clock))
    assert deserialize_message(conversions.encode_uint8(3), UInt8).data == 3
    assert deserialize_message(conversions.encode_float32(1.25), Float32).data == 1.25


def test_a_truncated_or_foreign_message_is_refused_with_a_reason():
    from geometry_msgs.msg import PointStamped
    from rclpy.serialization import serialize_message
    data = serialize_message(_stamp(PointStamped(), 'body_FLU'))
    with pytest.raises(ValueError, match='truncated'):
        conversions.decode_point_stamped(data[:-4])
    with pytest.raises(ValueError, match='truncated'):
        conversions.decode_imu(data)
    with pytest.raises(ValueError, match='not a plain CDR'):
        conversions.decode_point_stamped(b'\x00\x07' + data[2:])
    with pytest.raises(ValueError, match='frame_id length'):
        conversions.decode_point_stamped(data[:12] + b'\xff\xff\x00\x00' + data[16:])
    with pytest.raises(ValueError, match='no data byte'):
        conversions.decode_uint8(b'\x00\x01\x00\x00')
