"""Tests of quadrnn_ros.control.backstepping: backstepping laws, desired attitude, command filter.

Sign convention (method notes): e1 = x1 - x1d, e2 = e1_dot + K1 e1; V2 = 0.5|e1|^2 +
0.5|e2|^2 and, with the lumped uncertainty known exactly, V2_dot = -e1'K1e1 - e2'K2e2
(plus -e2' chi e2 with the robust term). ENU world frame, SI units.
"""

import math
import types

import numpy as np
import pytest

from quadrnn_ros.common.params import load_vehicle
from quadrnn_ros.common.rotations import thrust_direction
from quadrnn_ros.common.state import ATT, RATE, State, STATE_SIZE
from quadrnn_ros.common.trajectory import Hover, Reference
from quadrnn_ros.control.backstepping import (AttitudeBackstepping, AttitudeGains,
                                              BacksteppingController, CommandFilter,
                                              PositionBackstepping, PositionGains)
from quadrnn_ros.control.contract import Limits, thrust_vector_to_attitude, validate_inputs
from quadrnn_ros.control.rnn import RNNConfig, RNNObserver
from quadrnn_ros.plant.model import QuadrotorModel

WIDE = Limits(thrust_min=0.1, thrust_max=1e3, tilt_max=math.radians(75.0))
GAINS = PositionGains(k1=(1.5, 2.0, 2.5), k2=(3.0, 2.5, 4.0), chi=(0.5, 1.0, 1.5), gamma=1.0)


class KnownDisturbance:
    """Observer stand-in that knows the lumped uncertainty exactly (D_hat = D, Delta = 0)."""

    def __init__(self, d):
        self.d = np.asarray(d, dtype=float)
        self.delta = np.zeros(3)
        self.calls = 0

    def estimate(self, _x):
        return self.d.copy()

    def update(self, _error, _dt, adapt=True):
        self.calls += 1
        return self.delta

    def reset(self):
        self.calls = 0


def _reference(t):
    """Smooth reference x1d(t) [m] with its first two derivatives."""
    pos = np.array([math.sin(t), math.cos(0.5 * t), 1.0 + 0.2 * math.sin(2.0 * t)])
    vel = np.array([math.cos(t), -0.5 * math.sin(0.5 * t), 0.4 * math.cos(2.0 * t)])
    acc = np.array([-math.sin(t), -0.25 * math.cos(0.5 * t), -0.8 * math.sin(2.0 * t)])
    return pos, vel, acc


def _closed_loop(law, params, d_true, x0, duration=6.0, dt=1e-3):
    """RK4 of x1_dot = x2, x2_dot = f + D + u_p/m with u_p from ``law`` at every stage.

    Returns the times, V2 along the run, and the worst mismatch between V2_dot (computed
    from the closed-loop derivative) and its predicted value -e1'K1e1 - e2'(K2 + chi)e2.
    """
    m = params.mass
    rho = np.array(params.damping_translational)
    gravity = np.array([0.0, 0.0, -params.gravity])
    k1, k2 = np.array(law.gains.k1), np.array(law.gains.k2)
    chi = np.array(law.gains.chi) if law.robust else np.zeros(3)
    worst = [0.0]
    saturated = [False]

    def deriv(x, t):
        pos, vel = x[:3], x[3:]
        ref_p, ref_v, ref_a = _reference(t)
        cmd = law.update(0.0, pos, vel, ref_p, ref_v, ref_a, 0.3)
        saturated[0] |= cmd.saturated
        acc = -rho * vel / m + gravity + d_true + cmd.u_p / m
        e1, e1_dot = pos - ref_p, vel - ref_v
        e2 = e1_dot + k1 * e1
        assert np.allclose(cmd.e1, e1) and np.allclose(cmd.e2, e2)
        e2_dot = acc - ref_a + k1 * e1_dot
        v_dot = e1 @ e1_dot + e2 @ e2_dot
        predicted = -e1 @ (k1 * e1) - e2 @ ((k2 + chi) * e2)
        worst[0] = max(worst[0], abs(v_dot - predicted) / max(1e-12, abs(predicted)))
        return np.concatenate([vel, acc])

    def lyapunov(x, t):
        ref_p, ref_v, _ = _reference(t)
        e1 = x[:3] - ref_p
        e2 = x[3:] - ref_v + k1 * e1
        return 0.5 * (e1 @ e1 + e2 @ e2)

    x = np.asarray(x0, dtype=float).copy()
    steps = int(round(duration / dt))
    times = np.arange(steps + 1) * dt
    values = [lyapunov(x, 0.0)]
    for k in range(steps):
        t = times[k]
        s1 = deriv(x, t)
        s2 = deriv(x + 0.5 * dt * s1, t + 0.5 * dt)
        s3 = deriv(x + 0.5 * dt * s2, t + 0.5 * dt)
        s4 = deriv(x + dt * s3, t + dt)
        x = x + dt / 6.0 * (s1 + 2.0 * s2 + 2.0 * s3 + s4)
        values.append(lyapunov(x, times[k + 1]))
    assert not saturated[0], 'a limit was hit: the check needs the unconstrained law'
    return times, np.array(values), worst[0]


def _x0_with_error():
    ref_p, ref_v, _ = _reference(0.0)
    return np.concatenate([ref_p + [0.5, -0.3, 0.4], ref_v + [0.2, 0.1, -0.3]])


def _assert_lyapunov_decreases(times, values, rate):
    assert values[0] > 0.1
    increases = np.diff(values)
    assert increases.max() <= 1e-12 * values[0], f'V2 rose by {increases.max():.3e}'
    # V2_dot <= -2 min(K) V2, so V2(t) <= V2(0) exp(-2 min(K) t) (up to RK4 error).
    assert np.all(values <= values[0] * np.exp(-2.0 * rate * times) * (1.0 + 1e-9) + 1e-15)
    assert values[-1] < 1e-6 * values[0]


@pytest.mark.parametrize('vehicle', ['m100', 'literature'])
def test_nominal_lyapunov_classical_law(vehicle):
    params = load_vehicle(vehicle)
    law = PositionBackstepping(params, GAINS, WIDE, observer=None)
    times, values, worst = _closed_loop(law, params, np.zeros(3), _x0_with_error())
    assert worst < 1e-9
    _assert_lyapunov_decreases(times, values, min(min(GAINS.k1), min(GAINS.k2)))


@pytest.mark.parametrize('robust', [False, True])
def test_nominal_lyapunov_with_a_known_constant_disturbance(robust):
    params = load_vehicle('m100')
    d_true = np.array([0.6, -0.4, 0.8])  # m/s^2
    stub = KnownDisturbance(d_true)
    law = PositionBackstepping(params, GAINS, WIDE, observer=stub, robust=robust)
    assert law.robust == robust
    times, values, worst = _closed_loop(law, params, d_true, _x0_with_error())
    assert stub.calls > 0
    assert worst < 1e-9
    _assert_lyapunov_decreases(times, values, min(min(GAINS.k1), min(GAINS.k2)))


def test_an_unknown_disturbance_does_raise_v2():
    """Control experiment: the same disturbance, not fed to the law, pushes V2 up from 0."""
    params = load_vehicle('m100')
    d_true = np.array([0.6, -0.4, 0.8])
    law = PositionBackstepping(params, GAINS, WIDE, observer=KnownDisturbance(np.zeros(3)))
    ref_p, ref_v, _ = _reference(0.0)
    _, values, _ = _closed_loop(law, params, d_true, np.concatenate([ref_p, ref_v]),
                                duration=2.0)
    assert values[0] == 0.0
    assert values.max() > 1e-3


def test_nominal_lyapunov_attitude_law_on_the_plant_model():
    """V4 = 0.5|e3|^2 + 0.5|e4|^2 never increases: plant = controller model, Jr = 0.

    The desired attitude is constant and the command filter starts on it, so the filter
    outputs zero rates; the plant is QuadrotorModel's rotational equation.
    """
    params = load_vehicle('m100')
    params = type(params)(**{**params.to_dict(), 'rotor_inertia': 0.0})
    model = QuadrotorModel(params, rotor_limits=False)
    gains = AttitudeGains(m1=(6.0, 7.0, 4.0), m2=(9.0, 8.0, 6.0), beta=0.0)
    law = AttitudeBackstepping(params, gains, WIDE, observer=None)
    desired = np.array([0.1, -0.15, 0.4])
    law.filter.reset(desired)
    m1 = np.array(gains.m1)

    def deriv(x):
        command = law.update(0.0, x[ATT], x[RATE], desired)
        assert np.allclose(command.desired, desired)
        u = (params.hover_thrust, *command.torque)
        return model.derivative(x, u, 0.0)

    def lyapunov(x):
        e3 = x[ATT] - desired
        e4 = x[RATE] + m1 * e3
        return 0.5 * (e3 @ e3 + e4 @ e4)

    x = np.zeros(STATE_SIZE)
    x[ATT] = (-0.3, 0.25, -0.2)
    x[RATE] = (0.5, -0.8, 0.6)
    dt = 1e-3
    values = [lyapunov(x)]
    for _ in range(3000):
        k1 = deriv(x)
        k2 = deriv(x + 0.5 * dt * k1)
        k3 = deriv(x + 0.5 * dt * k2)
        k4 = deriv(x + dt * k3)
        x = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        values.append(lyapunov(x))
    values = np.array(values)
    assert np.diff(values).max() <= 1e-12 * values[0]
    assert values[-1] < 1e-8 * values[0]


def test_classical_controller_at_hover_commands_weight_and_no_torque():
    params = load_vehicle('m100')
    ctrl = BacksteppingController(params, adaptive=False, limits=Limits.for_vehicle(params))
    state = State.hover((1.0, 2.0, 3.0), yaw=0.4)
    ref = Hover((1.0, 2.0, 3.0), yaw=0.4).sample(0.0)
    for t in (0.0, 0.01, 0.02):
        out = ctrl.update(t, state, ref)
        assert out.u[0] == pytest.approx(params.hover_thrust, rel=1e-12)
        assert np.allclose(out.u[1:], 0.0, atol=1e-12)
        assert out.roll == pytest.approx(0.0, abs=1e-12)
        assert out.pitch == pytest.approx(0.0, abs=1e-12)
        assert out.yaw == pytest.approx(0.4)


def test_position_error_sign_moves_the_vehicle_back():
    """Vehicle 1 m east of the set-point at rest: the law tilts the thrust towards west."""
    params = load_vehicle('m100')
    law = PositionBackstepping(params, GAINS, WIDE, observer=None)
    cmd = law.update(0.0, np.array([1.0, 0.0, 2.0]), np.zeros(3), np.array([0.0, 0.0, 2.0]),
                     np.zeros(3), np.zeros(3), 0.0)
    assert cmd.e1 == pytest.approx([1.0, 0.0, 0.0])
    assert cmd.u_p[0] < 0.0
    assert thrust_direction(cmd.roll, cmd.pitch, 0.0)[0] < 0.0
    assert cmd.pitch < 0.0  # at yaw 0, negative pitch tilts the thrust towards -x


def test_saturation_freezes_the_position_observer():
    params = load_vehicle('m100')
    obs = RNNObserver(RNNConfig(seed=0))
    law = PositionBackstepping(params, GAINS, Limits.for_vehicle(params), observer=obs)
    before = obs.v.copy()
    cmd = law.update(0.01, np.array([30.0, 0.0, 2.0]), np.zeros(3), np.array([0.0, 0.0, 2.0]),
                     np.zeros(3), np.zeros(3), 0.0)
    assert cmd.saturated
    assert np.array_equal(obs.v, before)
    cmd = law.update(0.01, np.array([0.05, 0.0, 2.0]), np.zeros(3), np.array([0.0, 0.0, 2.0]),
                     np.zeros(3), np.zeros(3), 0.0)
    assert not cmd.saturated
    assert not np.array_equal(obs.v, before)
    law.adapt = False
    frozen = obs.v.copy()
    law.update(0.01, np.array([0.05, 0.0, 2.0]), np.zeros(3), np.array([0.0, 0.0, 2.0]),
               np.zeros(3), np.zeros(3), 0.0)
    assert np.array_equal(obs.v, frozen)


# -- desired attitude (eq. 48-50) --------------------------------------------------------

def test_thrust_vector_to_attitude_within_limits():
    limits = Limits(thrust_min=1.0, thrust_max=100.0, tilt_max=math.radians(40.0))
    rng = np.random.default_rng(0)
    for _ in range(100):
        yaw = rng.uniform(-math.pi, math.pi)
        uz = rng.uniform(10.0, 40.0)
        tilt = rng.uniform(0.0, math.radians(35.0))
        heading = rng.uniform(-math.pi, math.pi)
        u_p = np.array([uz * math.tan(tilt) * math.cos(heading),
                        uz * math.tan(tilt) * math.sin(heading), uz])
        u1, roll, pitch, out, saturated = thrust_vector_to_attitude(u_p, yaw, limits)
        assert not saturated
        assert u1 == pytest.approx(np.linalg.norm(u_p), rel=1e-12)
        assert np.allclose(out, u_p, rtol=1e-12)
        assert np.allclose(u1 * thrust_direction(roll, pitch, yaw), u_p, atol=1e-10)
        # eq. 49, 50 written out
        sy, cy = math.sin(yaw), math.cos(yaw)
        assert roll == pytest.approx(math.asin((u_p[0] * sy - u_p[1] * cy) / u1), abs=1e-12)
        assert pitch == pytest.approx(math.atan2(u_p[0] * cy + u_p[1] * sy, u_p[2]),
                                      abs=1e-12)


def test_tilt_limit_keeps_direction_and_vertical_part():
    limits = Limits(thrust_min=1.0, thrust_max=100.0, tilt_max=math.radians(30.0))
    for yaw in (0.0, 0.8, -2.5):
        u_p = np.array([12.0, -7.0, 10.0])
        u1, roll, pitch, out, saturated = thrust_vector_to_attitude(u_p, yaw, limits)
        assert saturated
        assert out[2] == pytest.approx(10.0)
        assert out[1] / out[0] == pytest.approx(-7.0 / 12.0)
        assert out[0] > 0.0
        tilt = math.acos(math.cos(roll) * math.cos(pitch))
        assert tilt == pytest.approx(limits.tilt_max, abs=1e-12)
        assert np.allclose(u1 * thrust_direction(roll, pitch, yaw), out, atol=1e-10)


def test_thrust_is_clamped_to_its_limits():
    limits = Limits(thrust_min=2.0, thrust_max=50.0, tilt_max=math.radians(30.0))
    u1, roll, pitch, out, saturated = thrust_vector_to_attitude([3.0, 4.0, 200.0], 0.0, limits)
    assert saturated and u1 == pytest.approx(50.0)
    assert np.linalg.norm(out) == pytest.approx(50.0)
    assert out[1] / out[0] == pytest.approx(4.0 / 3.0)
    u1, _, _, out, saturated = thrust_vector_to_attitude([0.0, 0.0, 0.5], 0.0, limits)
    assert saturated and u1 == pytest.approx(2.0)


@pytest.mark.parametrize('u_p,sign', [((3.0, 0.0, -5.0), 1.0), ((-3.0, 0.0, -5.0), -1.0),
                                      ((2.0, 0.0, 0.0), 1.0), ((0.0, 0.0, -5.0), 0.0)])
def test_downward_or_zero_uz_cannot_flip_the_attitude(u_p, sign):
    limits = Limits(thrust_min=2.0, thrust_max=50.0, tilt_max=math.radians(30.0))
    u1, roll, pitch, out, saturated = thrust_vector_to_attitude(np.array(u_p), 0.0, limits)
    assert saturated
    assert out[2] > 0.0
    assert limits.thrust_min - 1e-12 <= u1 <= limits.thrust_max
    assert abs(pitch) <= limits.tilt_max + 1e-12 and abs(roll) <= limits.tilt_max + 1e-12
    assert math.copysign(1.0, pitch) == sign or (sign == 0.0 and pitch == 0.0)
    assert np.allclose(u1 * thrust_direction(roll, pitch, 0.0), out, atol=1e-10)


# -- command filter -----------------------------------------------------------------------

def test_command_filter_converges_to_a_step_without_overshoot():
    filt = CommandFilter(30.0)
    filt.reset(np.zeros(3))
    target = np.array([1.0, -0.5, 0.2])
    history = []
    for _ in range(1000):
        x, xd, _ = filt.update(target, 1e-3)
        history.append(x)
    history = np.array(history)
    assert np.allclose(x, target, atol=1e-9) and np.allclose(xd, 0.0, atol=1e-8)
    # critically damped: monotone approach, never past the target
    assert np.all(np.diff(history[:, 0]) >= 0.0) and history[:, 0].max() <= 1.0
    assert np.all(np.diff(history[:, 1]) <= 0.0) and history[:, 1].min() >= -0.5


def test_command_filter_derivatives_match_finite_differences():
    dt = 1e-4
    filt = CommandFilter(20.0)
    filt.reset(np.zeros(3))
    xs, xds, xdds = [], [], []
    for k in range(3000):
        t = k * dt
        target = np.array([1.0, math.sin(3.0 * t), -0.5])
        x, xd, xdd = filt.update(target, dt)
        xs.append(x)
        xds.append(xd)
        xdds.append(xdd)
    xs, xds, xdds = np.array(xs), np.array(xds), np.array(xdds)
    fd_v = (xs[2:] - xs[:-2]) / (2.0 * dt)
    fd_a = (xds[2:] - xds[:-2]) / (2.0 * dt)
    assert np.abs(fd_v - xds[1:-1]).max() < 1e-3 * np.abs(xds).max()
    assert np.abs(fd_a - xdds[1:-1]).max() < 2e-2 * np.abs(xdds).max()


def test_command_filter_is_exact_for_a_held_input_and_stable_at_large_steps():
    target = np.array([0.4, -0.2, 1.0])
    one, ten = CommandFilter(30.0), CommandFilter(30.0)
    one.reset(np.zeros(3))
    ten.reset(np.zeros(3))
    x1, xd1, _ = one.update(target, 0.05)
    for _ in range(10):
        x10, xd10, _ = ten.update(target, 0.005)
    assert np.allclose(x1, x10, atol=1e-12) and np.allclose(xd1, xd10, atol=1e-10)

    big = CommandFilter(30.0)
    big.reset(np.zeros(3))
    worst = 0.0
    for _ in range(20):
        x, xd, xdd = big.update(target, 0.5)  # wn dt = 15
        worst = max(worst, np.abs(x).max())
        assert np.all(np.isfinite(xdd))
    assert worst <= 1.0 + 1e-12
    assert np.allclose(x, target, atol=1e-9)


def test_command_filter_wraps_angles_the_short_way():
    filt = CommandFilter(10.0, size=1)
    filt.reset(np.array([3.1]))
    previous = 3.1
    for _ in range(2000):
        x, _, _ = filt.update(np.array([-3.1]), 1e-3)
        assert x[0] >= previous - 1e-12  # moves up through +pi, never back through 0
        previous = x[0]
    residual = (x[0] - (-3.1) + math.pi) % (2.0 * math.pi) - math.pi
    assert abs(residual) < 1e-6


def test_command_filter_starts_on_its_first_input():
    filt = CommandFilter(30.0)
    x, xd, xdd = filt.update(np.array([0.1, 0.2, 0.3]), 0.01)
    assert np.allclose(x, [0.1, 0.2, 0.3]) and np.allclose(xd, 0.0) and np.allclose(xdd, 0.0)
    with pytest.raises(ValueError, match='bandwidth'):
        CommandFilter(0.0)


# -- bad input -----------------------------------------------------------------------------

@pytest.mark.parametrize('field,value', [('k1', 0.0), ('k1', -1.0), ('k2', (1.0, 0.0, 1.0)),
                                         ('k2', math.nan), ('chi', -0.5), ('k1', math.inf)])
def test_bad_position_gains_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        PositionGains(**{field: value})


@pytest.mark.parametrize('field,value', [('m1', 0.0), ('m2', -2.0), ('beta', -1.0),
                                         ('m1', (1.0, 1.0, math.nan)),
                                         ('filter_bandwidth', 0.0),
                                         ('filter_bandwidth', math.inf)])
def test_bad_attitude_gains_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        AttitudeGains(**{field: value})


@pytest.mark.parametrize('field,value', [('thrust_min', 0.0), ('thrust_max', 1.0),
                                         ('tilt_max', 0.0), ('tilt_max', 2.0),
                                         ('torque_max', (1.0, 0.0, 1.0))])
def test_bad_limits_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        Limits(**{field: value})


@pytest.mark.parametrize('cls,field,value', [
    (PositionGains, 'k1', (1.0, 2.0)), (PositionGains, 'k2', 'fast'),
    (PositionGains, 'chi', (1.0, 1.0, 1.0, 1.0)), (AttitudeGains, 'm1', (8.0, 8.0)),
    (AttitudeGains, 'beta', 'none'), (Limits, 'torque_max', (1.0, 2.0)),
])
def test_malformed_gains_name_the_field(cls, field, value):
    """Wrong length or not a number (a YAML or ROS-parameter typo) is refused by name too."""
    with pytest.raises(ValueError, match=field):
        cls(**{field: value})


def test_bad_vehicle_for_the_controller_names_the_field():
    params = load_vehicle('m100').to_dict()
    for field, value in (('mass', 0.0), ('mass', -1.0), ('inertia', (0.1, 0.0, 0.1))):
        with pytest.raises(ValueError, match=field):
            type(load_vehicle('m100'))(**{**params, field: value})


def test_fewer_than_one_neuron_is_refused():
    with pytest.raises(ValueError, match='neurons'):
        BacksteppingController(load_vehicle('m100'), position_rnn=RNNConfig(neurons=0))


@pytest.mark.parametrize('field', ['position', 'velocity', 'euler', 'euler_rate'])
@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_non_finite_state_names_the_field(field, bad):
    state = State.hover((0.0, 0.0, 1.0))
    value = getattr(state, field).copy()
    value[1] = bad
    setattr(state, field, value)
    with pytest.raises(ValueError, match=f'state.{field}'):
        state.validate()
    with pytest.raises(ValueError, match=f'state.{field}'):
        validate_inputs(0.0, state, Hover((0.0, 0.0, 1.0)).sample(0.0))


@pytest.mark.parametrize('field', ['position', 'velocity', 'acceleration', 'jerk'])
def test_non_finite_reference_names_the_field(field):
    good = {'position': np.zeros(3), 'velocity': np.zeros(3), 'acceleration': np.zeros(3),
            'jerk': np.zeros(3), 'yaw': 0.0}
    for bad in (math.nan, math.inf):
        vector = np.zeros(3)
        vector[2] = bad
        with pytest.raises(ValueError, match=field):
            Reference(**{**good, field: vector})


@pytest.mark.parametrize('field', ['yaw', 'yaw_rate', 'yaw_acceleration'])
def test_non_finite_reference_yaw_names_the_field(field):
    with pytest.raises(ValueError, match=field):
        Reference(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3),
                  **{'yaw': 0.0, field: math.nan})


def test_validate_inputs_checks_time_and_an_unvalidated_reference():
    state = State.hover()
    good = Hover((0.0, 0.0, 1.0)).sample(0.0)
    validate_inputs(0.0, state, good)
    with pytest.raises(ValueError, match='t must'):
        validate_inputs(math.nan, state, good)
    # A duck-typed reference (not a Reference, so not validated on construction).
    fields = {'position': np.zeros(3), 'velocity': np.zeros(3), 'acceleration': np.zeros(3),
              'jerk': np.zeros(3), 'yaw': 0.0}
    for name in ('position', 'velocity', 'acceleration'):
        vector = np.zeros(3)
        vector[0] = math.nan
        ref = types.SimpleNamespace(**{**fields, name: vector})
        with pytest.raises(ValueError, match=f'ref.{name}'):
            validate_inputs(0.0, state, ref)
    with pytest.raises(ValueError, match='ref.yaw'):
        validate_inputs(0.0, state, types.SimpleNamespace(**{**fields, 'yaw': math.inf}))
