"""Tests of the controller node's logic, quadrnn_ros.control.supervisor (plain pytest, no ROS).

The closed-loop tests fly the supervisor at 50 Hz against the core's M100 model, with the
drone's attitude loop emulated by the core's attitude backstepping law at 1 kHz.
"""

import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from quadrnn_ros.common import dji
from quadrnn_ros.common.params import load_vehicle
from quadrnn_ros.common.rotations import thrust_direction
from quadrnn_ros.common.state import State
from quadrnn_ros.common.trajectory import Hover, Lemniscate, Reference
from quadrnn_ros.control import reference_shaper
from quadrnn_ros.control.backstepping import AttitudeBackstepping, AttitudeGains, PositionGains
from quadrnn_ros.control.contract import Limits
from quadrnn_ros.control.rnn import RNNConfig
from quadrnn_ros.control.supervisor import (Measurements, MODE_ACTIVE, MODE_DISABLED,
                                            MODE_FAILSAFE, MODE_WAITING, OffboardSupervisor,
                                            Sample, SupervisorConfig)
from quadrnn_ros.plant.model import QuadrotorModel

PERIOD = 0.02
TILT_MAX = math.radians(30.0)
GAINS = PositionGains(k1=2.0, k2=3.0, chi=1.0, gamma=1.0, lead_time=0.0)


def nominal():
    return load_vehicle('m100').scaled(-0.2, -0.2, -0.2)


# The unit tests fix the law they exercise (the paper's gains and adaptation rates, no phase
# lead, stamps trusted) rather than inherit the real-drone defaults.
SETTINGS = {'gains': GAINS, 'rnn': RNNConfig(weight_bound=50.0), 'measurement_delay': 0.0}


def make(**overrides):
    config = SupervisorConfig(**dict(SETTINGS, **overrides))
    supervisor = OffboardSupervisor(nominal(), config)
    return supervisor


def hover_reference(position=(0.0, 0.0, 2.0), yaw=0.0):
    return Hover(position, yaw).sample(0.0)


def measurements(t, position=(0.0, 0.0, 2.0), velocity=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0),
                 status=dji.STATUS_IN_AIR, stamp=None):
    stamp = t if stamp is None else stamp
    return Measurements(position=Sample(np.array(position, dtype=float), stamp),
                        velocity=Sample(np.array(velocity, dtype=float), stamp),
                        euler=Sample(np.array(euler, dtype=float), stamp),
                        euler_rate=Sample(np.zeros(3), stamp),
                        flight_status=Sample(status, stamp))


def tilt(setpoint):
    return math.acos(math.cos(setpoint.roll) * math.cos(setpoint.pitch))


def assert_valid(setpoint, supervisor):
    axes = setpoint.to_axes()
    assert len(axes) == 5 and all(math.isfinite(value) for value in axes)
    if setpoint.flag == dji.BRAKE_FLAG:
        assert setpoint.is_brake
        return
    thrust_map = supervisor.config.thrust_map
    assert setpoint.flag == supervisor.config.flag
    assert thrust_map.min_percent <= setpoint.z <= thrust_map.max_percent
    assert tilt(setpoint) <= supervisor.config.tilt_max + 1e-9


class Plant:
    """M100 model with its attitude loop emulated at 1 kHz (the drone's side of the setpoint)."""

    def __init__(self, position=(0.0, 0.0, 2.0)):
        params = load_vehicle('m100')
        self.model = QuadrotorModel(params)
        self.attitude = AttitudeBackstepping(params, AttitudeGains(8.0, 10.0, 0.0, 30.0),
                                             Limits.for_vehicle(params))
        self.thrust_map = dji.ThrustMap()
        self.x = State.hover(position, 0.0).to_vector()
        self.t = 0.0

    @property
    def state(self):
        return State.from_vector(self.x)

    def fly(self, setpoint, duration, dt=1e-3):
        """Fly ``setpoint`` (angle/thrust mode, or brake: hold level at hover thrust)."""
        if setpoint.flag == dji.BRAKE_FLAG:
            desired, thrust = np.zeros(3), self.model.mass * 9.81
            desired[2] = self.state.euler[2]
        else:
            desired = np.array([setpoint.roll, setpoint.pitch, setpoint.yaw])
            thrust = self.thrust_map.to_newtons(setpoint.z)
        for _ in range(int(round(duration / dt))):
            state = self.state
            torque = self.attitude.update(dt, state.euler, state.euler_rate, desired).torque
            u, w_bar = self.model.actuate(np.array([thrust, *torque]))
            self.x = self.model.step(self.x, u, w_bar, dt, self.t)
            self.t += dt

    def measurements(self, t=None):
        state = self.state
        t = self.t if t is None else t
        return measurements(t, state.position, state.velocity, state.euler)


def test_config_validates_with_a_reason():
    with pytest.raises(ValueError, match='HORIZONTAL_ANGLE'):
        SupervisorConfig(flag=dji.BRAKE_FLAG)
    with pytest.raises(ValueError, match='tilt_max'):
        SupervisorConfig(tilt_max=math.radians(60.0))
    with pytest.raises(ValueError, match='controller'):
        SupervisorConfig(controller='lqr')
    with pytest.raises(ValueError, match='state_timeout'):
        SupervisorConfig(state_timeout=0.001)
    with pytest.raises(ValueError, match='max_reference_jump'):
        SupervisorConfig(max_reference_jump=-1.0)
    assert SupervisorConfig().state_timeout == pytest.approx(3 * PERIOD)
    assert SupervisorConfig(control_rate=25.0).state_timeout == pytest.approx(0.12)


def test_limits_fit_inside_the_thrust_map():
    supervisor = make(thrust_map=dji.ThrustMap(max_percent=40.0))
    assert supervisor.limits.thrust_max == pytest.approx(dji.ThrustMap(max_percent=40.0)
                                                         .max_newtons)
    with pytest.raises(ValueError, match='hover'):
        make(thrust_map=dji.ThrustMap(max_percent=20.0))


def test_engagement_gating():
    supervisor = make()
    ref = Sample(hover_reference(), 0.0)
    result = supervisor.step(0.0, measurements(0.0), ref)
    assert result.setpoint is None and result.diagnostics.mode == MODE_DISABLED
    supervisor.enable()
    result = supervisor.step(0.02, measurements(0.02, status=dji.STATUS_ON_GROUND), ref)
    assert result.setpoint is None and result.diagnostics.mode == MODE_WAITING
    assert 'not in air' in result.diagnostics.reason
    result = supervisor.step(0.04, Measurements(), ref)
    assert result.setpoint is None and result.diagnostics.mode == MODE_WAITING
    result = supervisor.step(0.06, measurements(0.06), ref)
    assert result.diagnostics.mode == MODE_ACTIVE
    assert_valid(result.setpoint, supervisor)
    assert result.setpoint.flag == dji.DEFAULT_FLAG
    supervisor.enable(False)
    assert supervisor.step(0.08, measurements(0.08), ref).setpoint is None
    # Without require_in_air the status is not needed.
    free = make(require_in_air=False)
    free.enable()
    state = measurements(0.0, status=dji.STATUS_ON_GROUND)
    assert free.step(0.0, state, ref).setpoint is not None


def test_enabling_ramps_from_the_current_position():
    supervisor = make()
    supervisor.enable()
    far = Sample(hover_reference((3.0, 0.0, 2.0)), 0.0)
    result = supervisor.step(0.0, measurements(0.0), far)
    # The commanded reference starts at the vehicle, not 3 m away: the first setpoint is the one
    # a reference at the vehicle would give (what is left is the observer's initial estimate).
    np.testing.assert_allclose(result.diagnostics.reference_position, [0.0, 0.0, 2.0])
    assert result.diagnostics.ramping
    here = make()
    here.enable()
    expected = here.step(0.0, measurements(0.0), Sample(hover_reference(), 0.0)).setpoint
    assert result.setpoint == expected
    classical = make(controller='classical')
    classical.enable()
    level = classical.step(0.0, measurements(0.0), far).setpoint
    assert abs(level.roll) < 1e-9 and abs(level.pitch) < 1e-9
    hover = supervisor.config.thrust_map.to_percent(nominal().hover_thrust)
    assert level.z == pytest.approx(hover, abs=0.1)
    # Then it moves towards the target at ramp_speed.
    for k in range(1, 11):
        t = k * PERIOD
        result = supervisor.step(t, measurements(t), Sample(hover_reference((3.0, 0.0, 2.0)), t))
    assert result.diagnostics.reference_position[0] == pytest.approx(10 * PERIOD * 0.5)


def test_a_small_engagement_offset_ramps_out_without_a_velocity_step():
    """A few centimetres (a position-noise sample) ask for cm/s, not a ramp_speed step."""
    supervisor = make(require_in_air=False)
    supervisor.enable()
    reference = Sample(hover_reference((0.05, 0.0, 2.0)), 0.0)
    speeds, previous = [], 0.0
    for k in range(400):
        t = k * PERIOD
        result = supervisor.step(t, measurements(t), reference)
        position = result.diagnostics.reference_position
        if k:
            speeds.append((position[0] - previous) / PERIOD)
        previous = position[0]
    tail = reference_shaper.RAMP_TAIL_TIME
    assert max(speeds) <= 0.05 / tail + 1e-9 < 0.5 * supervisor.config.ramp_speed
    assert speeds[0] == pytest.approx(0.05 * (1.0 - math.exp(-PERIOD / tail)) / PERIOD, rel=1e-6)
    assert not result.diagnostics.ramping and position[0] == pytest.approx(0.05)


@pytest.mark.parametrize('offset', [0.03, 0.3, 1.2])
def test_ramp_time_is_how_long_the_ramp_takes(offset):
    """reference_shaper.ramp_time against the supervisor's own ramp, tick by tick."""
    supervisor = make(require_in_air=False)
    supervisor.enable()
    target = (offset, 0.0, 2.0)
    left, t = 0.01, 0.0
    while True:
        result = supervisor.step(t, measurements(t), Sample(hover_reference(target), t))
        if offset - result.diagnostics.reference_position[0] <= left:
            break
        t += PERIOD
    expected = reference_shaper.ramp_time(offset, supervisor.config.ramp_speed, left)
    assert t == pytest.approx(expected, abs=PERIOD)
    assert reference_shaper.ramp_time(left, supervisor.config.ramp_speed, left) == 0.0


def _engage_leaning(roll, pitch, velocity=(0.0, 0.0, 0.0), **overrides):
    # The warm start is the error-trained observer's (the residual one reads the lean itself).
    overrides.setdefault('observer_training', 'error')
    supervisor = make(require_in_air=False, **overrides)
    supervisor.enable()
    result = supervisor.step(0.0, measurements(0.0, velocity=velocity, euler=(roll, pitch, 0.3)),
                             Sample(hover_reference(yaw=0.3), 0.0))
    return supervisor, result


def test_engaging_a_leaning_hover_starts_delta_at_the_disturbance_it_holds_against():
    roll, pitch = math.radians(3.0), math.radians(-4.0)
    # The real-drone configuration's untrained network outputs zero (no vertical d_hat either).
    supervisor, result = _engage_leaning(
        roll, pitch, rnn=RNNConfig(weight_bound=50.0, zero_output_init=True))
    b3 = np.array(thrust_direction(roll, pitch, 0.3))
    held = -nominal().gravity * b3[:2] / b3[2]
    # The law subtracts d_hat + Delta: together they are the held disturbance.
    diag = result.diagnostics
    np.testing.assert_allclose((diag.uncertainty_estimate + diag.robust_term)[:2], held,
                               atol=1e-9)
    assert supervisor.observer.delta[2] == 0.0
    # So the first command leans as the vehicle does (the ramp starts at the vehicle; the law
    # adds nothing at zero error): no level kick for the slew limiter to soften.
    assert result.setpoint.roll == pytest.approx(roll, abs=1e-4)
    assert result.setpoint.pitch == pytest.approx(pitch, abs=1e-4)
    # Not again on a later engagement: the learned Delta is kept.
    supervisor.observer.delta = np.array([0.1, 0.2, 0.3])
    supervisor.enable(False)
    supervisor.step(1.0, measurements(1.0), None)
    supervisor.enable(True)
    supervisor.step(2.0, measurements(2.0, euler=(roll, pitch, 0.3)), None)
    assert supervisor.observer.delta[:2] == pytest.approx([0.1, 0.2], abs=0.05)


@pytest.mark.parametrize('case', ['switched off', 'moving', 'classical', 'residual'])
def test_no_warm_start_when_off_moving_or_without_a_robust_term(case):
    roll, pitch = math.radians(3.0), math.radians(-4.0)
    if case == 'residual':
        supervisor, result = _engage_leaning(roll, pitch, observer_training='residual')
    elif case == 'switched off':
        supervisor, result = _engage_leaning(roll, pitch, warm_start=False)
    elif case == 'moving':
        supervisor, result = _engage_leaning(roll, pitch, velocity=(0.6, 0.0, 0.0))
    else:
        supervisor, result = _engage_leaning(roll, pitch, controller='classical')
        assert supervisor.observer is None
        return
    np.testing.assert_allclose(supervisor.observer.delta, 0.0, atol=1e-3)


def test_stale_state_brakes_in_the_same_tick_and_freezes_adaptation():
    supervisor = make(require_in_air=False)
    supervisor.enable()
    ref = hover_reference((0.5, 0.0, 2.0))
    for k in range(20):
        t = k * PERIOD
        result = supervisor.step(t, measurements(t), Sample(ref, t))
        assert result.diagnostics.mode == MODE_ACTIVE
    last = 19 * PERIOD
    weights = supervisor.observer.v.copy()
    stale = measurements(0.0, stamp=last)
    # Two periods without state still fly; three brake, in the tick that sees it.
    assert supervisor.step(last + 2 * PERIOD, stale, Sample(ref, last)).diagnostics.mode \
        == MODE_ACTIVE
    weights = supervisor.observer.v.copy()
    result = supervisor.step(last + 3 * PERIOD, stale, Sample(ref, last + 3 * PERIOD))
    assert result.diagnostics.mode == MODE_FAILSAFE and 'stale' in result.diagnostics.reason
    assert result.setpoint.is_brake and result.setpoint.flag == dji.BRAKE_FLAG
    for k in range(4, 10):
        result = supervisor.step(last + k * PERIOD, stale, Sample(ref, last + k * PERIOD))
        assert result.setpoint.is_brake
    np.testing.assert_array_equal(supervisor.observer.v, weights)
    assert supervisor.failsafe_activations == 1


def test_position_is_extrapolated_by_its_age():
    supervisor = make(require_in_air=False, state_timeout=0.1)
    supervisor.enable()
    ref = Sample(hover_reference((0.0, 0.0, 2.0)), 0.0)
    supervisor.step(0.0, measurements(0.0), ref)
    # Position stamped 40 ms ago, moving at 1 m/s east: the law sees x = 0.04 m.
    state = measurements(0.0, velocity=(1.0, 0.0, 0.0), stamp=0.0)
    result = supervisor.step(0.04, state, Sample(hover_reference(), 0.04))
    assert result.diagnostics.position_error[0] == pytest.approx(0.04)


def test_nonfinite_state_brakes_and_nan_never_leaves():
    supervisor = make(require_in_air=False)
    supervisor.enable()
    ref = Sample(hover_reference(), 0.0)
    assert supervisor.step(0.0, measurements(0.0), ref).diagnostics.mode == MODE_ACTIVE
    for k, bad in enumerate([{'position': (math.nan, 0.0, 2.0)},
                             {'velocity': (0.0, math.inf, 0.0)},
                             {'euler': (0.0, 0.0, -math.inf)}], start=1):
        t = k * PERIOD
        result = supervisor.step(t, measurements(t, **bad), Sample(hover_reference(), t))
        assert result.setpoint.is_brake, bad
        assert 'not finite' in result.diagnostics.reason
    bad_stamp = measurements(0.1, stamp=math.nan)
    assert supervisor.step(0.1, bad_stamp, ref).setpoint.is_brake
    assert supervisor.step(math.nan, measurements(0.1), ref).setpoint.is_brake


def test_random_inputs_never_give_a_nonfinite_or_out_of_limit_setpoint():
    rng = np.random.default_rng(4)
    supervisor = make(require_in_air=False)
    supervisor.enable()
    specials = [math.nan, math.inf, -math.inf, 1e300, -1e300, 0.0]
    modes = set()
    for k in range(600):
        t = k * PERIOD
        values = rng.normal(scale=rng.choice([0.1, 10.0, 1e6]), size=(3, 3))
        mask = rng.random(size=values.shape) < 0.05
        values[mask] = rng.choice(specials, size=int(mask.sum()))
        stamp = t - rng.choice([0.0, 0.01, 0.05, 1.0])
        state = measurements(t, values[0], values[1], values[2], stamp=stamp)
        ref = Sample(Lemniscate().sample(t), t - rng.choice([0.0, 0.02, 1.0]))
        result = supervisor.step(t, state, ref)
        modes.add(result.diagnostics.mode)
        if result.setpoint is None:
            # Only before the first valid state: nothing is published while waiting.
            assert result.diagnostics.mode == MODE_WAITING
            assert MODE_ACTIVE not in modes
            continue
        assert_valid(result.setpoint, supervisor)
    assert supervisor.failsafe_activations > 0 and MODE_ACTIVE in modes


def test_reference_missing_hovers_and_stale_reference_is_held():
    supervisor = make(require_in_air=False)
    supervisor.enable()
    start = (1.0, -1.0, 1.5)
    result = supervisor.step(0.0, measurements(0.0, position=start), None)
    assert result.diagnostics.reference_source == 'hover'
    np.testing.assert_allclose(result.diagnostics.reference_position, start)
    # A moving reference, then it stops arriving: after reference_timeout its last point is held
    # with zero velocity and acceleration.
    supervisor = make(require_in_air=False, max_reference_jump=10.0)
    supervisor.enable()
    moving = Reference((0.0, 0.0, 2.0), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    supervisor.step(0.0, measurements(0.0), Sample(moving, 0.0))
    result = supervisor.step(0.2, measurements(0.2), Sample(moving, 0.0))
    assert result.diagnostics.reference_source == 'live'
    assert result.diagnostics.reference_position[0] == pytest.approx(0.2)  # extrapolated
    result = supervisor.step(0.6, measurements(0.6), Sample(moving, 0.0))
    assert result.diagnostics.reference_source == 'held'
    # Held at the last point (0, 0, 2): the commanded position does not jump back beyond the
    # jump limit, it is where the extrapolation had it, then ramps to the held point.
    result2 = supervisor.step(0.62, measurements(0.62), Sample(moving, 0.0))
    assert result2.diagnostics.reference_position[0] <= result.diagnostics.reference_position[0]


def test_reference_jump_is_ramped_not_stepped():
    supervisor = make(require_in_air=False, max_reference_jump=0.5, ramp_speed=1.0)
    supervisor.enable()
    for k in range(5):
        t = k * PERIOD
        supervisor.step(t, measurements(t), Sample(hover_reference(), t))
    t = 5 * PERIOD
    result = supervisor.step(t, measurements(t), Sample(hover_reference((5.0, 0.0, 2.0)), t))
    assert result.diagnostics.ramping
    assert result.diagnostics.reference_position[0] < 0.5
    previous = result.diagnostics.reference_position[0]
    for k in range(6, 30):
        t = k * PERIOD
        result = supervisor.step(t, measurements(t), Sample(hover_reference((5.0, 0.0, 2.0)), t))
        step = result.diagnostics.reference_position[0] - previous
        assert 0.0 < step <= 1.0 * PERIOD + 1e-9
        previous = result.diagnostics.reference_position[0]
        assert_valid(result.setpoint, supervisor)
    # A small jump (below the limit) is passed through.
    small = make(require_in_air=False, max_reference_jump=0.5)
    small.enable()
    small.step(0.0, measurements(0.0), Sample(hover_reference(), 0.0))
    result = small.step(0.02, measurements(0.02), Sample(hover_reference((0.3, 0.0, 2.0)), 0.02))
    assert result.diagnostics.reference_position[0] == pytest.approx(0.3)


def test_yaw_passed_through_and_yaw_rate_mode_clipped():
    supervisor = make(require_in_air=False)
    supervisor.enable()
    result = supervisor.step(0.0, measurements(0.0), Sample(hover_reference(yaw=0.7), 0.0))
    assert result.setpoint.yaw == pytest.approx(0.7)
    rate_flag = dji.VERTICAL_THRUST | dji.HORIZONTAL_ANGLE | dji.YAW_RATE | dji.HORIZONTAL_BODY
    rate = make(require_in_air=False, flag=rate_flag, yaw_rate_max=0.5, yaw_gain=1.0)
    rate.enable()
    result = rate.step(0.0, measurements(0.0), Sample(hover_reference(yaw=3.0), 0.0))
    assert result.setpoint.flag == rate_flag and result.setpoint.yaw == pytest.approx(0.5)
    result = rate.step(0.02, measurements(0.02), Sample(hover_reference(yaw=0.1), 0.02))
    assert result.setpoint.yaw == pytest.approx(0.1)


def test_saturation_freezes_adaptation():
    supervisor = make(require_in_air=False)
    supervisor.enable()
    ref = Sample(hover_reference((50.0, 0.0, 2.0)), 0.0)
    # No tilt slew (bumpless engagement) either: the command saturates at once.
    supervisor = make(require_in_air=False, max_reference_jump=1e3, ramp_speed=1e3,
                      tilt_slew_rate=1e3)
    supervisor.enable()
    supervisor.step(0.0, measurements(0.0), ref)
    weights = supervisor.observer.v.copy()
    # The ramp offset is gone after one tick at 1000 m/s: a 50 m error saturates the tilt.
    for k in range(1, 5):
        result = supervisor.step(k * PERIOD, measurements(k * PERIOD), ref)
        assert result.diagnostics.saturated
        assert tilt(result.setpoint) == pytest.approx(TILT_MAX)
    np.testing.assert_array_equal(supervisor.observer.v, weights)


def test_reset_observer_restores_initial_weights():
    # The error-trained observer learns from e2 alone (the residual one needs IMU samples).
    supervisor = make(require_in_air=False, observer_training='error')
    initial = supervisor.observer.v.copy()
    supervisor.enable()
    for k in range(10):
        t = k * PERIOD
        supervisor.step(t, measurements(t, position=(0.0, 0.0, 1.9)), Sample(hover_reference(), t))
    assert not np.array_equal(supervisor.observer.v, initial)
    supervisor.reset_observer()
    np.testing.assert_array_equal(supervisor.observer.v, initial)
    assert not supervisor.observer.delta.any()


def test_weights_stay_inside_the_projection_bound():
    supervisor = make(require_in_air=False, rnn=RNNConfig(weight_bound=2.5, eta_v=500.0))
    supervisor.enable()
    for k in range(200):
        t = k * PERIOD
        supervisor.step(t, measurements(t, position=(0.0, 0.0, 1.0)), Sample(hover_reference(), t))
    assert supervisor.observer.max_abs_weight() <= 2.5 + 1e-12


@pytest.mark.parametrize('controller', ['rnn', 'pid'])
def test_closed_loop_hover_with_model_error_converges(controller):
    plant = Plant()
    supervisor = make(require_in_air=False, controller=controller)
    supervisor.enable()
    ref = hover_reference((0.5, -0.5, 2.5), yaw=0.3)
    for k in range(500):
        result = supervisor.step(plant.t, plant.measurements(), Sample(ref, plant.t))
        assert_valid(result.setpoint, supervisor)
        plant.fly(result.setpoint, PERIOD)
    np.testing.assert_allclose(plant.state.position, ref.position, atol=0.02)
    assert plant.state.euler[2] == pytest.approx(0.3, abs=0.02)


def test_state_dropout_brakes_then_resumes_without_a_jump():
    plant = Plant()
    supervisor = make(require_in_air=False)
    supervisor.enable()
    trajectory = Lemniscate(amplitude=2.0, period=20.0, altitude=2.0, ramp_time=3.0)
    stale_since = None
    brake_ticks, resumed_tilts = [], []
    for k in range(600):
        t = plant.t
        if 4.0 <= t < 4.1:  # state stops for 100 ms
            if stale_since is None:
                stale_since = t
                frozen = plant.measurements(t - PERIOD)
            state = frozen
        else:
            state = plant.measurements()
        result = supervisor.step(t, state, Sample(trajectory.sample(t), t))
        assert_valid(result.setpoint, supervisor)
        if result.setpoint.is_brake:
            brake_ticks.append(t)
        elif stale_since is not None and t >= 4.1:
            resumed_tilts.append(tilt(result.setpoint))
        plant.fly(result.setpoint, PERIOD)
        if 4.1 <= t < 4.1 + 1.0:
            pass
    assert brake_ticks, 'the stale state never braked'
    # Last fresh stamp was stale_since - PERIOD: brake at 3 periods after it.
    assert brake_ticks[0] - (stale_since - PERIOD) <= 3 * PERIOD + 1e-6
    assert max(brake_ticks) < 4.1 + 1e-6
    assert max(resumed_tilts) <= TILT_MAX + 1e-9
    # Flight resumes: back on the figure within the last seconds.
    error = plant.state.position - trajectory.sample(plant.t).position
    assert np.abs(error).max() < 0.1


# -- property-based: arbitrary measurement streams -----------------------------------------------
_FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=64)
_VECTORS = st.lists(_FLOATS, min_size=3, max_size=3)
_STAMP_OFFSETS = st.sampled_from([0.0, 0.005, 0.03, 0.059, 0.06, 0.2, -0.07, math.nan, math.inf])
_TICK = st.fixed_dictionaries({
    'position': st.one_of(st.none(), _VECTORS),
    'velocity': st.one_of(st.none(), _VECTORS),
    'euler': st.one_of(st.none(), _VECTORS),
    'status': st.one_of(st.none(), st.integers(-5, 300)),
    'age': _STAMP_OFFSETS,
    'reference': st.one_of(st.none(), _VECTORS),
    'reference_age': _STAMP_OFFSETS,
})


@settings(max_examples=60, deadline=None)
@given(ticks=st.lists(_TICK, min_size=1, max_size=40), controller=st.sampled_from(['rnn',
                                                                                  'classical']))
def test_arbitrary_measurements_never_give_an_invalid_setpoint(ticks, controller):
    supervisor = make(controller=controller)
    supervisor.enable()
    for k, tick in enumerate(ticks):
        t = 10.0 + k * PERIOD
        stamp = t - tick['age']

        def sample(value, stamp=stamp):
            return None if value is None else Sample(np.array(value), stamp)

        state = Measurements(position=sample(tick['position']),
                             velocity=sample(tick['velocity']), euler=sample(tick['euler']),
                             flight_status=None if tick['status'] is None
                             else Sample(tick['status'], stamp))
        reference = None
        if tick['reference'] is not None and all(map(math.isfinite, tick['reference'])):
            reference = Sample(Hover(tick['reference'], 0.0).sample(0.0),
                               t - tick['reference_age'])
        result = supervisor.step(t, state, reference)
        if result.setpoint is not None:
            assert_valid(result.setpoint, supervisor)
        for value in (result.diagnostics.position_error, result.diagnostics.thrust_vector):
            assert value.shape == (3,)
    if supervisor.observer is not None:
        assert math.isfinite(supervisor.observer.max_abs_weight())


def test_state_prediction_uses_velocity_differences_and_the_known_delay():
    supervisor = make(require_in_air=False, state_timeout=0.2, measurement_delay=0.05,
                      max_reference_jump=100.0)
    supervisor.enable()
    # Constant acceleration 2 m/s^2 east: x = t^2, v = 2 t. Samples every 20 ms.
    for k in range(30):
        t = k * PERIOD
        state = measurements(t, position=(t * t, 0.0, 2.0), velocity=(2.0 * t, 0.0, 0.0))
        supervisor.step(t, state, Sample(hover_reference((0.0, 0.0, 2.0)), t))
    # The last sample is 40 ms old at the tick; 50 ms more of transport delay: h = 90 ms.
    stamp = 29 * PERIOD
    t = stamp + 0.04
    state = measurements(t, position=(stamp * stamp, 0.0, 2.0), velocity=(2.0 * stamp, 0, 0),
                         stamp=stamp)
    result = supervisor.step(t, state, Sample(hover_reference((0.0, 0.0, 2.0)), t))
    expected = (t + 0.05) ** 2
    assert result.diagnostics.position_error[0] == pytest.approx(expected, rel=1e-3)
    k1 = GAINS.k1[0]
    assert result.diagnostics.velocity_error[0] == pytest.approx(2.0 * (t + 0.05)
                                                                 + k1 * expected, rel=1e-3)
    with pytest.raises(ValueError, match='acceleration_filter_gain'):
        SupervisorConfig(acceleration_filter_gain=1.5)
    with pytest.raises(ValueError, match='measurement_delay'):
        SupervisorConfig(measurement_delay=-0.1)


def _fly_delayed(measurement_delay, delay_ticks=3, duration=12.0):
    """Fly the lemniscate on telemetry that arrives delay_ticks periods late, stamped on arrival.

    Return the largest horizontal error [m] after the first 4 s.
    """
    plant = Plant(position=(0.0, 0.0, 2.0))
    supervisor = make(require_in_air=False, measurement_delay=measurement_delay)
    supervisor.enable()
    trajectory = Lemniscate(amplitude=2.0, period=10.0, altitude=2.0, ramp_time=2.0)
    queue, worst = [], 0.0
    for _ in range(int(duration / PERIOD)):
        t = plant.t
        queue.append(plant.state)
        state = queue.pop(0) if len(queue) > delay_ticks else queue[0]
        sample = measurements(t, state.position, state.velocity, state.euler)  # arrival stamp
        result = supervisor.step(t, sample, Sample(trajectory.sample(t), t))
        assert_valid(result.setpoint, supervisor)
        plant.fly(result.setpoint, PERIOD)
        if t > 4.0:
            error = plant.state.position - trajectory.sample(plant.t).position
            worst = max(worst, float(np.abs(error[:2]).max()))
    return worst


def test_known_measurement_delay_is_compensated():
    compensated = _fly_delayed(measurement_delay=3 * PERIOD)
    uncompensated = _fly_delayed(measurement_delay=0.0)
    assert compensated < 0.05
    assert compensated < 0.5 * uncompensated


def _moving(t, position, velocity=None, rates=(0.0, 0.0, 0.0)):
    """Measurements at ``t`` with fresh stamps; ``position`` as given (maybe stuck).

    The default velocity is about 1 m/s east and, like a live estimate, never repeats.
    """
    if velocity is None:
        velocity = (1.0 + 1e-3 * math.sin(7.0 * t), 0.0, 0.0)
    sample = measurements(t, position=position, velocity=velocity)
    sample.euler_rate = Sample(np.array(rates, dtype=float), t)
    return sample


def test_a_position_stuck_while_moving_brakes_after_the_frozen_timeout():
    supervisor = make(frozen_timeout=0.25)
    supervisor.enable(True)
    reference = Sample(hover_reference((0.0, 0.0, 2.0)), 0.0)
    t = 0.0
    for _ in range(10):   # moving at 1 m/s with a live position: flies
        t += PERIOD
        result = supervisor.step(t, _moving(t, (t, 0.0, 2.0)), reference)
        assert supervisor.mode == MODE_ACTIVE
    stuck_at, stuck = t, (t, 0.0, 2.0)
    modes = []
    while t < stuck_at + 0.5:
        t += PERIOD
        result = supervisor.step(t, _moving(t, stuck), reference)
        assert_valid(result.setpoint, supervisor)
        modes.append((t - stuck_at, supervisor.mode, result.setpoint.is_brake))
    first_brake = min(age for age, mode, brake in modes if brake)
    assert all(mode == MODE_ACTIVE for age, mode, _ in modes if age < 0.25 - 1e-9)
    assert first_brake == pytest.approx(0.26, abs=PERIOD / 2)
    assert 'frozen' in supervisor.step(t + PERIOD, _moving(t + PERIOD, stuck),
                                       reference).diagnostics.reason
    # Braking slows the vehicle: the frozen value must stay untrusted until it changes.
    t += 2 * PERIOD
    slow = supervisor.step(t, _moving(t, stuck, velocity=(0.0, 0.0, 0.0)), reference)
    assert slow.setpoint.is_brake
    t += PERIOD
    live = supervisor.step(t, _moving(t, (stuck[0] + 0.01, 0.0, 2.0),
                                      velocity=(0.0, 0.0, 0.0)), reference)
    assert not live.setpoint.is_brake and supervisor.mode == MODE_ACTIVE


def test_repeated_values_at_rest_are_not_a_stuck_sensor():
    supervisor = make(frozen_timeout=0.1)
    supervisor.enable(True)
    reference = Sample(hover_reference((0.0, 0.0, 2.0)), 0.0)
    for k in range(1, 60):
        t = k * PERIOD
        result = supervisor.step(t, _moving(t, (0.0, 0.0, 2.0), velocity=(0.05, 0.0, 0.0)),
                                 reference)
        assert not result.setpoint.is_brake


def test_an_attitude_stuck_while_turning_brakes_and_zero_disables_the_check():
    for timeout, expect_brake in ((0.1, True), (0.0, False)):
        supervisor = make(frozen_timeout=timeout)
        supervisor.enable(True)
        reference = Sample(hover_reference((0.0, 0.0, 2.0)), 0.0)
        brakes = 0
        for k in range(1, 30):
            t = k * PERIOD
            sample = _moving(t, (0.0, 0.0, 2.0), velocity=(0.0, 0.0, 0.0), rates=(0.3, 0.0, 0.0))
            result = supervisor.step(t, sample, reference)
            brakes += result.setpoint.is_brake
        assert (brakes > 0) == expect_brake


@pytest.mark.parametrize('field, value', [('frozen_timeout', -0.1), ('frozen_timeout', 11.0),
                                          ('frozen_speed', 0.0), ('frozen_rate', -1.0)])
def test_frozen_settings_are_validated(field, value):
    with pytest.raises(ValueError, match=field):
        SupervisorConfig(**{field: value})


def test_a_short_flight_status_gap_does_not_brake_but_a_long_one_does():
    supervisor = make()
    assert supervisor.config.status_timeout == pytest.approx(0.5)
    supervisor.enable(True)
    reference = Sample(hover_reference((0.0, 0.0, 2.0)), 0.0)
    brakes = []
    for k in range(1, 60):
        t = k * PERIOD
        sample = measurements(t, position=(0.0, 0.0, 2.0 + 1e-4 * k))
        sample.flight_status = Sample(dji.STATUS_IN_AIR, min(t, 0.1))  # status stops at 0.1 s
        result = supervisor.step(t, sample, reference)
        brakes.append(result.setpoint.is_brake)
    first = brakes.index(True)
    assert (first + 1) * PERIOD == pytest.approx(0.6, abs=1e-9)  # 0.5 s after the last status
    assert 'flight status' in result.diagnostics.reason
    with pytest.raises(ValueError, match='status_timeout'):
        SupervisorConfig(state_timeout=0.2, status_timeout=0.1)


# -- safe by meaning --------------------------------------------------------------------------
def test_a_thrust_floor_above_hover_or_a_low_ceiling_is_refused():
    # 50 % is 55.6 N by the map, three times the 18.5 N nominal hover: it could never descend.
    with pytest.raises(ValueError, match='thrust floor 55.'):
        make(thrust_map=dji.ThrustMap(min_percent=50.0))
    with pytest.raises(ValueError, match='thrust ceiling'):
        make(thrust_map=dji.ThrustMap(max_percent=25.0))
    assert make(thrust_map=dji.ThrustMap(min_percent=18.0)).limits.thrust_min < 0.7 * 18.5


def test_a_stuck_latch_clears_at_rest_and_reports_the_freeze_duration():
    supervisor = make(frozen_timeout=0.25)
    supervisor.enable(True)
    reference = Sample(hover_reference((0.0, 0.0, 2.0)), 0.0)
    t = 0.0
    stuck = (0.0, 0.0, 2.0)
    reasons = []
    while t < 0.5 - 1e-9:   # 0.5 s at 1 m/s with a frozen position: latched
        t += PERIOD
        reasons.append(supervisor.step(t, _moving(t, stuck), reference).diagnostics.reason)
    assert 'position frozen' in reasons[-1]
    # The text gives how long the value repeated while moving (0.48 s here), not since when.
    assert 'for 480 ms while moving' in reasons[-1]
    # Then at rest, noise-free, at that very position: the evidence is gone once the vehicle
    # has been at rest for frozen_timeout, not after 10 s.
    resumed = None
    while t < 1.5:
        t += PERIOD
        result = supervisor.step(t, _moving(t, stuck, velocity=(0.0, 0.0, 0.0)), reference)
        if resumed is None and not result.setpoint.is_brake:
            resumed = t - 0.5
    assert resumed == pytest.approx(0.26, abs=PERIOD + 1e-9)
    assert supervisor.mode == MODE_ACTIVE


def test_a_value_that_changes_between_ticks_is_not_stuck():
    # +-20 m/s alternating at 100 Hz: every 50 Hz tick sees +20, but it is no frozen sensor.
    for note_every_sample in (False, True):
        supervisor = make(frozen_timeout=0.25, max_speed=50.0)
        supervisor.enable(True)
        reference = Sample(hover_reference((0.0, 0.0, 2.0)), 0.0)
        reasons = []
        for k in range(1, 101):
            t = 0.01 * k
            velocity = (20.0 if k % 2 == 0 else -20.0, 0.0, 0.0)
            position = (1e-3 * k, 0.0, 2.0)
            if note_every_sample:
                supervisor.note_sample('velocity', np.array(velocity), t)
            if k % 2 == 0:
                sample = _moving(t, position, velocity=velocity)
                reasons.append(supervisor.step(t, sample, reference).diagnostics.reason)
        frozen = [reason for reason in reasons if 'frozen' in reason]
        if note_every_sample:
            assert not frozen
        else:
            assert frozen and 'velocity frozen' in frozen[0]   # what the ticks alone see


@pytest.mark.parametrize('roll_deg, max_state_tilt_deg, valid', [
    (180.0, 60.0, False), (90.0, 60.0, False), (59.0, 60.0, True), (50.0, 45.0, False)])
def test_an_implausible_attitude_is_invalid_state(roll_deg, max_state_tilt_deg, valid):
    supervisor = make(max_state_tilt=math.radians(max_state_tilt_deg))
    supervisor.enable(True)
    reference = Sample(hover_reference(), 0.0)
    result = supervisor.step(0.0, measurements(0.0), reference)
    assert supervisor.mode == MODE_ACTIVE
    euler = (math.radians(roll_deg), 0.0, 0.0)
    result = supervisor.step(PERIOD, measurements(PERIOD, euler=euler), reference)
    if valid:
        assert supervisor.mode == MODE_ACTIVE
    else:
        assert result.setpoint.is_brake and 'attitude implausible' in result.diagnostics.reason
    with pytest.raises(ValueError, match='max_state_tilt'):
        SupervisorConfig(max_state_tilt=math.radians(20.0))


@pytest.mark.parametrize('tilt_deg', [30.0, 25.0, 17.3])
def test_a_saturated_tilt_stays_inside_the_limit_in_the_float32_axes(tilt_deg):
    limit = math.radians(tilt_deg)
    supervisor = make(tilt_max=limit, frozen_timeout=0.0)
    supervisor.enable(True)
    reference = Sample(hover_reference(), 0.0)
    supervisor.step(0.0, measurements(0.0), reference)
    for k in range(1, 20):
        t = k * PERIOD
        result = supervisor.step(t, measurements(t, velocity=(8.0, -6.0, 0.0)), reference)
        assert result.diagnostics.saturated and not result.setpoint.is_brake
        roll, pitch = (float(v) for v in np.array(result.setpoint.to_axes()[:2],
                                                  dtype=np.float32))
        assert math.acos(math.cos(roll) * math.cos(pitch)) <= limit


def test_an_implausible_reference_is_reported():
    supervisor = make()
    supervisor.enable(True)
    far = Sample(hover_reference((1.0e9, 0.0, 2.0)), 0.0)
    result = supervisor.step(0.0, measurements(0.0), far)
    assert result.diagnostics.reference_source == 'hover'
    assert 'implausible' in result.diagnostics.reference_rejected
    ok = supervisor.step(PERIOD, measurements(PERIOD), Sample(hover_reference(), PERIOD))
    assert ok.diagnostics.reference_rejected == ''


def test_enable_and_reset_are_rate_limited():
    supervisor = make()
    assert supervisor.request_enable(True, 0.0) == (True, 'enabled')
    accepted, reason = supervisor.request_enable(False, 0.2)
    assert not accepted and 'at most one per 0.5 s' in reason and supervisor.enabled
    assert supervisor.request_enable(True, 0.3)[0]   # already enabled: nothing to change
    assert supervisor.request_enable(False, 0.5) == (True, 'disabled')
    assert supervisor.request_reset(1.0)[0]
    accepted, reason = supervisor.request_reset(1.5)
    assert not accepted and 'at most one per 1 s' in reason
    assert supervisor.request_reset(2.0)[0]
    classical = make(controller='classical')
    accepted, reason = classical.request_reset(0.0)
    assert not accepted and 'no observer' in reason


def test_disabling_in_flight_hands_over_with_one_brake_setpoint():
    supervisor = make()
    reference = Sample(hover_reference(), 0.0)
    assert supervisor.request_enable(True, 0.0)[0]
    assert not supervisor.step(0.0, measurements(0.0), reference).setpoint.is_brake
    assert supervisor.request_enable(False, 0.5)[0]
    results = [supervisor.step(t, measurements(t), reference) for t in (0.52, 0.54, 0.56)]
    assert results[0].setpoint.is_brake and results[0].diagnostics.mode == MODE_DISABLED
    assert [r.setpoint for r in results[1:]] == [None, None]
    # Never engaged (disabled while waiting): nothing to hand over.
    waiting = make()
    assert waiting.request_enable(True, 0.0)[0]
    waiting.step(0.0, measurements(0.0, status=dji.STATUS_ON_GROUND), reference)
    assert waiting.request_enable(False, 0.5)[0]
    assert waiting.step(0.52, measurements(0.52), reference).setpoint is None


def test_a_touch_down_latches_until_disable_then_enable():
    supervisor = make()
    reference = Sample(hover_reference(), 0.0)
    assert supervisor.request_enable(True, 0.0)[0]
    assert supervisor.step(0.0, measurements(0.0), reference).setpoint is not None
    t = PERIOD
    landed = supervisor.step(t, measurements(t, status=dji.STATUS_ON_GROUND), reference)
    assert landed.setpoint is None and supervisor.landed
    assert 'disable, then enable' in landed.diagnostics.reason
    # In the air again (lifted by hand, or a bounce): still nothing until re-armed.
    t += PERIOD
    assert supervisor.step(t, measurements(t), reference).setpoint is None
    accepted, reason = supervisor.request_enable(True, 1.0)
    assert not accepted and 'disable, then enable' in reason
    assert supervisor.request_enable(False, 1.0)[0] and not supervisor.landed
    assert supervisor.request_enable(True, 1.5)[0]
    assert supervisor.step(1.5, measurements(1.5), reference).setpoint is not None


def test_an_observer_reset_keeps_the_learned_hover_thrust():
    plant = Plant()
    # The paper's rates on e2 (SETTINGS): the observer learns the mass error within 5 s.
    supervisor = make(require_in_air=False, observer_training='error')
    supervisor.enable(True)
    reference = Sample(hover_reference(), 0.0)
    t = 0.0
    for _ in range(250):   # 5 s: the observer learns the 20 % mass error
        result = supervisor.step(t, plant.measurements(t), reference)
        plant.fly(result.setpoint, PERIOD)
        t += PERIOD
    learned = result.diagnostics.thrust_newtons
    assert learned > 1.2 * nominal().hover_thrust   # the model is 20 % light
    supervisor.reset_observer()
    after = supervisor.step(t, plant.measurements(t), reference).diagnostics.thrust_newtons
    assert after == pytest.approx(learned, rel=0.01)
    # Without the hand-over the same reset would drop the thrust to the nominal model's.
    supervisor._trim[:] = 0.0
    supervisor.law.reset()
    dropped = supervisor.step(t + PERIOD, plant.measurements(t), reference)
    assert dropped.diagnostics.thrust_newtons < 0.9 * learned


# -- bumpless engagement -------------------------------------------------------------------------
def _largest_tilt_step(event, slew_rate, controller='rnn', gains=GAINS):
    """Fly the lemniscate; return the largest roll/pitch step [rad] a tick after ``event``.

    ``event`` is 'enable', 'brake', 'reset_observer' or 'parameters'; the steps are those of
    the first second after it, from the measured attitude at the event (the last command for
    reset_observer, which keeps flying) to the first command, then tick to tick.
    """
    plant = Plant()
    trajectory = Lemniscate(amplitude=2.0, period=20.0, altitude=2.0, ramp_time=3.0)
    overrides = {'require_in_air': False, 'tilt_slew_rate': slew_rate, 'controller': controller,
                 'gains': gains}
    supervisor = make(**overrides)
    event_t = 6.0
    if event != 'enable':
        supervisor.enable()
    previous, last_command, steps = None, None, []
    for _ in range(int(round(8.0 / PERIOD))):
        t = plant.t
        state = plant.measurements()
        at_event = abs(t - event_t) < PERIOD / 2
        if event == 'enable' and at_event:
            supervisor.enable()
        elif event == 'brake' and event_t - 0.5 <= t < event_t:
            state = plant.measurements(event_t - 0.5)    # stale for 0.5 s: brake
        elif event == 'reset_observer' and at_event:
            supervisor.reset_observer()
        elif event == 'parameters' and event_t - 0.5 <= t < event_t:
            supervisor.enable(False)        # disabled for 0.5 s: the drone brakes
        elif event == 'parameters' and at_event:
            # What the node does on a parameter change (only accepted while disabled).
            changed = PositionGains(k1=4.0, k2=5.0, chi=2.0, gamma=1.0, lead_time=0.0)
            supervisor = make(**dict(overrides, gains=changed))
            supervisor.enable()
        result = supervisor.step(t, state, Sample(trajectory.sample(t), t))
        setpoint = result.setpoint if result.setpoint is not None else dji.Setpoint.brake()
        if at_event:
            euler = plant.state.euler
            previous = last_command if event == 'reset_observer' else (euler[0], euler[1])
        if previous is not None and t < event_t + 1.0 and not setpoint.is_brake:
            steps.append(max(abs(setpoint.roll - previous[0]),
                             abs(setpoint.pitch - previous[1])))
            previous = (setpoint.roll, setpoint.pitch)
        if not setpoint.is_brake:
            last_command = (setpoint.roll, setpoint.pitch)
        plant.fly(setpoint, PERIOD)
    assert len(steps) >= 45, steps
    return max(steps)


@pytest.mark.parametrize('event', ['enable', 'brake', 'reset_observer', 'parameters'])
def test_engagement_is_bumpless_within_the_tilt_slew_rate(event):
    slew = 2.0
    assert SupervisorConfig().tilt_slew_rate == slew
    # The setpoint's roll and pitch are float32-rounded (towards zero) after the limiter.
    assert _largest_tilt_step(event, slew) <= slew * PERIOD + 1e-6
    # Without the limiter the same event kicks: the test above can fail. (An observer reset
    # alone is already smooth: the learned compensation is handed to the trim.)
    if event != 'reset_observer':
        assert _largest_tilt_step(event, 1.0e3) > 1.25 * slew * PERIOD


@pytest.mark.parametrize('event', ['enable', 'brake', 'reset_observer'])
def test_the_shipped_design_with_its_phase_lead_engages_within_the_tilt_slew_rate(event):
    # The real-drone gains (K1 1, K2 2 and the lead on x and y): the lead starts in steady
    # state on engagement, so it adds no kick of its own.
    assert SupervisorConfig().gains.lead_time[0] > 0.0
    slew = 2.0
    assert _largest_tilt_step(event, slew, gains=SupervisorConfig().gains) <= slew * PERIOD + 1e-6


# -- the M100's edges: frame bit, GPS, the bring-up sequence ---------------------------------
def test_a_ground_frame_flag_sends_the_law_angles_rotated_by_the_measured_yaw():
    ground = dji.VERTICAL_THRUST | dji.HORIZONTAL_ANGLE | dji.YAW_ANGLE | dji.HORIZONTAL_GROUND
    north = math.pi / 2.0
    offset = hover_reference(position=(0.3, 0.0, 2.0), yaw=north)
    results = {}
    for flag in (dji.DEFAULT_FLAG, ground):
        supervisor = make(require_in_air=False, flag=flag, tilt_slew_rate=100.0)
        supervisor.enable()
        sent = None
        for k in range(5):
            t = k * PERIOD
            sent = supervisor.step(t, measurements(t, euler=(0.0, 0.0, north)),
                                   Sample(offset, t)).setpoint
        results[flag] = sent
    body, ground_sent = results[dji.DEFAULT_FLAG], results[ground]
    assert ground_sent.flag == ground and abs(body.roll) > 0.01  # the law asks for a tilt
    # What the ground-frame setpoint means at yaw 90 deg is what the body one says.
    assert dji.ground_to_body_angles(ground_sent.roll, ground_sent.pitch, north) == \
        pytest.approx((body.roll, body.pitch), abs=1e-6)
    # Small-angle picture: facing north, body pitch is ground -roll, body roll ground pitch.
    assert ground_sent.roll == pytest.approx(-body.pitch, abs=0.01)
    assert ground_sent.pitch == pytest.approx(body.roll, abs=0.01)


def test_the_failsafe_holds_level_without_gps_and_brakes_with_it():
    for health, expected in ((None, dji.BRAKE_FLAG), (5, dji.BRAKE_FLAG), (3, dji.BRAKE_FLAG),
                             (2, dji.LEVEL_HOLD_FLAG), (0, dji.LEVEL_HOLD_FLAG)):
        supervisor = make(require_in_air=False)
        supervisor.enable()
        ok = measurements(0.0)
        if health is not None:
            ok.gps_health = Sample(health, 0.0)
        assert supervisor.step(0.0, ok, Sample(hover_reference(), 0.0)).setpoint.flag == \
            dji.DEFAULT_FLAG
        stale = measurements(1.0, stamp=0.0)  # state older than state_timeout: failsafe
        stale.gps_health = ok.gps_health
        result = supervisor.step(1.0, stale, Sample(hover_reference(), 1.0))
        assert result.diagnostics.mode == MODE_FAILSAFE
        assert result.setpoint.flag == expected and result.setpoint.to_axes()[:4] == [0.0] * 4
        if expected == dji.LEVEL_HOLD_FLAG:
            assert 'level hold: GPS health' in result.diagnostics.reason
        assert supervisor.request_enable(False, 10.0)[0]  # the hand-over is the same hold
        assert supervisor.step(1.02, stale).setpoint.flag == expected


def test_engagement_through_the_bring_up_sequence():
    """Status 1 -> 2 -> 3 -> 4 -> 5 -> 1: it flies in 3 only, publishes nothing in 1, 2, 4, 5."""
    supervisor = make()
    supervisor.enable()
    sequence = [(1, 0.0), (2, 0.3), (3, 1.2), (4, 1.2), (5, 0.0), (1, 0.0), (2, 0.3), (3, 1.2)]
    t = 0.0
    modes = []
    for status, height in sequence:
        for _ in range(10):
            t += PERIOD
            result = supervisor.step(t, measurements(t, position=(0.0, 0.0, height),
                                                     status=status),
                                     Sample(hover_reference(), t))
            if status == dji.STATUS_IN_AIR:
                assert result.setpoint is not None and result.setpoint.flag == dji.DEFAULT_FLAG
            else:
                assert result.setpoint is None and result.diagnostics.mode == MODE_WAITING
                assert f'flight status {status}' in result.diagnostics.reason
        modes.append(result.diagnostics.mode)
    assert modes == ['waiting', 'waiting', 'active', 'waiting', 'waiting', 'waiting', 'waiting',
                     'active']
    # Engaging at 1.2 m ramps from the measured position: no step towards the 2 m reference.
    assert not supervisor.landed
