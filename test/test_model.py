"""Tests of quadrnn_ros.plant.model: the plant (paper eq. 1, 2), its mixer and its RK4 step.

Frames: ENU world, FLU body, ZYX Euler angles; the state is POS, VEL, ATT, RATE (see the
module docstring). Rotor 1 front-left, 2 front-right, 3 back-right, 4 back-left.
"""

import math

import numpy as np
import pytest

from quadrnn_ros.common.params import load_vehicle, VehicleParams
from quadrnn_ros.common.rotations import euler_to_matrix
from quadrnn_ros.common.state import ATT, POS, RATE, State, STATE_SIZE, VEL
from quadrnn_ros.plant.model import Mixer, QuadrotorModel


def _params(**changes):
    """Return a vehicle with distinct inertias and no damping or rotor inertia unless given."""
    base = {'mass': 1.5, 'inertia': (1.0, 2.0, 4.0), 'arm_length': 0.25,
            'thrust_coefficient': 2e-5, 'drag_coefficient': 4e-7, 'rotor_inertia': 0.0,
            'damping_translational': (0.0, 0.0, 0.0), 'damping_rotational': (0.0, 0.0, 0.0),
            'rotor_speed_min': 0.0, 'rotor_speed_max': 1200.0}
    base.update(changes)
    return VehicleParams(**base)


class _Sine:
    """Smooth time-varying disturbance: translational(t) [m/s^2], rotational(t) [rad/s^2]."""

    def __init__(self, amplitude, omega):
        self.amplitude, self.omega = amplitude, omega

    def translational(self, t):
        s = self.amplitude * math.sin(self.omega * t)
        return np.array([s, -0.5 * s, 0.3 * s])

    def rotational(self, t):
        c = self.amplitude * math.cos(self.omega * t)
        return np.array([0.2 * c, -0.1 * c, 0.05 * c])

    def at(self, t):
        return tuple(self.translational(t)), tuple(self.rotational(t))


@pytest.mark.parametrize('vehicle', ['m100', 'literature'])
def test_hover_equilibrium_holds_still(vehicle):
    params = load_vehicle(vehicle)
    model = QuadrotorModel(params, rotor_limits=True)
    u, w_bar = model.actuate([params.hover_thrust, 0.0, 0.0, 0.0])
    assert u[0] == pytest.approx(params.hover_thrust, rel=1e-12)
    assert np.allclose(u[1:], 0.0, atol=1e-12)
    x0 = State.hover((1.0, -2.0, 3.0), yaw=0.7).to_vector()
    x = x0.copy()
    dt = 1e-3
    for k in range(1000):
        x = model.step(x, u, w_bar, dt, k * dt)
    assert np.abs(x - x0).max() < 1e-9


def test_hover_needs_m_g_and_a_lighter_thrust_sinks():
    params = load_vehicle('m100')
    model = QuadrotorModel(params, rotor_limits=False)
    x = State.hover().to_vector()
    acc = model.derivative(x, (0.9 * params.hover_thrust, 0.0, 0.0, 0.0), 0.0)
    assert acc[5] == pytest.approx(-0.1 * params.gravity, rel=1e-12)


def test_thrust_direction_is_the_third_column_of_the_rotation():
    params = _params()
    model = QuadrotorModel(params, rotor_limits=False)
    rng = np.random.default_rng(0)
    u1 = 20.0
    for _ in range(25):
        euler = rng.uniform([-1.0, -1.0, -math.pi], [1.0, 1.0, math.pi])
        x = np.zeros(STATE_SIZE)
        x[ATT] = euler
        acc = model.derivative(x, (u1, 0.0, 0.0, 0.0), 0.0)[VEL]
        expected = u1 / params.mass * euler_to_matrix(*euler)[:, 2] - [0, 0, params.gravity]
        assert np.allclose(acc, expected, rtol=0.0, atol=1e-12)


def test_mixer_round_trip_within_limits():
    params = load_vehicle('m100')
    mixer = Mixer(params)
    rng = np.random.default_rng(1)
    for _ in range(50):
        speeds = rng.uniform(params.rotor_speed_min + 1.0, params.rotor_speed_max - 1.0, 4)
        u = mixer.inputs(speeds)
        back = mixer.rotor_speeds(u)
        assert np.allclose(back, speeds, rtol=1e-10, atol=0.0)
        assert np.allclose(mixer.inputs(back), u, rtol=1e-10, atol=1e-12)


def test_mixer_rotor_conventions():
    """u2 grows with rotors 1, 4 (+y side), u3 with 3, 4 (back), u4 with 2, 4 (clockwise)."""
    params = load_vehicle('m100')
    mixer = Mixer(params)
    base = np.full(4, 500.0)
    u0 = mixer.inputs(base)
    for rotors, axis in (((0, 3), 1), ((2, 3), 2), ((1, 3), 3)):
        faster = base.copy()
        faster[list(rotors)] += 10.0
        du = mixer.inputs(faster) - u0
        assert du[axis] > 0.0
        others = [k for k in (1, 2, 3) if k != axis]
        assert np.allclose(du[others], 0.0, atol=1e-12)
    b = params.thrust_coefficient
    assert u0[0] == pytest.approx(4.0 * b * 500.0 ** 2, rel=1e-12)


def test_mixer_saturation_keeps_thrust_then_roll_pitch_and_reduces_yaw_first():
    params = load_vehicle('m100')
    mixer = Mixer(params)
    hover = params.hover_thrust
    full_yaw = params.drag_coefficient * (params.rotor_speed_max ** 2 - 300.0 ** 2)
    roll = 0.2 * params.thrust_coefficient * params.arm_length * 500.0 ** 2

    # Roll alone fits; roll plus a huge yaw does not: roll is kept exactly, yaw cut.
    request = np.array([hover, roll, 0.0, 3.0 * full_yaw])
    out = mixer.inputs(mixer.rotor_speeds(request))
    assert out[0] == pytest.approx(hover, rel=1e-9)
    assert out[1] == pytest.approx(roll, rel=1e-9)
    assert out[2] == pytest.approx(0.0, abs=1e-9)
    assert 0.0 < out[3] < request[3]
    speeds = mixer.rotor_speeds(request)
    assert speeds.min() >= params.rotor_speed_min - 1e-9
    assert speeds.max() <= params.rotor_speed_max + 1e-9
    assert np.isclose(speeds.max(), params.rotor_speed_max) \
        or np.isclose(speeds.min(), params.rotor_speed_min)

    # Roll and pitch too large on their own: thrust kept, their direction kept, no yaw.
    big = 50.0 * params.thrust_coefficient * params.arm_length * 500.0 ** 2
    request = np.array([hover, big, -0.5 * big, 0.1])
    out = mixer.inputs(mixer.rotor_speeds(request))
    assert out[0] == pytest.approx(hover, rel=1e-9)
    assert out[2] / out[1] == pytest.approx(-0.5, rel=1e-9)
    assert 0.0 < out[1] < big
    assert abs(out[3]) < 1e-9

    # Thrust beyond the rotors' maximum: every rotor at full speed, no torque.
    speeds = mixer.rotor_speeds([3.0 * params.max_thrust, 0.0, 0.0, 0.0])
    assert np.allclose(speeds, params.rotor_speed_max)


def test_actuate_without_limits_applies_the_command_as_given():
    params = load_vehicle('m100')
    model = QuadrotorModel(params, rotor_limits=False)
    u_cmd = np.array([3.0 * params.max_thrust, 5.0, -5.0, 2.0])
    u, _ = model.actuate(u_cmd)
    assert np.array_equal(u, u_cmd)
    limited, _ = QuadrotorModel(params, rotor_limits=True).actuate(u_cmd)
    assert limited[0] <= params.max_thrust * (1.0 + 1e-12)


def _rk4_run(model, x0, u, w_bar, dt, duration, disturbance):
    x = x0.copy()
    steps = int(round(duration / dt))
    for k in range(steps):
        x = model.step(x, u, w_bar, dt, k * dt, wind=(1.0, -0.5, 0.2), disturbance=disturbance)
    return x


def test_rk4_is_fourth_order_on_a_smooth_trajectory():
    params = load_vehicle('m100')
    model = QuadrotorModel(params, rotor_limits=False)
    x0 = np.zeros(STATE_SIZE)
    x0[VEL] = (1.0, -0.5, 0.3)
    x0[ATT] = (0.1, -0.2, 0.3)
    x0[RATE] = (0.8, -0.6, 0.5)
    u = np.array([1.05 * params.hover_thrust, 0.02, -0.015, 0.01])
    disturbance = _Sine(amplitude=1.0, omega=3.0)  # time-varying: checks the stage times
    duration = 1.0
    reference = _rk4_run(model, x0, u, 80.0, 1e-4, duration, disturbance)
    errors = [np.abs(_rk4_run(model, x0, u, 80.0, dt, duration, disturbance) - reference).max()
              for dt in (0.04, 0.02, 0.01)]
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert errors[2] > 1e-11  # above the reference's own error and rounding
    for ratio in ratios:
        assert 13.0 < ratio < 19.0, f'RK4 error ratios {ratios} (errors {errors})'


def test_gyroscopic_torque_sign():
    """Module docstring: w_bar = w1 + w3 - w2 - w4 is the rotors' spin along body +z.

    Rotors 1 and 3 spin counter-clockwise seen from above (u4 falls when they speed up,
    their reaction torque is clockwise), so their angular momentum is Jr w_bar e_z and the
    gyroscopic torque on the body is -omega x (Jr w_bar e_z): -Jr/Jx theta_dot w_bar on
    roll, +Jr/Jy phi_dot w_bar on pitch, nothing on yaw.
    """
    params = _params(rotor_inertia=2e-4)
    model = QuadrotorModel(params, rotor_limits=False)
    speeds = np.array([520.0, 500.0, 520.0, 500.0])
    w_bar = Mixer.gyro_speed(speeds)
    assert w_bar == pytest.approx(40.0)
    mixer = model.mixer
    assert mixer.inputs(speeds)[3] < mixer.inputs(np.full(4, 510.0))[3]  # 1, 3 are CCW

    rates = np.array([0.7, -0.4, 0.3])
    x = np.zeros(STATE_SIZE)
    x[RATE] = rates
    u = (params.hover_thrust, 0.0, 0.0, 0.0)
    gyro = model.derivative(x, u, w_bar)[RATE] - model.derivative(x, u, 0.0)[RATE]
    jr, inertia = params.rotor_inertia, np.array(params.inertia)
    expected = -np.cross(rates, [0.0, 0.0, jr * w_bar]) / inertia
    assert np.allclose(gyro, expected, rtol=1e-12, atol=1e-15)
    # w_bar > 0: theta_dot < 0 gives +roll acceleration, phi_dot > 0 gives +pitch.
    assert gyro[0] > 0.0 and gyro[1] > 0.0
    assert gyro[2] == 0.0


def test_rotational_inertia_coupling_terms():
    """Eq. 11: (Jy - Jz)/Jx th' ps', (Jz - Jx)/Jy ph' ps' and (Jx - Jy)/Jz ph' th'."""
    params = _params(inertia=(1.0, 2.0, 4.0))
    model = QuadrotorModel(params, rotor_limits=False)
    dphi, dtheta, dpsi = 0.6, -0.8, 1.1
    x = np.zeros(STATE_SIZE)
    x[RATE] = (dphi, dtheta, dpsi)
    acc = model.derivative(x, (0.0, 0.0, 0.0, 0.0), 0.0)[RATE]
    assert acc[0] == pytest.approx((2.0 - 4.0) / 1.0 * dtheta * dpsi, rel=1e-12)
    assert acc[1] == pytest.approx((4.0 - 1.0) / 2.0 * dphi * dpsi, rel=1e-12)
    assert acc[2] == pytest.approx((1.0 - 2.0) / 4.0 * dphi * dtheta, rel=1e-12)


def test_torques_and_rotational_damping():
    params = _params(damping_rotational=(0.1, 0.2, 0.3))
    model = QuadrotorModel(params, rotor_limits=False)
    x = np.zeros(STATE_SIZE)
    x[RATE] = (0.5, 0.0, 0.0)
    acc = model.derivative(x, (10.0, 0.3, -0.4, 0.2), 0.0)[RATE]
    assert acc == pytest.approx([0.3 / 1.0 - 0.1 * 0.5 / 1.0, -0.4 / 2.0, 0.2 / 4.0],
                                rel=1e-12)


def test_drag_acts_on_the_air_relative_velocity():
    params = _params(damping_translational=(0.3, 0.4, 0.5))
    model = QuadrotorModel(params, rotor_limits=False)
    u = (params.hover_thrust, 0.0, 0.0, 0.0)
    wind = np.array([2.0, -1.0, 0.5])
    rho = np.array(params.damping_translational)

    moving_with_air = np.zeros(STATE_SIZE)
    moving_with_air[VEL] = wind
    acc = model.derivative(moving_with_air, u, 0.0, wind=wind)[VEL]
    assert np.allclose(acc, 0.0, atol=1e-12)

    at_rest = np.zeros(STATE_SIZE)
    acc = model.derivative(at_rest, u, 0.0, wind=wind)[VEL]
    assert np.allclose(acc, rho * wind / params.mass, rtol=1e-12, atol=1e-15)

    still_air = np.zeros(STATE_SIZE)
    still_air[VEL] = wind
    acc = model.derivative(still_air, u, 0.0)[VEL]
    assert np.allclose(acc, -rho * wind / params.mass, rtol=1e-12, atol=1e-15)


def test_disturbances_enter_as_accelerations():
    params = _params()
    model = QuadrotorModel(params, rotor_limits=False)
    x = State.hover().to_vector()
    u = (params.hover_thrust, 0.0, 0.0, 0.0)
    d_p, d_a = np.array([0.1, -0.2, 0.3]), np.array([0.4, -0.5, 0.6])
    acc = model.derivative(x, u, 0.0, d_p=d_p, d_a=d_a)
    assert np.allclose(acc[VEL], d_p, atol=1e-12)
    assert np.allclose(acc[RATE], d_a, atol=1e-12)
    assert np.allclose(acc[POS], 0.0) and np.allclose(acc[ATT], 0.0)


def test_set_mass_changes_the_plant_and_refuses_nonsense():
    params = _params()
    model = QuadrotorModel(params, rotor_limits=False)
    u = (params.hover_thrust, 0.0, 0.0, 0.0)
    model.set_mass(2.0 * params.mass)
    assert model.mass == 2.0 * params.mass
    acc = model.derivative(State.hover().to_vector(), u, 0.0)
    assert acc[5] == pytest.approx(-0.5 * params.gravity, rel=1e-12)
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match='mass'):
            model.set_mass(bad)


def test_state_vector_round_trip_and_hover():
    rng = np.random.default_rng(4)
    vec = rng.normal(size=STATE_SIZE)
    state = State.from_vector(vec)
    assert np.array_equal(state.to_vector(), vec)
    vec[0] = 99.0
    assert state.position[0] != 99.0  # from_vector copies
    hover = State.hover((1.0, 2.0, 3.0), yaw=0.4)
    assert np.array_equal(hover.to_vector(),
                          [1.0, 2.0, 3.0, 0, 0, 0, 0, 0, 0.4, 0, 0, 0])
    hover.validate()
