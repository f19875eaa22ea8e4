"""Attitude conventions shared by the whole package.

Frames: the world frame is ENU (x east, y north, z up); the body frame is FLU
(x forward, y left, z up). Attitude is given by ZYX Euler angles
``(roll phi, pitch theta, yaw psi)`` in radians, so that a body vector ``v_b``
maps to the world as ``R(phi, theta, psi) @ v_b`` with
``R = Rz(psi) @ Ry(theta) @ Rx(phi)``. Quaternions are ``(x, y, z, w)``, the
order of ``geometry_msgs/Quaternion``, and rotate body FLU into world ENU: the
convention of DJI's ``/dji_sdk/attitude`` topic.
"""

import math

import numpy as np

_TWO_PI = 2.0 * math.pi


def wrap_angle(angle):
    """Wrap an angle [rad] into [-pi, pi): a float for a Python number, else an array."""
    if isinstance(angle, (float, int)):
        return (angle + math.pi) % _TWO_PI - math.pi
    return (np.asarray(angle) + math.pi) % _TWO_PI - math.pi


def euler_to_matrix(roll, pitch, yaw):
    """Return the 3x3 rotation body FLU -> world ENU for ZYX Euler angles [rad]."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def thrust_direction(roll, pitch, yaw):
    """Return the world ENU unit vector of the body z axis (paper eq. 1, 5-7)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([cr * sp * cy + sr * sy, cr * sp * sy - sr * cy, cr * cp])


def euler_to_quaternion(roll, pitch, yaw):
    """Return the quaternion (x, y, z, w) of ZYX Euler angles [rad]."""
    cr, sr = math.cos(roll / 2.0), math.sin(roll / 2.0)
    cp, sp = math.cos(pitch / 2.0), math.sin(pitch / 2.0)
    cy, sy = math.cos(yaw / 2.0), math.sin(yaw / 2.0)
    return np.array([
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ])


def quaternion_to_euler(x, y, z, w):
    """Return ZYX Euler angles (roll, pitch, yaw) [rad] of a quaternion (x, y, z, w).

    The quaternion need not be normalised; a zero or non-finite quaternion
    raises ``ValueError``.
    """
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(norm) or norm < 1e-9:
        raise ValueError(f'quaternion must be finite and non-zero, got {(x, y, z, w)}')
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sin_pitch = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    pitch = math.asin(sin_pitch)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def euler_rates_to_body_rates(roll, pitch, euler_rates):
    """Map ZYX Euler-angle rates [rad/s] to body FLU angular velocity (p, q, r) [rad/s]."""
    dphi, dtheta, dpsi = euler_rates
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    return np.array([
        dphi - sp * dpsi,
        cr * dtheta + sr * cp * dpsi,
        -sr * dtheta + cr * cp * dpsi,
    ])


def body_rates_to_euler_rates(roll, pitch, body_rates):
    """Map body FLU angular velocity (p, q, r) [rad/s] to ZYX Euler-angle rates [rad/s].

    Singular at pitch = +-90 deg; the tilt limits keep the vehicle far from it.
    """
    p, q, r = body_rates
    cr, sr = math.cos(roll), math.sin(roll)
    cp, tp = math.cos(pitch), math.tan(pitch)
    return np.array([
        p + sr * tp * q + cr * tp * r,
        cr * q - sr * r,
        (sr * q + cr * r) / cp,
    ])
