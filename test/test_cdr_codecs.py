"""The struct CDR codecs of ``nodes.cdr`` against rclpy's own serialization.

The sim publishes its telemetry as bytes packed by :class:`~quadrnn_ros.nodes.cdr.StampedEncoder`
and friends; the controller decodes the dji_sdk telemetry with ``cdr.decode_*``. Each must
agree with what rclpy serializes and deserializes, for frame ids of every length modulo the
alignment (the padding after the header differs).
"""

import random

import pytest
from quadrnn_ros.nodes import cdr, conversions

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
    view = cdr.decode_point_stamped(serialize_message(msg))
    assert tuple(view.point) == (msg.point.x, msg.point.y, msg.point.z)
    assert view.header.stamp == (12, 345678901) and view.header.frame_id == frame
    msg = _stamp(Vector3Stamped(), frame)
    msg.vector.x, msg.vector.y, msg.vector.z = values(3)
    view = cdr.decode_vector3_stamped(serialize_message(msg))
    assert tuple(view.vector) == (msg.vector.x, msg.vector.y, msg.vector.z)
    msg = _stamp(QuaternionStamped(), frame)
    q = msg.quaternion
    q.x, q.y, q.z, q.w = values(4)
    view = cdr.decode_quaternion_stamped(serialize_message(msg))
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
    view = cdr.decode_imu(serialize_message(msg))
    assert tuple(view.orientation) == (o.x, o.y, o.z, o.w)
    assert tuple(view.angular_velocity) == (w.x, w.y, w.z)
    assert tuple(view.linear_acceleration) == (a.x, a.y, a.z)
    assert view.header.stamp.nanosec == 345678901
    assert cdr.decode_uint8(serialize_message(UInt8(data=4))).data == 4
    joy = _stamp(Joy(axes=[0.5, -1.0, 8000.0]), frame)
    assert cdr.decode_joy_view(serialize_message(joy)).axes == (0.5, -1.0, 8000.0)


@pytest.mark.parametrize('frame', FRAMES)
def test_the_encoders_write_what_rclpy_deserializes(frame):
    from geometry_msgs.msg import PointStamped, QuaternionStamped, WrenchStamped
    from rclpy.serialization import deserialize_message, serialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, Joy
    from std_msgs.msg import Float32, UInt8
    data = cdr.StampedEncoder(frame, '4d').encode(NANOSECONDS, 0.1, -0.2, 0.3, 0.9)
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
    data = cdr.StampedEncoder(frame, '3d').encode(5, 1.0, 2.0, 3.0)
    assert deserialize_message(data, PointStamped).point.z == 3.0
    zeros = (0.0,) * 9
    data = cdr.StampedEncoder(frame, '4d9d3d9d3d9d').encode(
        NANOSECONDS, 0.0, 0.0, 0.6, 0.8, *zeros, 1.0, 2.0, 3.0, *zeros, 4.0, 5.0, 6.0, *zeros)
    imu = deserialize_message(data, Imu)
    assert (imu.orientation.w, imu.angular_velocity.y, imu.linear_acceleration.z) == \
        (0.8, 2.0, 6.0)
    assert not imu.orientation_covariance.any() and imu.header.frame_id == frame
    data = cdr.StampedEncoder(frame, '6d').encode(NANOSECONDS, 0.0, 0.0, 22.5, 0.1, 0.2, 0.3)
    wrench = deserialize_message(data, WrenchStamped).wrench
    assert (wrench.force.z, wrench.torque.x, wrench.torque.z) == (22.5, 0.1, 0.3)
    joy = deserialize_message(cdr.encode_joy(NANOSECONDS, frame, [0.0, 8000.0, -4545.0]),
                              Joy)
    assert list(joy.axes) == [0.0, 8000.0, -4545.0] and list(joy.buttons) == []
    assert joy.header.frame_id == frame and joy.header.stamp.nanosec == 345678901
    clock = deserialize_message(cdr.encode_clock(NANOSECONDS), Clock).clock
    assert (clock.sec, clock.nanosec) == (12, 345678901)
    assert cdr.encode_clock(NANOSECONDS) == serialize_message(
        deserialize_message(cdr.encode_clock(NANOSECONDS), Clock))
    assert deserialize_message(cdr.encode_uint8(3), UInt8).data == 3
    assert deserialize_message(cdr.encode_float32(1.25), Float32).data == 1.25


def test_a_truncated_or_foreign_message_is_refused_with_a_reason():
    from geometry_msgs.msg import PointStamped
    from rclpy.serialization import serialize_message
    data = serialize_message(_stamp(PointStamped(), 'body_FLU'))
    with pytest.raises(ValueError, match='truncated'):
        cdr.decode_point_stamped(data[:-4])
    with pytest.raises(ValueError, match='truncated'):
        cdr.decode_imu(data)
    with pytest.raises(ValueError, match='not a plain CDR'):
        cdr.decode_point_stamped(b'\x00\x07' + data[2:])
    with pytest.raises(ValueError, match='frame_id length'):
        cdr.decode_point_stamped(data[:12] + b'\xff\xff\x00\x00' + data[16:])
    with pytest.raises(ValueError, match='no data byte'):
        cdr.decode_uint8(b'\x00\x01\x00\x00')


@pytest.mark.parametrize('frame', FRAMES)
def test_the_odometry_and_reference_codecs_agree_with_rclpy(frame):
    from builtin_interfaces.msg import Time
    from nav_msgs.msg import Odometry
    import numpy as np
    from quadrnn_ros.common.dji import Setpoint
    from quadrnn_ros.common.trajectory import Reference
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import Joy
    from trajectory_msgs.msg import MultiDOFJointTrajectory
    rng = np.random.default_rng(len(frame))
    for child in FRAMES[:5] + ('body_FLU',):
        position, velocity, euler, rate = rng.normal(size=(4, 3))
        msg = conversions.state_to_odometry(position, velocity, euler, rate, 12.345678901,
                                            frame, child)
        data = cdr.OdometryEncoder(frame, child).encode(
            NANOSECONDS, conversions.odometry_values(position, velocity, euler, rate))
        # The same bytes but for the padding (Fast CDR leaves it as it finds it).
        assert len(data) == len(serialize_message(msg))
        assert deserialize_message(data, Odometry) == msg
        view = cdr.decode_odometry(serialize_message(msg))
        assert (view.header.frame_id, view.child_frame_id) == (frame, child)
        for ours, theirs in zip(conversions.odometry_to_state(view),
                                conversions.odometry_to_state(msg)):
            assert np.array_equal(ours, theirs)
        reference = Reference(position=rng.normal(size=3), velocity=rng.normal(size=3),
                              acceleration=rng.normal(size=3), jerk=np.zeros(3),
                              yaw=float(rng.normal()), yaw_rate=float(rng.normal()),
                              yaw_acceleration=float(rng.normal()))
        msg = conversions.reference_to_msg(reference, 12.345678901, frame, child)
        data = cdr.ReferenceEncoder(frame, child).encode(reference, NANOSECONDS)
        assert len(data) == len(serialize_message(msg))
        assert deserialize_message(data, MultiDOFJointTrajectory) == msg
        ours = conversions.msg_to_reference(cdr.decode_reference(data))
        theirs = conversions.msg_to_reference(msg)
        assert ours[1] == theirs[1] and repr(ours[0]) == repr(theirs[0])
    setpoint = Setpoint.from_axes([0.1, -0.2, 30.0, 0.5, 0x22])
    stamp = Time(sec=12, nanosec=345678901)
    assert deserialize_message(cdr.encode_setpoint_joy(NANOSECONDS, setpoint), Joy) \
        == conversions.setpoint_to_joy(setpoint, stamp)


def test_the_reference_decoder_reads_any_trajectory_and_refuses_a_truncated_one():
    from geometry_msgs.msg import Transform, Twist, WrenchStamped
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint
    msg = MultiDOFJointTrajectory(joint_names=['a', 'bcd'], points=[
        MultiDOFJointTrajectoryPoint(transforms=[Transform(), Transform()],
                                     accelerations=[Twist()]),
        MultiDOFJointTrajectoryPoint()])
    msg.points[0].transforms[1].translation.x = 3.0
    msg.points[0].time_from_start.sec = 2
    view = cdr.decode_reference(serialize_message(msg))
    assert view.joint_names == ['a', 'bcd'] and len(view.points) == 2
    point = view.points[0]
    assert point.transforms[1].translation.x == 3.0 and point.velocities == []
    assert len(point.accelerations) == 1 and point.time_from_start.sec == 2
    assert cdr.decode_reference(serialize_message(MultiDOFJointTrajectory())).points == []
    data = serialize_message(msg)
    with pytest.raises(ValueError, match='truncated'):
        cdr.decode_reference(data[:-3])
    with pytest.raises(ValueError, match='truncated'):
        cdr.decode_odometry(data)
    array = Float64MultiArray(data=[1.0, 2.5, -3.0])
    array.layout.dim = [MultiArrayDimension(label='v,b', size=3, stride=3)]
    assert cdr.decode_float64_array(serialize_message(array)) == (1.0, 2.5, -3.0)
    assert cdr.decode_float64_array(serialize_message(Float64MultiArray())) == ()
    wrench = WrenchStamped()
    wrench.wrench.force.z, wrench.wrench.torque.y = 2.0, -1.5
    _, force, torque = cdr.decode_wrench_stamped(serialize_message(wrench))
    assert force == (0.0, 0.0, 2.0) and torque == (0.0, -1.5, 0.0)


def test_the_weight_norms_encoder_writes_what_rclpy_serializes():
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    for label in ('', 'v', 'v,b', 'v,b,c,w,delta,max_abs'):
        for values in ([], [1.5], [0.25, -2.0, 3.0, 1e300, 7.0, 8.0]):
            msg = Float64MultiArray(data=values)
            msg.layout.dim = [MultiArrayDimension(label=label, size=len(values),
                                                  stride=len(values))]
            data = cdr.encode_float64_array(values, label)
            assert len(data) == len(serialize_message(msg))
            assert deserialize_message(data, Float64MultiArray) == msg
            assert cdr.decode_float64_array(data) == tuple(values)


@pytest.mark.parametrize('frame', FRAMES)
def test_the_one_point_shortcut_reads_what_the_general_decoder_reads(monkeypatch, frame):
    import numpy as np
    from quadrnn_ros.common.trajectory import Reference
    from rclpy.serialization import serialize_message
    reference = Reference(position=np.array([1.0, -2.0, 3.0]), velocity=np.ones(3),
                          acceleration=np.full(3, -0.5), jerk=np.zeros(3), yaw=0.3,
                          yaw_rate=0.1, yaw_acceleration=0.2)
    for joint in FRAMES:
        data = serialize_message(conversions.reference_to_msg(reference, 1.5, frame, joint))
        shortcut = cdr.decode_reference(data)
        with monkeypatch.context() as patch:
            patch.setattr(cdr, '_one_point', lambda reader: None)
            assert cdr.decode_reference(data) == shortcut
