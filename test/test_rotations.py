"""Tests of quadrnn_ros.common.rotations (ENU world, FLU body, ZYX Euler, quaternions x y z w)."""

import math

import numpy as np
import pytest

from quadrnn_ros.common.rotations import (body_rates_to_euler_rates, euler_rates_to_body_rates,
                                          euler_to_matrix, euler_to_quaternion,
                                          quaternion_to_euler, thrust_direction, wrap_angle)


def _random_euler(rng, count, pitch_max=1.5):
    return np.column_stack([rng.uniform(-math.pi, math.pi, count),
                            rng.uniform(-pitch_max, pitch_max, count),
                            rng.uniform(-math.pi, math.pi, count)])


def _quat_matrix(x, y, z, w):
    """Rotation matrix of a unit quaternion (Hamilton, active, body -> world)."""
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_matrix_is_rz_ry_rx_and_thrust_direction_its_third_column():
    rng = np.random.default_rng(0)
    for roll, pitch, yaw in _random_euler(rng, 50):
        expected = _rz(yaw) @ _ry(pitch) @ _rx(roll)
        assert np.allclose(euler_to_matrix(roll, pitch, yaw), expected, atol=1e-14)
        assert np.allclose(thrust_direction(roll, pitch, yaw), expected[:, 2], atol=1e-14)


def test_quaternion_euler_round_trip():
    rng = np.random.default_rng(1)
    for roll, pitch, yaw in _random_euler(rng, 200):
        q = euler_to_quaternion(roll, pitch, yaw)
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-14)
        assert np.allclose(_quat_matrix(*q), euler_to_matrix(roll, pitch, yaw), atol=1e-13)
        back = quaternion_to_euler(*q)
        assert np.allclose(back, (roll, pitch, yaw), atol=1e-9)
        # q and -q are the same rotation; an unnormalised quaternion is accepted.
        assert np.allclose(quaternion_to_euler(*(-3.0 * q)), (roll, pitch, yaw), atol=1e-9)


def test_euler_quaternion_round_trip_from_random_quaternions():
    rng = np.random.default_rng(2)
    for _ in range(200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q2 = euler_to_quaternion(*quaternion_to_euler(*q))
        assert min(np.abs(q2 - q).max(), np.abs(q2 + q).max()) < 1e-9


@pytest.mark.parametrize('euler,quat', [
    ((math.pi / 2, 0.0, 0.0), (math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))),
    ((0.0, math.pi / 2, 0.0), (0.0, math.sqrt(0.5), 0.0, math.sqrt(0.5))),
    ((0.0, 0.0, math.pi / 2), (0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5))),
    ((0.0, 0.0, math.pi), (0.0, 0.0, 1.0, 0.0)),
    ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),
])
def test_known_quaternions(euler, quat):
    assert np.allclose(euler_to_quaternion(*euler), quat, atol=1e-15)


def test_known_combined_rotation():
    """Check roll 30, pitch 20, yaw 45 deg: q = q_z(yaw) q_y(pitch) q_x(roll)."""
    roll, pitch, yaw = math.radians(30.0), math.radians(20.0), math.radians(45.0)

    def mul(a, b):
        ax, ay, az, aw = a
        bx, by, bz, bw = b
        return np.array([aw * bx + ax * bw + ay * bz - az * by,
                         aw * by - ax * bz + ay * bw + az * bx,
                         aw * bz + ax * by - ay * bx + az * bw,
                         aw * bw - ax * bx - ay * by - az * bz])

    qx = (math.sin(roll / 2), 0.0, 0.0, math.cos(roll / 2))
    qy = (0.0, math.sin(pitch / 2), 0.0, math.cos(pitch / 2))
    qz = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
    expected = mul(qz, mul(qy, qx))
    assert np.allclose(euler_to_quaternion(roll, pitch, yaw), expected, atol=1e-15)
    # Body x (forward) after yaw 90 deg alone points north (ENU +y).
    assert np.allclose(euler_to_matrix(0.0, 0.0, math.pi / 2) @ [1, 0, 0], [0, 1, 0],
                       atol=1e-15)


@pytest.mark.parametrize('quat', [(0.0, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0),
                                  (0.0, math.inf, 0.0, 1.0)])
def test_bad_quaternion_is_refused(quat):
    with pytest.raises(ValueError, match='quaternion'):
        quaternion_to_euler(*quat)


def test_body_euler_rates_round_trip():
    rng = np.random.default_rng(3)
    for roll, pitch, _ in _random_euler(rng, 100, pitch_max=1.4):
        rates = rng.normal(size=3)
        body = euler_rates_to_body_rates(roll, pitch, rates)
        assert np.allclose(body_rates_to_euler_rates(roll, pitch, body), rates, atol=1e-12)
        assert np.allclose(euler_rates_to_body_rates(roll, pitch,
                                                     body_rates_to_euler_rates(roll, pitch,
                                                                               rates)),
                           rates, atol=1e-12)


def test_body_rates_match_the_derivative_of_the_rotation():
    """skew(pqr) = R^T dR/dt, with dR/dt by central differences along the Euler rates."""
    rng = np.random.default_rng(4)
    h = 1e-6
    for roll, pitch, yaw in _random_euler(rng, 30, pitch_max=1.3):
        rates = rng.normal(size=3)
        angles = np.array([roll, pitch, yaw])
        r_dot = (euler_to_matrix(*(angles + h * rates))
                 - euler_to_matrix(*(angles - h * rates))) / (2.0 * h)
        omega = euler_to_matrix(*angles).T @ r_dot
        pqr = np.array([omega[2, 1], omega[0, 2], omega[1, 0]])
        assert np.allclose(euler_rates_to_body_rates(roll, pitch, rates), pqr, atol=1e-8)


def test_wrap_angle():
    assert wrap_angle(0.0) == 0.0
    assert wrap_angle(math.pi) == pytest.approx(-math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(-math.pi)
    assert wrap_angle(1.5 * math.pi) == pytest.approx(-0.5 * math.pi)
    assert wrap_angle(-1.5 * math.pi) == pytest.approx(0.5 * math.pi)
    assert wrap_angle(7.0 * math.pi + 0.25) == pytest.approx(-math.pi + 0.25)
    angles = np.linspace(-20.0, 20.0, 1001)
    wrapped = wrap_angle(angles)
    assert wrapped.shape == angles.shape
    assert np.all(wrapped >= -math.pi) and np.all(wrapped < math.pi)
    assert np.allclose(np.sin(wrapped), np.sin(angles)) \
        and np.allclose(np.cos(wrapped), np.cos(angles))
    inside = np.linspace(-3.1, 3.1, 11)
    assert np.allclose(wrap_angle(inside), inside, atol=1e-15)
