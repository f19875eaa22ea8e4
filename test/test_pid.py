"""Cascaded PID baseline: gain validation, anti-windup, closed loop, controller contract."""

import math

import numpy as np
import pytest

from quadrnn_ros.common.params import load_vehicle
from quadrnn_ros.common.state import State
from quadrnn_ros.common.trajectory import Hover, Reference
from quadrnn_ros.control.contract import Limits
from quadrnn_ros.control.pid import CascadedPID, PIDGains
from quadrnn_ros.tools.scenarios import build_controller, SCENARIOS
from quadrnn_ros.tools.sim import simulate


def _ref(position=(0.0, 0.0, 1.0), yaw=0.0):
    zero = np.zeros(3)
    return Reference(np.array(position, dtype=float), zero, zero, zero, yaw)


def _tilt(out):
    """Angle [rad] between the commanded thrust axis and the vertical (ZYX Euler)."""
    return math.acos(min(1.0, math.cos(out.roll) * math.cos(out.pitch)))


@pytest.mark.parametrize('field, value', [
    ('pos_p', -0.95), ('pos_p', 0.0), ('vel_p', (1.8, math.nan, 4.0)), ('att_p', math.inf),
    ('rate_p', (17.0, 17.0, 0.0)), ('max_rate', -1.0), ('vel_i', -0.4), ('vel_d', math.nan),
    ('vel_i_limit', -1.0), ('rate_i', (1.0, -1.0, 1.0)), ('rate_d', -0.1),
    ('rate_i_limit', math.nan), ('vel_d_cutoff', 0.0), ('rate_d_cutoff', -20.0),
    ('max_velocity_xy', 0.0), ('max_velocity_up', math.nan), ('max_velocity_down', -1.0),
    ('pos_p', (1.0, 2.0)), ('vel_p', 'fast'),
])
def test_bad_gain_raises_value_error_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        PIDGains(**{field: value})


def test_gains_broadcast_and_mapping():
    gains = PIDGains(pos_p=1.2, rate_i=0.0)
    assert gains.pos_p == (1.2, 1.2, 1.2)
    assert gains.rate_i == (0.0, 0.0, 0.0)
    nominal = load_vehicle('m100')
    pid = CascadedPID(nominal, gains={'vel_p': (2.0, 2.0, 5.0)})
    assert pid.gains.vel_p == (2.0, 2.0, 5.0)
    with pytest.raises(ValueError, match='unknown PID gain'):
        CascadedPID(nominal, gains={'vel_pp': 1.0})
    with pytest.raises(ValueError, match='max_dt'):
        CascadedPID(nominal, max_dt=0.0)


def test_defaults_are_px4_multicopter_defaults():
    g = PIDGains()
    assert g.pos_p == (0.95, 0.95, 1.0)            # MPC_XY_P, MPC_Z_P
    assert g.vel_p == (1.8, 1.8, 4.0)              # MPC_XY_VEL_P_ACC, MPC_Z_VEL_P_ACC
    assert g.vel_i == (0.4, 0.4, 2.0)              # MPC_XY_VEL_I_ACC, MPC_Z_VEL_I_ACC
    assert g.vel_d == (0.2, 0.2, 0.0)              # MPC_XY_VEL_D_ACC, MPC_Z_VEL_D_ACC
    assert g.att_p == (6.5, 6.5, 2.8)              # MC_ROLL_P, MC_PITCH_P, MC_YAW_P


def test_velocity_integrator_frozen_while_saturated():
    nominal = load_vehicle('m100')
    limits = Limits(thrust_min=2.0, thrust_max=25.0, tilt_max=math.radians(10.0))
    pid = CascadedPID(nominal, limits=limits)
    state = State.hover((0.0, 0.0, 0.0))
    ref = _ref((50.0, -50.0, 10.0))       # far away: tilt and thrust limits active
    for k in range(2000):                 # 2 s at 1 kHz, the vehicle held still
        out = pid.update(k * 1e-3, state, ref)
        assert out.info['saturated']
    np.testing.assert_array_equal(pid.velocity_integral, np.zeros(3))
    assert _tilt(out) <= limits.tilt_max + 1e-9
    assert out.u[0] <= limits.thrust_max + 1e-9


def test_velocity_integrator_clamped_when_not_saturated():
    nominal = load_vehicle('m100')
    gains = PIDGains(vel_i=(20.0, 20.0, 20.0), vel_i_limit=(0.5, 0.5, 1.0))
    pid = CascadedPID(nominal, gains=gains)
    state = State.hover((0.0, 0.0, 1.0))
    ref = _ref((0.1, -0.1, 1.1))          # small error: no limit active
    for k in range(3000):
        out = pid.update(k * 1e-3, state, ref)
        assert not out.info['saturated']
        assert np.all(np.abs(pid.velocity_integral) <= np.array(gains.vel_i_limit) + 1e-12)
    np.testing.assert_allclose(pid.velocity_integral, [0.5, -0.5, 1.0])


def test_rate_integrator_frozen_while_torque_saturated():
    nominal = load_vehicle('m100')
    limits = Limits.for_vehicle(nominal)
    limits = Limits(limits.thrust_min, limits.thrust_max, limits.tilt_max, (1e-3, 1e-3, 1e-3))
    pid = CascadedPID(nominal, limits=limits)
    state = State(np.zeros(3), np.zeros(3), np.array([0.3, -0.3, 0.0]), np.zeros(3))
    for k in range(500):
        out = pid.update(k * 1e-3, state, _ref((0.0, 0.0, 0.0), yaw=1.0))
        assert out.info['torque_saturated']
        assert np.all(np.abs(out.u[1:]) <= 1e-3 + 1e-15)
    np.testing.assert_array_equal(pid.rate_integral, np.zeros(3))


@pytest.mark.parametrize('vehicle, rotor_limits', [('m100', True), ('literature', False)])
def test_hover_step_converges_with_the_exact_model(vehicle, rotor_limits):
    plant = load_vehicle(vehicle)
    limits = Limits.for_vehicle(plant)
    if not rotor_limits:
        limits = Limits(limits.thrust_min, limits.thrust_max, limits.tilt_max,
                        (math.inf,) * 3)
    pid = CascadedPID(plant, limits=limits)     # nominal = plant: no model error
    target = Hover((0.5, -0.3, 1.0), yaw=0.3)
    result = simulate(plant, pid, target, 15.0, initial_state=State.hover((0, 0, 0), 0.0),
                      rotor_limits=rotor_limits)
    assert math.isnan(result.diverged_at)
    final = result.state[-1]
    np.testing.assert_allclose(final[0:3], [0.5, -0.3, 1.0], atol=0.01)
    assert abs(final[8] - 0.3) < 0.01
    assert np.all(np.abs(final[3:6]) < 0.01)


def test_contract_outputs_finite_and_within_limits():
    nominal = load_vehicle('m100').scaled(-0.2, -0.2, -0.2)
    limits = Limits.for_vehicle(nominal)
    pid = CascadedPID(nominal, limits=limits)
    assert pid.name == 'pid'
    assert pid.weights_max_abs() == 0.0
    rng = np.random.default_rng(7)
    for k in range(400):
        state = State(rng.uniform(-20, 20, 3), rng.uniform(-10, 10, 3),
                      rng.uniform(-0.8, 0.8, 3), rng.uniform(-5, 5, 3))
        ref = Reference(rng.uniform(-20, 20, 3), rng.uniform(-5, 5, 3),
                        rng.uniform(-5, 5, 3), np.zeros(3), float(rng.uniform(-3, 3)))
        out = pid.update(0.01 * k, state, ref)
        assert np.all(np.isfinite(out.u))
        assert limits.thrust_min - 1e-9 <= out.u[0] <= limits.thrust_max + 1e-9
        assert np.all(np.abs(out.u[1:]) <= np.array(limits.torque_max) + 1e-9)
        assert _tilt(out) <= limits.tilt_max + 1e-9
        assert out.yaw == pytest.approx(ref.yaw)


def test_non_finite_input_raises_and_reset_clears_state():
    nominal = load_vehicle('m100')
    pid = CascadedPID(nominal)
    state = State.hover((0.0, 0.0, 0.0))
    for k in range(100):
        pid.update(k * 1e-3, state, _ref((1.0, 1.0, 1.0)))
    assert np.any(pid.velocity_integral != 0.0)
    bad = State(np.array([0.0, math.nan, 0.0]), np.zeros(3), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match='state.position'):
        pid.update(0.2, bad, _ref())
    with pytest.raises(ValueError, match='t must be finite'):
        pid.update(math.inf, state, _ref())
    pid.reset()
    np.testing.assert_array_equal(pid.velocity_integral, np.zeros(3))
    np.testing.assert_array_equal(pid.rate_integral, np.zeros(3))


def test_scenario_factory_builds_it_with_nominal_model_and_limits():
    pid = build_controller('pid', SCENARIOS['lemniscate'])
    assert isinstance(pid, CascadedPID)
    plant = load_vehicle('m100')
    assert pid.nominal.mass == pytest.approx(0.8 * plant.mass)
    assert math.isinf(build_controller('pid', SCENARIOS['regulation']).limits.torque_max[0])
