"""Raw CDR codecs of the messages the nodes publish and take serialized (no rclpy).

Each ``decode_*`` returns the fields a callback reads from the bytes rclpy hands a
``raw=True`` subscription; each ``encode_*`` (or encoder class) writes the bytes rclpy would
serialize for the message :mod:`quadrnn_ros.nodes.conversions` builds, but for the padding.
Stamps are integer nanoseconds; frames and units are those of the messages
(:mod:`quadrnn_ros.nodes.conversions`: ENU world, FLU body). The tests compare every codec
with rclpy's own serialization both ways (``test/test_cdr_codecs.py``).
"""

import math
import struct
from typing import NamedTuple

from quadrnn_ros.nodes.conversions import REFERENCE_JOINT_NAME

_NANO = 1_000_000_000


class StampView(NamedTuple):
    """builtin_interfaces/Time as decoded by the ``decode_*`` functions."""

    sec: int
    nanosec: int


class HeaderView(NamedTuple):
    """std_msgs/Header (its stamp and frame_id) as decoded by the ``decode_*`` functions."""

    stamp: StampView
    frame_id: str


class XYZ(NamedTuple):
    """geometry_msgs/Point or Vector3 as decoded by the ``decode_*`` functions."""

    x: float
    y: float
    z: float


class XYZW(NamedTuple):
    """geometry_msgs/Quaternion as decoded by the ``decode_*`` functions."""

    x: float
    y: float
    z: float
    w: float


class PointStampedView(NamedTuple):
    """geometry_msgs/PointStamped: ``header``, ``point``."""

    header: HeaderView
    point: XYZ


class Vector3StampedView(NamedTuple):
    """geometry_msgs/Vector3Stamped: ``header``, ``vector``."""

    header: HeaderView
    vector: XYZ


class QuaternionStampedView(NamedTuple):
    """geometry_msgs/QuaternionStamped: ``header``, ``quaternion``."""

    header: HeaderView
    quaternion: XYZW


class ImuView(NamedTuple):
    """sensor_msgs/Imu without its covariances (header, orientation, velocity, acceleration)."""

    header: HeaderView
    orientation: XYZW
    angular_velocity: XYZ
    linear_acceleration: XYZ


class UInt8View(NamedTuple):
    """std_msgs/UInt8: ``data``."""

    data: int


class JoyView(NamedTuple):
    """sensor_msgs/Joy without its buttons: ``header``, ``axes``."""

    header: HeaderView
    axes: tuple


def _cdr_body(data):
    """Return (struct byte-order character, body after the encapsulation) of plain CDR bytes."""
    data = bytes(data)
    if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
        raise ValueError(f'not a plain CDR message (encapsulation {data[:2].hex() or "none"})')
    return ('<' if data[1] == 1 else '>'), memoryview(data)[4:]


def _stamped_doubles(data, count):
    """Return (HeaderView, ``count`` float64 after it) of a CDR message Header + float64s."""
    endian, body = _cdr_body(data)
    size = len(body)
    if size < 12:
        raise ValueError(f'truncated header ({size} bytes)')
    sec, nanosec, length = struct.unpack_from(endian + 'iII', body, 0)
    if length < 1 or 12 + length > size:
        raise ValueError(f'frame_id length {length} does not fit the {size}-byte message')
    frame_id = bytes(body[12:11 + length]).decode('utf-8', errors='replace')
    offset = (12 + length + 7) & ~7
    if offset + 8 * count > size:
        raise ValueError(f'truncated: {count} float64 need {offset + 8 * count} bytes, '
                         f'got {size}')
    values = struct.unpack_from(f'{endian}{count}d', body, offset)
    return HeaderView(StampView(sec, nanosec), frame_id), values


def decode_point_stamped(data):
    """Return the :class:`PointStampedView` of a CDR-serialized geometry_msgs/PointStamped.

    The ``decode_*`` functions are for raw subscriptions: a few struct reads instead of the
    middleware's conversion into a Python message (for sensor_msgs/Imu that builds three numpy
    covariance arrays no callback reads). They read plain CDR (XCDR1, either byte order).

    Raises:
        ValueError: with the reason, for a truncated or inconsistent message.
    """
    header, values = _stamped_doubles(data, 3)
    return PointStampedView(header, XYZ(*values))


def decode_vector3_stamped(data):
    """Return the :class:`Vector3StampedView` of a CDR geometry_msgs/Vector3Stamped."""
    header, values = _stamped_doubles(data, 3)
    return Vector3StampedView(header, XYZ(*values))


def decode_quaternion_stamped(data):
    """Return the :class:`QuaternionStampedView` of a CDR geometry_msgs/QuaternionStamped."""
    header, values = _stamped_doubles(data, 4)
    return QuaternionStampedView(header, XYZW(*values))


def decode_imu(data):
    """Return the :class:`ImuView` of a CDR sensor_msgs/Imu (the covariances are skipped).

    Layout after the header: orientation (4), its covariance (9), angular velocity (3), its
    covariance (9), linear acceleration (3), its covariance (9) float64.
    """
    header, v = _stamped_doubles(data, 37)
    return ImuView(header, XYZW(*v[0:4]), XYZ(*v[13:16]), XYZ(*v[25:28]))


def decode_uint8(data):
    """Return the :class:`UInt8View` of a CDR std_msgs/UInt8."""
    _, body = _cdr_body(data)
    if len(body) < 1:
        raise ValueError('truncated: no data byte')
    return UInt8View(body[0])


def decode_joy_view(data):
    """Return the :class:`JoyView` of a CDR sensor_msgs/Joy (see :func:`decode_joy`)."""
    sec, nanosec, axes = decode_joy(data)
    return JoyView(HeaderView(StampView(sec, nanosec), ''), axes)


#: Encapsulation of the CDR the ``encode_*`` functions write: plain CDR, little endian.
CDR_LE = b'\x00\x01\x00\x00'


class StampedEncoder:
    """CDR writer of a message made of a std_msgs/Header and fixed-size fields.

    ``frame_id``: the header's frame (fixed per encoder); ``fields``: the struct format of what
    follows the header (e.g. ``'4d'`` for a QuaternionStamped), aligned to ``align`` bytes
    (8 for float64 fields, 4 for 32-bit ones). :meth:`encode` returns the serialized message,
    which a publisher sends as it is (``publisher.publish(data)``): the sim's telemetry skips
    building a Python message and the middleware's conversion of it (measured: 15 us a
    PointStamped that way, 7 us packed and published raw). The tests compare every encoder
    with rclpy's own serialization.
    """

    def __init__(self, frame_id, fields, align=8):
        """Precompute the struct of the header (with ``frame_id``) and ``fields``."""
        self._frame = frame_id.encode('utf-8') + b'\0'
        offset = 12 + len(self._frame)
        padding = (-offset) % align
        self._struct = struct.Struct(f'<4siII{len(self._frame)}s{padding}x{fields}')

    def encode(self, nanoseconds, *values):
        """Return the CDR bytes of the message stamped ``nanoseconds`` (int, >= 0) [ns]."""
        return self._struct.pack(CDR_LE, nanoseconds // _NANO, nanoseconds % _NANO,
                                 len(self._frame), self._frame, *values)


_CLOCK = struct.Struct('<4siI')
_UINT8 = struct.Struct('<4sB3x')  # padded to 4 bytes, as Fast CDR writes it
_FLOAT32 = struct.Struct('<4sf')


def encode_clock(nanoseconds):
    """Return the CDR bytes of a rosgraph_msgs/Clock at ``nanoseconds`` (int, >= 0) [ns]."""
    return _CLOCK.pack(CDR_LE, nanoseconds // _NANO, nanoseconds % _NANO)


def encode_uint8(value):
    """Return the CDR bytes of a std_msgs/UInt8."""
    return _UINT8.pack(CDR_LE, value)


def encode_float32(value):
    """Return the CDR bytes of a std_msgs/Float32 (``value`` rounded to float32)."""
    return _FLOAT32.pack(CDR_LE, value)


def encode_joy(nanoseconds, frame_id, axes):
    """Return the CDR bytes of a sensor_msgs/Joy with ``axes`` (float32) and no buttons."""
    frame = frame_id.encode('utf-8') + b'\0'
    padding = (-(12 + len(frame))) % 4
    return struct.pack(f'<4siII{len(frame)}s{padding}xI{len(axes)}fI', CDR_LE,
                       nanoseconds // _NANO, nanoseconds % _NANO, len(frame), frame,
                       len(axes), *axes, 0)


def decode_joy(data):
    """Return (stamp sec, stamp nanosec, axes tuple) of a CDR-serialized sensor_msgs/Joy.

    For a subscription that takes raw messages, so that a malformed one is reported by the node
    that drops it (the middleware's own deserialisation error names no node). Understands plain
    CDR (XCDR1, either byte order, as ROS 2 middlewares publish); other encapsulations raise.

    Raises:
        ValueError: with the reason, for a truncated or inconsistent message.
    """
    data = bytes(data)
    if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
        raise ValueError(f'not a plain CDR message (encapsulation {data[:2].hex() or "none"})')
    endian = '<' if data[1] == 1 else '>'
    body = memoryview(data)[4:]
    size = len(body)

    def uint32(offset, what):
        if offset + 4 > size:
            raise ValueError(f'truncated before {what} ({size} bytes)')
        return struct.unpack_from(endian + 'I', body, offset)[0]

    if size < 8:
        raise ValueError(f'truncated header ({size} bytes)')
    sec, nanosec = struct.unpack_from(endian + 'iI', body, 0)
    length = uint32(8, 'frame_id')
    offset = 12 + length
    if offset > size:
        raise ValueError(f'frame_id length {length} exceeds the {size}-byte message')
    offset = (offset + 3) & ~3
    count = uint32(offset, 'axes')
    offset += 4
    if offset + 4 * count > size:
        raise ValueError(f'axes length {count} exceeds the {size}-byte message')
    axes = struct.unpack_from(f'{endian}{count}f', body, offset)
    offset += 4 * count
    buttons = uint32(offset, 'buttons')
    if offset + 4 + 4 * buttons > size:
        raise ValueError(f'buttons length {buttons} exceeds the {size}-byte message')
    return sec, nanosec, axes


def _pad(offset, align):
    """Return the padding [bytes] that aligns ``offset`` to ``align``."""
    return (-offset) % align


def _string_field(offset, text):
    """Return (struct format, its bytes, the offset after) of a CDR string at ``offset``."""
    data = text.encode('utf-8') + b'\0'
    padding = _pad(offset, 4)
    return f'{padding}xI{len(data)}s', data, offset + padding + 4 + len(data)


class OdometryEncoder:
    """CDR writer of a nav_msgs/Odometry with fixed frames and zero covariances.

    :meth:`encode` takes the 13 floats of ``conversions.odometry_values``; the bytes are what
    rclpy serializes from the ``conversions.state_to_odometry`` message of the same state.
    """

    def __init__(self, frame_id, child_frame_id):
        """Precompute the struct of the header, the child frame and the pose and twist."""
        self._frame = frame_id.encode('utf-8') + b'\0'
        child_format, self._child, offset = _string_field(12 + len(self._frame),
                                                          child_frame_id)
        self._struct = struct.Struct(f'<4siII{len(self._frame)}s{child_format}'
                                     f'{_pad(offset, 8)}x7d288x6d288x')

    def encode(self, nanoseconds, values):
        """Return the CDR bytes stamped ``nanoseconds`` (int, >= 0) [ns] of the 13 values."""
        return self._struct.pack(CDR_LE, nanoseconds // _NANO, nanoseconds % _NANO,
                                 len(self._frame), self._frame, len(self._child), self._child,
                                 *values)


class ReferenceEncoder:
    """CDR writer of the one-point MultiDOFJointTrajectory of ``conversions.reference_to_msg``."""

    def __init__(self, frame_id, joint_name=REFERENCE_JOINT_NAME):
        """Precompute the struct of the header, the joint name and the one point."""
        self._frame = frame_id.encode('utf-8') + b'\0'
        offset = 12 + len(self._frame)
        padding = _pad(offset, 4)
        joint_format, self._joint, offset = _string_field(offset + padding + 4, joint_name)
        points = _pad(offset, 4)
        offset += points + 8      # the point count, the transform count
        transform = _pad(offset, 8)
        # The transform (7 float64) ends 8-aligned; each twist follows a count and 4 bytes.
        self._struct = struct.Struct(f'<4siII{len(self._frame)}s{padding}xI{joint_format}'
                                     f'{points}xII{transform}x7dI4x6dI4x6diI')

    def encode(self, reference, nanoseconds):
        """Return the CDR bytes of ``reference`` stamped ``nanoseconds`` (int, >= 0) [ns]."""
        px, py, pz = reference.position
        vx, vy, vz = reference.velocity
        ax, ay, az = reference.acceleration
        half_yaw = 0.5 * reference.yaw
        return self._struct.pack(
            CDR_LE, nanoseconds // _NANO, nanoseconds % _NANO, len(self._frame), self._frame,
            1, len(self._joint), self._joint, 1, 1,
            float(px), float(py), float(pz), 0.0, 0.0, math.sin(half_yaw), math.cos(half_yaw),
            1, float(vx), float(vy), float(vz), 0.0, 0.0, float(reference.yaw_rate),
            1, float(ax), float(ay), float(az), 0.0, 0.0, float(reference.yaw_acceleration),
            0, 0)


def encode_setpoint_joy(nanoseconds, setpoint):
    """Return the CDR bytes of ``conversions.setpoint_to_joy``'s Joy (frame ''), stamped [ns].

    Raises:
        OverflowError: for a finite axis beyond float32 (rclpy refuses that Joy too).
    """
    return encode_joy(nanoseconds, '', setpoint.to_axes())


def encode_float64_array(values, label):
    """Return the CDR bytes of a std_msgs/Float64MultiArray: ``values``, one dimension.

    The dimension is ``label`` with size and stride ``len(values)``, data_offset 0.
    """
    text = label.encode('utf-8') + b'\0'
    count = len(values)
    offset = 8 + len(text)
    padding = _pad(offset, 4)
    offset += padding + 16
    return struct.pack(f'<4sII{len(text)}s{padding}xIIII{_pad(offset, 8)}x{count}d', CDR_LE,
                       1, len(text), text, count, count, 0, count, *values)


class PoseView(NamedTuple):
    """geometry_msgs/Pose: ``position``, ``orientation``."""

    position: XYZ
    orientation: XYZW


class TwistView(NamedTuple):
    """geometry_msgs/Twist: ``linear``, ``angular``."""

    linear: XYZ
    angular: XYZ


class CovarianceView(NamedTuple):
    """The pose or twist of a geometry_msgs/PoseWithCovariance or TwistWithCovariance."""

    pose: PoseView = None
    twist: TwistView = None


class OdometryView(NamedTuple):
    """nav_msgs/Odometry without its covariances: header, child_frame_id, pose, twist."""

    header: HeaderView
    child_frame_id: str
    pose: CovarianceView
    twist: CovarianceView


class TransformView(NamedTuple):
    """geometry_msgs/Transform: ``translation``, ``rotation``."""

    translation: XYZ
    rotation: XYZW


class TrajectoryPointView(NamedTuple):
    """trajectory_msgs/MultiDOFJointTrajectoryPoint as lists of views."""

    transforms: list
    velocities: list
    accelerations: list
    time_from_start: StampView


class MultiDOFJointTrajectoryView(NamedTuple):
    """trajectory_msgs/MultiDOFJointTrajectory: header, joint_names, points."""

    header: HeaderView
    joint_names: list
    points: list


class _Reader:
    """Bounds-checked reads from the body of a plain CDR message (see :func:`_cdr_body`)."""

    def __init__(self, data):
        self.endian, self.body = _cdr_body(data)
        self.size = len(self.body)
        self.offset = 0

    def take(self, fmt, size, align, what):
        """Return the ``fmt`` values of ``size`` bytes at the next ``align``-ed offset."""
        offset = self.offset + _pad(self.offset, align)
        if offset + size > self.size:
            raise ValueError(f'truncated before {what} ({self.size} bytes)')
        self.offset = offset + size
        return struct.unpack_from(self.endian + fmt, self.body, offset)

    def count(self, item_size, what):
        """Return a sequence length that fits in what is left (items of >= ``item_size``)."""
        count, = self.take('I', 4, 4, what)
        if count * item_size > self.size - self.offset:
            raise ValueError(f'{what} length {count} exceeds the {self.size}-byte message')
        return count

    def string(self, what):
        """Return a CDR string."""
        length = self.count(1, what)
        if length < 1:
            raise ValueError(f'{what} length 0 (no terminating NUL)')
        start = self.offset
        self.offset += length
        return bytes(self.body[start:start + length - 1]).decode('utf-8', errors='replace')

    def header(self):
        """Return the :class:`HeaderView` at the start of the body."""
        sec, nanosec = self.take('iI', 8, 4, 'the stamp')
        return HeaderView(StampView(sec, nanosec), self.string('frame_id'))


def decode_odometry(data):
    """Return the :class:`OdometryView` of a CDR nav_msgs/Odometry (covariances skipped).

    ``odometry_to_state`` reads it as it reads the message.

    Raises:
        ValueError: with the reason, for a truncated or inconsistent message.
    """
    reader = _Reader(data)
    header = reader.header()
    child = reader.string('child_frame_id')
    pose = reader.take('7d288x', 344, 8, 'the pose')
    twist = reader.take('6d288x', 336, 8, 'the twist')
    return OdometryView(header, child,
                        CovarianceView(pose=PoseView(XYZ(*pose[:3]), XYZW(*pose[3:]))),
                        CovarianceView(twist=TwistView(XYZ(*twist[:3]), XYZ(*twist[3:]))))


def _twists(reader, what):
    """Return the list of :class:`TwistView` of a CDR sequence of geometry_msgs/Twist."""
    twists = []
    for _ in range(reader.count(48, what)):
        values = reader.take('6d', 48, 8, what)
        twists.append(TwistView(XYZ(*values[:3]), XYZ(*values[3:])))
    return twists


def decode_reference(data):
    """Return the :class:`MultiDOFJointTrajectoryView` of a CDR MultiDOFJointTrajectory.

    ``msg_to_reference`` reads it as it reads the message.

    Raises:
        ValueError: with the reason, for a truncated or inconsistent message.
    """
    reader = _Reader(data)
    header = reader.header()
    one = _one_point(reader)
    if one is not None:
        return MultiDOFJointTrajectoryView(header, *one)
    joint_names = [reader.string('joint_names') for _ in range(reader.count(5, 'joint_names'))]
    points = []
    for _ in range(reader.count(20, 'points')):
        transforms = []
        for _ in range(reader.count(56, 'transforms')):
            values = reader.take('7d', 56, 8, 'transforms')
            transforms.append(TransformView(XYZ(*values[:3]), XYZW(*values[3:])))
        velocities = _twists(reader, 'velocities')
        accelerations = _twists(reader, 'accelerations')
        time_from_start = StampView(*reader.take('iI', 8, 4, 'time_from_start'))
        points.append(TrajectoryPointView(transforms, velocities, accelerations,
                                          time_from_start))
    return MultiDOFJointTrajectoryView(header, joint_names, points)


#: (byte order, offset after the header modulo 8, joint name length) -> the struct of the rest
#: of a one-joint, one-point MultiDOFJointTrajectory with one of each (ReferenceEncoder's).
_ONE_POINT = {}


def _one_point(reader):
    """Return (joint_names, points) of the one-point layout read in one unpack, or None."""
    start = reader.offset + _pad(reader.offset, 4)
    if start + 8 > reader.size:
        return None
    joints, length = struct.unpack_from(reader.endian + 'II', reader.body, start)
    key = (reader.endian, start % 8, length)
    layout = _ONE_POINT.get(key)
    if layout is None and joints == 1 and 0 < length <= reader.size:
        offset = start + 8 + length
        points = _pad(offset, 4)
        transform = _pad(offset + points + 8, 8)
        layout = _ONE_POINT[key] = struct.Struct(
            f'{reader.endian}8x{length}s{points}xII{transform}x7dI4x6dI4x6diI')
    if joints != 1 or layout is None or start + layout.size != reader.size:
        return None
    v = layout.unpack_from(reader.body, start)
    if v[1:3] != (1, 1) or v[10] != 1 or v[17] != 1 or not v[0].endswith(b'\0'):
        return None
    name = v[0][:-1].decode('utf-8', errors='replace')
    point = TrajectoryPointView(
        [TransformView(XYZ(*v[3:6]), XYZW(*v[6:10]))], [TwistView(XYZ(*v[11:14]), XYZ(*v[14:17]))],
        [TwistView(XYZ(*v[18:21]), XYZ(*v[21:24]))], StampView(v[24], v[25]))
    return [name], [point]


def decode_wrench_stamped(data):
    """Return (HeaderView, force (x, y, z), torque (x, y, z)) of a CDR WrenchStamped."""
    header, values = _stamped_doubles(data, 6)
    return header, values[:3], values[3:]


def decode_float64_array(data):
    """Return the ``data`` tuple of a CDR std_msgs/Float64MultiArray (layout skipped).

    Raises:
        ValueError: with the reason, for a truncated or inconsistent message.
    """
    reader = _Reader(data)
    for _ in range(reader.count(13, 'layout.dim')):
        reader.string('layout.dim label')
        reader.take('II', 8, 4, 'layout.dim size')
    reader.take('I', 4, 4, 'layout.data_offset')
    count = reader.count(8, 'data')
    return reader.take(f'{count}d', 8 * count, 8 if count else 1, 'data')
