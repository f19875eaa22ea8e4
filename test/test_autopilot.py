"""Tests of the emulated M100 (plant.autopilot, plant.sensors): plain pytest, no ROS."""

import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from quadrnn_ros.common import dji
from quadrnn_ros.common.state import State
from quadrnn_ros.plant import sensors
from quadrnn_ros.plant.autopilot import Autopilot
from quadrnn_ros.plant.autopilot_config import config_from_params
from quadrnn_ros.plant.autopilot_params import default_params, PARAMETERS, validate_params

CALM = {'wind.speed': 0.0, 'wind.turbulence': 0.0}
THRUST_MAP = dji.ThrustMap()


def make(**params):
    """Return an autopilot of the given settings (flat names with '.' spelled '__')."""
    values = dict(CALM)
    values.update({name.replace('__', '.'): value for name, value in params.items()})
    return Autopilot(config_from_params(values))


def hover_percent(autopilot, roll=0.0, pitch=0.0):
    """Thrust command [%] that balances gravity at a tilt (through the vehicle's own map)."""
    newtons = autopilot.plant.hover_thrust / (math.cos(roll) * math.cos(pitch))
    return THRUST_MAP.offset_percent + THRUST_MAP.slope * newtons


def fly(autopilot, axes, seconds, period=0.02):
    """Send ``axes`` every control period for ``seconds``; return the telemetry samples."""
    samples = []
    for _ in range(int(round(seconds / period))):
        if axes is not None:
            result = autopilot.command(axes)
            assert result.accepted, result.reason
        autopilot.step(period)
        samples += autopilot.pop_telemetry()
    return samples


def of(samples, topic):
    return [s for s in samples if s.topic == topic]


def matrix_from_quaternion(x, y, z, w):
    """Rotation matrix of a unit quaternion (x, y, z, w), written out independently."""
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def test_every_parameter_has_a_description_and_a_valid_default():
    config_from_params(default_params())
    for spec in PARAMETERS:
        assert spec.description, spec.name
    assert validate_params({})['vehicle'] == 'm100'


def test_the_plants_are_the_cores_defaults_with_their_preset():
    from quadrnn_ros.plant import presets
    assert presets.DEFAULT_PLANT == 'realistic' and set(presets.PLANTS) == {'realistic', 'ideal'}
    assert presets.plant_params('ideal') == default_params()
    realistic = presets.plant_params()
    assert realistic == {**default_params(), **presets.REALISTIC_M100}
    assert realistic == validate_params(realistic)
    config_from_params(realistic)
    # Fresh copies: changing one leaves the preset as it was.
    gain = presets.REALISTIC_M100['attitude.gain'][0]
    realistic['attitude.gain'][0] = 2.0 * gain
    assert presets.REALISTIC_M100['attitude.gain'][0] == gain
    with pytest.raises(ValueError, match='plant must be one of'):
        presets.plant_params('kind')


def test_every_setting_is_a_shared_spec_with_a_range_for_each_number():
    from quadrnn_ros.common.param_schema import check, Spec
    for spec in PARAMETERS:
        assert isinstance(spec, Spec), spec.name
        assert check(spec, spec.default) is None, spec.name
        if isinstance(spec.default, (int, float, list)) and not isinstance(spec.default, bool):
            assert spec.range is not None, spec.name


@pytest.mark.parametrize('emulation', ['backstepping', 'first_order'])
def test_angle_setpoint_gives_the_commanded_attitude(emulation):
    autopilot = make(attitude_emulation=emulation)
    roll, pitch, yaw = 0.1, -0.05, 0.3
    axes = [roll, pitch, hover_percent(autopilot, roll, pitch), yaw, dji.DEFAULT_FLAG]
    fly(autopilot, axes, 2.0)
    assert autopilot.mode == 'angle/thrust/angle/body'
    np.testing.assert_allclose(autopilot.state.euler, [roll, pitch, yaw], atol=0.01)
    # Tilted at hover thrust / cos(tilt): the vertical force still balances gravity.
    assert abs(autopilot.state.velocity[2]) < 0.1


def test_the_thrust_percent_goes_through_the_vehicles_own_map():
    exact, mismatched = make(), make(thrust_map__slope=0.7389 * 1.1)
    axes = [0.0, 0.0, hover_percent(exact), 0.0, dji.DEFAULT_FLAG]
    fly(exact, axes, 1.0)
    fly(mismatched, axes, 1.0)
    assert abs(exact.state.velocity[2]) < 0.05
    # The same percent means ~10 % less thrust on the mismatched vehicle: it sinks.
    assert mismatched.state.velocity[2] < -0.5
    np.testing.assert_allclose(exact.applied_inputs[0], exact.plant.hover_thrust, rtol=0.01)


def test_attitude_quaternion_is_body_flu_to_world_enu():
    # First-order attitude commanded to the attitude it already has: it stays exactly there.
    autopilot = make(attitude_emulation='first_order')
    roll, pitch, yaw = math.radians(20.0), math.radians(-10.0), math.radians(120.0)
    autopilot.set_state(State(np.array([0.0, 0.0, 2.0]), np.zeros(3),
                              np.array([roll, pitch, yaw]), np.zeros(3)))
    assert autopilot.command([roll, pitch, 30.0, yaw, dji.DEFAULT_FLAG]).accepted
    autopilot.step(0.01)
    attitude = of(autopilot.pop_telemetry(), 'attitude')[-1]
    rotation = matrix_from_quaternion(*attitude.data['quaternion'])
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    np.testing.assert_allclose(rotation, rz @ ry @ rx, atol=1e-6)  # Joy axes are float32
    # Plain-language checks: facing 120 deg from east; positive roll lifts the left side.
    pure_yaw = make(initial_yaw=math.pi / 2)
    pure_yaw.step(0.01)
    q = of(pure_yaw.pop_telemetry(), 'attitude')[-1].data['quaternion']
    np.testing.assert_allclose(matrix_from_quaternion(*q) @ [1, 0, 0], [0, 1, 0], atol=1e-3)
    rolled = make()
    rolled.set_state(State(np.array([0.0, 0.0, 2.0]), np.zeros(3), np.array([0.3, 0, 0]),
                           np.zeros(3)))
    rolled.step(0.01)
    q = of(rolled.pop_telemetry(), 'attitude')[-1].data['quaternion']
    left = matrix_from_quaternion(*q) @ [0, 1, 0]
    assert left[2] > 0.25  # the body's left (+y) axis points up when roll is positive


def test_imu_reads_body_rates_and_specific_force():
    autopilot = make()
    axes = [0.0, 0.0, hover_percent(autopilot), 0.0, dji.DEFAULT_FLAG]
    samples = fly(autopilot, axes, 2.0)
    imu = of(samples, 'imu')[-1].data
    np.testing.assert_allclose(imu['linear_acceleration'], [0.0, 0.0, 9.81], atol=0.05)
    np.testing.assert_allclose(imu['angular_velocity'], [0.0, 0.0, 0.0], atol=0.02)
    # A yaw rotation at a known rate shows on body z.
    spinning = make()
    spinning.set_state(State(np.array([0.0, 0.0, 2.0]), np.zeros(3), np.zeros(3),
                             np.array([0.0, 0.0, 0.5])))
    spinning.step(0.01)
    rates = of(spinning.pop_telemetry(), 'imu')[-1].data['angular_velocity']
    assert rates[2] == pytest.approx(0.5, abs=0.05)


def test_velocity_and_position_are_enu():
    autopilot = make(initial_yaw=math.pi / 2)  # facing north
    pitch = 0.1  # nose down: accelerate forward, i.e. north
    axes = [0.0, pitch, hover_percent(autopilot, 0.0, pitch), math.pi / 2, dji.DEFAULT_FLAG]
    samples = fly(autopilot, axes, 1.5)
    velocity = of(samples, 'velocity')[-1].data['velocity']
    position = of(samples, 'local_position')[-1].data['position']
    height = of(samples, 'height_above_takeoff')[-1].data['height'][0]
    assert velocity[1] > 0.5 and abs(velocity[0]) < 0.05
    assert position[1] > 0.3 and abs(position[0]) < 0.05
    assert height == pytest.approx(position[2]) and height == pytest.approx(2.0, abs=0.1)
    assert of(samples, 'flight_status')[-1].data['status'][0] == dji.STATUS_IN_AIR


@pytest.mark.parametrize('axes, category, words', [
    ([0.0, 0.0, 30.0, 0.0], 'axes_count', 'got 4'),
    ([0.0, 0.0, 30.0, 0.0, 34.0, 0.0], 'axes_count', 'got 6'),
    ([math.nan, 0.0, 30.0, 0.0, 34.0], 'nonfinite', 'finite'),
    ([0.0, 0.0, math.inf, 0.0, 34.0], 'nonfinite', 'finite'),
    ([0.0, 0.0, 30.0, 0.0, 34.5], 'flag', 'integer'),
    ([0.0, 0.0, 30.0, 0.0, 0x04], 'flag', 'reserved'),
    ([0.0, 0.0, 30.0, 0.0, 0x100], 'flag', '0..255'),
    ([0.0, 0.0, 30.0, 0.0, 0xC0 | 0x20], 'flag', 'ANGULAR_RATE'),
    ([0.0, 0.0, 30.0, 0.0, 0x80 | 0x10], 'unsupported', 'HORIZONTAL_POSITION'),
    ([0.0, 0.0, 120.0, 0.0, 34.0], 'thrust', '[10, 100]'),
    ([0.0, 0.0, 5.0, 0.0, 34.0], 'thrust', '[10, 100]'),
    ([0.5, 0.5, 30.0, 0.0, 34.0], 'tilt', 'max_tilt'),
])
def test_invalid_setpoints_are_rejected_with_the_reason_and_the_last_valid_is_held(
        axes, category, words):
    autopilot = make()
    valid = [0.05, 0.0, hover_percent(autopilot, 0.05), 0.0, dji.DEFAULT_FLAG]
    fly(autopilot, valid, 1.0)
    result = autopilot.command(axes)
    assert not result.accepted and result.category == category
    assert words in result.reason
    assert autopilot.stats['rejected_by_reason'][category] == 1
    assert autopilot.stats['last_reject_reason'] == result.reason
    for _ in range(10):  # keep sending the invalid one: the valid command still flies
        autopilot.command(axes)
        autopilot.step(0.02)
    assert autopilot.mode == 'angle/thrust/angle/body'
    assert autopilot.state.euler[0] == pytest.approx(0.05, abs=0.005)


def test_brake_and_hover_after_the_setpoint_timeout():
    autopilot = make(setpoint_timeout=0.3)
    axes = [0.0, 0.15, hover_percent(autopilot, 0.0, 0.15), 0.0, dji.DEFAULT_FLAG]
    fly(autopilot, axes, 1.0)
    assert autopilot.state.velocity[0] > 0.8
    fly(autopilot, None, 0.28)
    assert autopilot.mode != 'brake'  # still within the timeout
    fly(autopilot, None, 0.06)
    assert autopilot.mode == 'brake' and autopilot.stats['timeout_brakes'] == 1
    height = autopilot.state.position[2]
    fly(autopilot, None, 6.0)
    state = autopilot.state
    assert np.linalg.norm(state.velocity) < 0.05
    assert abs(state.position[2] - height) < 0.2
    assert abs(state.euler[0]) < 0.01 and abs(state.euler[1]) < 0.01
    # A fresh valid setpoint takes over again.
    autopilot.command(axes)
    autopilot.step(0.02)
    assert autopilot.mode == 'angle/thrust/angle/body'


def test_dji_brake_setpoint_stops_and_holds_in_the_wind():
    autopilot = Autopilot(config_from_params({}))  # 2.85 m/s towards SW plus turbulence
    start = autopilot.state.position
    fly(autopilot, dji.Setpoint.brake().to_axes(), 10.0)
    state = autopilot.state
    assert autopilot.stats['controller_brakes'] == 1
    assert np.linalg.norm(state.position - start) < 0.3
    assert np.linalg.norm(state.velocity) < 0.15


def test_velocity_mode_flies_the_commanded_velocity_in_both_frames():
    ground = make(initial_yaw=math.pi / 2)
    fly(ground, [1.0, 0.0, 0.5, 0.0, dji.HORIZONTAL_VELOCITY | dji.YAW_RATE], 5.0)
    np.testing.assert_allclose(ground.state.velocity, [1.0, 0.0, 0.5], atol=0.05)
    body = make(initial_yaw=math.pi / 2)  # body x = north
    flag = dji.HORIZONTAL_VELOCITY | dji.YAW_RATE | dji.HORIZONTAL_BODY
    fly(body, [1.0, 0.0, 0.0, 0.0, flag], 5.0)
    np.testing.assert_allclose(body.state.velocity, [0.0, 1.0, 0.0], atol=0.05)
    turning = make()
    fly(turning, [0.0, 0.0, 0.0, 0.5, dji.HORIZONTAL_VELOCITY | dji.YAW_RATE], 2.0)
    assert turning.state.euler_rate[2] == pytest.approx(0.5, abs=0.05)
    height = make()
    fly(height, [0.0, 0.0, 3.0, 0.0, dji.HORIZONTAL_VELOCITY | dji.VERTICAL_POSITION], 6.0)
    assert height.state.position[2] == pytest.approx(3.0, abs=0.05)


def test_the_flight_is_deterministic_given_the_seed():
    def run(seed):
        autopilot = Autopilot(config_from_params({'seed': seed, 'local_position.noise': 0.01}))
        samples = fly(autopilot, dji.Setpoint.brake().to_axes(), 2.0)
        return autopilot.state.to_vector(), [s.data for s in of(samples, 'local_position')]

    first, again, other = run(3), run(3), run(4)
    np.testing.assert_array_equal(first[0], again[0])
    assert first[1] == again[1]
    assert not np.array_equal(first[0], other[0])


def test_telemetry_rates_and_stamps():
    autopilot = make()
    samples = fly(autopilot, dji.Setpoint.brake().to_axes(), 1.0)
    counts = {topic: len(of(samples, topic)) for topic in sensors.TELEMETRY_TOPICS}
    # 1 s after the samples of t = 0 (which are popped before the first step elsewhere).
    assert counts == {'attitude': 101, 'imu': 101, 'local_position': 51, 'velocity': 51,
                      'height_above_takeoff': 51, 'flight_status': 51}
    assert len(of(samples, 'ground_truth')) == 51
    for sample in samples:
        assert sample.arrival_time == sample.sample_time  # no latency configured
    times = [s.sample_time for s in of(samples, 'attitude')]
    np.testing.assert_allclose(np.diff(times), 0.01)


def test_drop_probability_drops_that_fraction():
    autopilot = make(local_position__drop_probability=0.5, attitude_emulation='first_order')
    samples = fly(autopilot, dji.Setpoint.brake().to_axes(), 10.0)
    arrived = len(of(samples, 'local_position'))
    sampled, dropped, _ = autopilot.channel_counts()['local_position']
    assert sampled == 501 and arrived == sampled - dropped
    assert 0.4 < dropped / sampled < 0.6  # binomial(501, 0.5): 4.5 sigma
    assert len(of(samples, 'velocity')) == 501  # other topics untouched


def test_latency_and_jitter_delay_in_order():
    autopilot = make(telemetry__latency=0.03, velocity__latency=0.02, velocity__jitter=0.01,
                     attitude_emulation='first_order')
    samples = fly(autopilot, dji.Setpoint.brake().to_axes(), 3.0)
    delays = [s.arrival_time - s.sample_time for s in of(samples, 'velocity')]
    assert min(delays) >= 0.05 - 1e-9 and max(delays) <= 0.06 + 1e-9
    assert len({round(d, 3) for d in delays}) > 3  # the jitter varies
    arrivals = [s.arrival_time for s in of(samples, 'velocity')]
    assert arrivals == sorted(arrivals)  # first in, first out
    attitude = of(samples, 'attitude')
    assert all(abs(s.arrival_time - s.sample_time - 0.03) < 1e-9 for s in attitude)
    assert autopilot.next_event_tick() > autopilot.tick


def test_nan_burst_on_one_topic():
    autopilot = make(faults__nan__topic='velocity', faults__nan__start=1.0,
                     faults__nan__duration=0.2)
    samples = fly(autopilot, dji.Setpoint.brake().to_axes(), 2.0)
    for sample in of(samples, 'velocity'):
        inside = 1.0 <= sample.sample_time < 1.2 - 1e-9
        assert all(math.isnan(v) for v in sample.data['velocity']) == inside
        assert any(math.isnan(v) for v in sample.data['velocity']) == inside
    assert all(math.isfinite(v) for s in of(samples, 'local_position')
               for v in s.data['position'])
    nan_count = sum(math.isnan(s.data['velocity'][0]) for s in of(samples, 'velocity'))
    assert nan_count == 10


def test_frozen_sensor_repeats_its_value_with_fresh_stamps():
    autopilot = make(faults__freeze__topic='attitude', faults__freeze__start=0.5,
                     faults__freeze__duration=1.0)
    samples = fly(autopilot, [0.0, 0.0, hover_percent(autopilot), 0.0, dji.DEFAULT_FLAG], 0.6)
    samples += fly(autopilot, [0.2, 0.0, hover_percent(autopilot, 0.2), 0.0, dji.DEFAULT_FLAG],
                   1.4)
    inside = [s for s in of(samples, 'attitude') if 0.5 <= s.sample_time < 1.5 - 1e-9]
    after = [s for s in of(samples, 'attitude') if s.sample_time >= 1.5]
    assert len(inside) == 100 and len({s.data['quaternion'] for s in inside}) == 1
    assert len({s.arrival_time for s in inside}) == 100
    frozen_roll = 2.0 * math.asin(inside[0].data['quaternion'][0])
    live_roll = 2.0 * math.asin(after[-1].data['quaternion'][0])
    assert abs(frozen_roll - live_roll) > 0.1  # the vehicle rolled on while the sensor was stuck


def test_sensor_noise_has_the_configured_spread():
    autopilot = make(local_position__noise=0.02, seed=5, attitude_emulation='first_order')
    samples = fly(autopilot, dji.Setpoint.brake().to_axes(), 10.0)
    measured = np.array([s.data['position'] for s in of(samples, 'local_position')])
    truth = np.array([s.data['position'] for s in of(samples, 'ground_truth')])
    error = measured - truth
    assert error.std(axis=0) == pytest.approx([0.02, 0.02, 0.02], rel=0.15)
    assert np.abs(error.mean(axis=0)).max() < 0.005


def test_wind_gust_step():
    autopilot = make(faults__gust__start=1.0, faults__gust__velocity=[3.0, -1.0, 0.0])
    fly(autopilot, dji.Setpoint.brake().to_axes(), 0.98)
    np.testing.assert_allclose(autopilot.wind_velocity, [0.0, 0.0, 0.0])
    fly(autopilot, dji.Setpoint.brake().to_axes(), 0.04)
    np.testing.assert_allclose(autopilot.wind_velocity, [3.0, -1.0, 0.0])
    positions = [s.data['position'] for s in fly(autopilot, dji.Setpoint.brake().to_axes(), 3.0)
                 if s.topic == 'ground_truth']
    assert max(p[0] for p in positions) > 0.05  # blown east before the brake catches it
    assert min(p[1] for p in positions) < -0.01  # and a little south


def test_motor_fault_scales_that_rotors_thrust():
    healthy = make()
    faulty = make(faults__motor__index=1, faults__motor__start=1.0, faults__motor__fraction=0.4)
    axes = [0.0, 0.0, hover_percent(healthy), 0.0, dji.DEFAULT_FLAG]
    fly(healthy, axes, 0.98)
    fly(faulty, axes, 0.98)
    np.testing.assert_allclose(faulty.applied_inputs, healthy.applied_inputs)
    fly(faulty, axes, 0.04)
    u = faulty.applied_inputs
    speeds = faulty.model.mixer.rotor_speeds([healthy.plant.hover_thrust, 0, 0, 0])
    b = healthy.plant.thrust_coefficient
    # Rotor 1 (front-left) at 60 %: less thrust, a roll torque to the right (negative u2) and
    # a pitch torque nose-up (positive u3 comes from the back rotors).
    assert u[0] < healthy.plant.hover_thrust - 0.3 * b * speeds[0] ** 2
    assert u[1] < -0.1 and u[2] > 0.1
    fly(faulty, axes, 1.0)
    assert abs(faulty.state.euler[0]) < 0.1  # the attitude law fights the asymmetry


def test_payload_mass_step():
    autopilot = make(faults__payload__start=1.0, faults__payload__mass=0.5)
    brake = dji.Setpoint.brake().to_axes()
    fly(autopilot, brake, 0.98)
    assert autopilot.model.mass == pytest.approx(2.355)
    fly(autopilot, brake, 0.5)
    assert autopilot.model.mass == pytest.approx(2.855)
    assert autopilot.state.velocity[2] < -0.05  # heavier: it sinks until the loop catches up
    fly(autopilot, brake, 8.0)
    assert abs(autopilot.state.velocity[2]) < 0.05


def test_reconfigure_changes_runtime_settings_and_refuses_fixed_ones():
    autopilot = make()
    params = dict(CALM, **{'wind.speed': 5.0})
    autopilot.reconfigure(config_from_params(params))
    autopilot.step(0.01)
    assert np.linalg.norm(autopilot.wind_velocity) == pytest.approx(5.0)
    with pytest.raises(ValueError, match='vehicle'):
        autopilot.reconfigure(config_from_params(dict(CALM, vehicle='literature')))


@pytest.mark.parametrize('params, words', [
    ({'bogus': 1.0}, 'unknown sim parameter'),
    ({'wind.speed': -1.0}, 'wind.speed must be >= 0'),
    ({'wind.speed': math.nan}, 'finite'),
    ({'seed': 1.5}, 'integer'),
    ({'initial_position': [0.0, 1.0]}, '3 entries'),
    ({'attitude_emulation': 'magic'}, 'attitude_emulation'),
    ({'faults.nan.topic': 'gps'}, 'faults.nan.topic'),
    ({'faults.blackout.topic': 'everything'}, 'faults.blackout.topic'),
    ({'faults.motor.index': 2}, 'faults.motor.fraction'),
    ({'physics_rate_hz': 1234.0}, 'whole multiple'),
    ({'thrust_map.slope': 5.0}, 'not more than'),
])
def test_invalid_settings_are_refused_with_a_reason(params, words):
    with pytest.raises(ValueError, match=words.replace('[', r'\[')):
        config_from_params(params)


finite = st.floats(allow_nan=True, allow_infinity=True, width=32)
#: One vehicle takes the whole stream of arbitrary setpoints (as the sim node's would).
_SHARED = make()


@settings(max_examples=300, deadline=None)
@given(axes=st.one_of(st.lists(finite, max_size=8),
                      st.lists(st.sampled_from([0.0, 34.0, 73.0, 0x49, 0x22, 0x2A, 0x40,
                                                0x10, 255.0, -1.0, 1e30]),
                               min_size=5, max_size=5)))
def test_any_axes_never_raise_and_never_reach_the_vehicle_non_finite(axes):
    autopilot = _SHARED
    result = autopilot.command(axes)
    if result.accepted:
        assert all(math.isfinite(v) for v in axes) and len(axes) == 5
    else:
        assert result.reason and result.category
    autopilot.step(0.002)
    assert np.all(np.isfinite(autopilot.state.to_vector()))
    assert np.all(np.isfinite(autopilot.applied_inputs))


def test_blackout_stops_telemetry_and_all_applies_to_every_topic():
    autopilot = make(faults__blackout__topic='all', faults__blackout__start=1.0,
                     faults__blackout__duration=0.1, attitude_emulation='first_order')
    samples = fly(autopilot, dji.Setpoint.brake().to_axes(), 2.0)
    for topic in sensors.TELEMETRY_TOPICS:
        arrivals = [s.arrival_time for s in of(samples, topic)]
        assert not any(1.0 - 1e-9 <= t < 1.1 - 1e-9 for t in arrivals), topic
        assert any(1.1 - 1e-9 <= t < 1.2 for t in arrivals), topic  # and it comes back
    assert len(of(samples, 'ground_truth')) == 101  # the truth is never stopped (t = 0..2 s)
    velocity_only = make(faults__nan__topic='all', faults__nan__start=0.5,
                         faults__nan__duration=0.05)
    samples = fly(velocity_only, dji.Setpoint.brake().to_axes(), 1.0)
    assert all(math.isnan(s.data['position'][0]) for s in of(samples, 'local_position')
               if 0.5 <= s.sample_time < 0.55 - 1e-9)
    assert all(math.isnan(s.data['quaternion'][3]) for s in of(samples, 'attitude')
               if 0.5 <= s.sample_time < 0.55 - 1e-9)


# -- the M100's documented edges -------------------------------------------------------------
def test_the_default_limits_are_the_m100_ranges_of_the_onboard_sdk_appendix():
    config = config_from_params({})
    assert math.degrees(config.max_tilt) == pytest.approx(30.0)
    assert config.thrust_range == (10.0, 100.0)
    loop = config.velocity_loop
    assert (loop.max_vertical_speed, loop.max_horizontal_speed) == (4.0, 10.0)
    assert math.degrees(loop.max_yaw_rate) == pytest.approx(100.0)


@pytest.mark.parametrize('axes, category', [
    ([math.radians(31.0), 0.0, 40.0, 0.0, dji.DEFAULT_FLAG], 'tilt'),
    ([0.0, math.radians(-31.0), 40.0, 0.0, dji.DEFAULT_FLAG], 'tilt'),
    ([0.0, 0.0, 9.9, 0.0, dji.DEFAULT_FLAG], 'thrust'),
    ([0.0, 0.0, 100.1, 0.0, dji.DEFAULT_FLAG], 'thrust'),
])
def test_angle_and_thrust_beyond_the_m100_ranges_are_rejected(axes, category):
    autopilot = make()
    result = autopilot.command(axes)
    assert not result.accepted and result.category == category
    # Exactly at the limits they are accepted (30 deg, 10 % and 100 %).
    for edge in ([math.radians(30.0), 0.0, 40.0, 0.0, dji.DEFAULT_FLAG],
                 [0.0, 0.0, 10.0, 0.0, dji.DEFAULT_FLAG],
                 [0.0, 0.0, 100.0, 0.0, dji.DEFAULT_FLAG]):
        assert autopilot.command(edge).accepted


def test_velocities_and_yaw_rate_beyond_the_m100_ranges_are_clamped():
    """Beyond the range flies exactly like at the range's edge (4 m/s, 10 m/s, 100 deg/s)."""
    flag = dji.HORIZONTAL_VELOCITY | dji.VERTICAL_VELOCITY | dji.YAW_RATE
    for beyond, edge in (([0.0, 0.0, 6.0, 0.0], [0.0, 0.0, 4.0, 0.0]),
                         ([0.0, 0.0, -6.0, 0.0], [0.0, 0.0, -4.0, 0.0]),
                         ([14.0, -12.0, 0.0, 0.0], [10.0, -10.0, 0.0, 0.0]),
                         ([0.0, 0.0, 0.0, math.radians(150.0)],
                          [0.0, 0.0, 0.0, math.radians(100.0)])):
        states = []
        for axes in (beyond, edge):
            autopilot = make(initial_position=[0.0, 0.0, 30.0])
            fly(autopilot, axes + [float(flag)], 2.0)
            states.append(autopilot.state.to_vector())
        np.testing.assert_allclose(states[0], states[1], atol=1e-9)
        autopilot = make()
        autopilot.command(beyond + [float(flag)])
        autopilot.command(edge + [float(flag)])
        assert autopilot.stats['clamped'] == 1 and autopilot.stats['rejected'] == 0
    autopilot = make()
    fly(autopilot, [0.0, 0.0, 6.0, 0.0, float(flag)], 3.0)
    assert autopilot.state.velocity[2] == pytest.approx(4.0, abs=0.15)


def test_a_ground_frame_roll_at_yaw_90_deg_pitches_the_vehicle():
    roll = math.radians(10.0)
    ground = dji.VERTICAL_THRUST | dji.HORIZONTAL_ANGLE | dji.YAW_ANGLE | dji.HORIZONTAL_GROUND
    north = math.pi / 2.0
    for flag, expected in ((ground, (0.0, -roll)), (dji.DEFAULT_FLAG, (roll, 0.0))):
        autopilot = make(initial_yaw=north, attitude_emulation='first_order')
        fly(autopilot, [roll, 0.0, hover_percent(autopilot, roll), north, flag], 2.0)
        euler = autopilot.state.euler
        assert (euler[0], euler[1]) == pytest.approx(expected, abs=0.01)
        assert euler[2] == pytest.approx(north, abs=0.01)
    # Ground roll tilts about east: the thrust leans south (-y) whatever the yaw.
    autopilot = make(initial_yaw=north, attitude_emulation='first_order')
    fly(autopilot, [roll, 0.0, hover_percent(autopilot, roll), north, ground], 2.0)
    assert autopilot.state.velocity[1] < -0.5 and abs(autopilot.state.velocity[0]) < 0.05


def test_ground_and_body_angle_conversions_are_inverse_and_keep_the_tilt():
    for roll, pitch, yaw in ((0.2, -0.1, 0.7), (-0.3, 0.25, -2.5), (0.0, 0.4, math.pi)):
        body = dji.ground_to_body_angles(roll, pitch, yaw)
        assert dji.body_to_ground_angles(*body, yaw) == pytest.approx((roll, pitch), abs=1e-12)
        assert math.cos(body[0]) * math.cos(body[1]) == pytest.approx(
            math.cos(roll) * math.cos(pitch), abs=1e-12)
        assert dji.ground_to_body_angles(roll, pitch, 0.0) == pytest.approx((roll, pitch))


def test_horizontal_velocity_needs_gps_health_3_or_guidance_and_the_hold_levels_without():
    velocity = [1.0, 0.0, 0.0, 0.0, float(dji.BRAKE_FLAG)]
    assert make(gps__health=3).command(velocity).accepted
    for health in (0, 2):
        refused = make(gps__health=health).command(velocity)
        assert not refused.accepted and refused.category == 'gps'
        assert 'GPS health' in refused.reason
    assert make(gps__health=0, guidance=True).command(velocity).accepted
    # The GPS fault window: refused inside, accepted after.
    autopilot = make(faults__gps__start=0.0, faults__gps__duration=1.0)
    assert autopilot.gps_health == 0 and not autopilot.command(velocity).accepted
    autopilot.step(1.0)
    assert autopilot.gps_health == 5 and autopilot.command(velocity).accepted
    # The autopilot's own hold without GPS: level attitude, no horizontal position hold, so
    # the wind carries it away (with GPS the same brake holds the position).
    drift = {}
    for health in (5, 0):
        autopilot = make(gps__health=health, wind__speed=3.0, wind__towards_deg=0.0)
        fly(autopilot, None, 6.0)
        drift[health] = autopilot.state.position[0]
        assert abs(autopilot.state.euler[0]) < 0.2 and abs(autopilot.state.euler[1]) < 0.2
    assert abs(drift[5]) < 0.3 and drift[0] > 1.0
