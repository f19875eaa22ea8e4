"""Realistic-plant models (motor lag, second-order attitude loop, delay, drag, GNSS-like noise).

Plain pytest, no ROS; each model is checked against its analytic response.
"""

import math

import numpy as np
import pytest
from quadrnn_ros.common import dji
from quadrnn_ros.common.params import load_vehicle
from quadrnn_ros.common.state import PITCH, ROLL, State, VEL
from quadrnn_ros.plant import presets, sensors
from quadrnn_ros.plant.attitude_response import second_order_transition
from quadrnn_ros.plant.autopilot import Autopilot
from quadrnn_ros.plant.autopilot_config import AutopilotConfig, config_from_params
from quadrnn_ros.plant.model import FirstOrderLag, Mixer, QuadrotorModel

CALM = {'wind.speed': 0.0, 'wind.turbulence': 0.0, 'setpoint_timeout': 10.0}
THRUST_MAP = dji.ThrustMap()
DT = 1e-3


def make(**params):
    """Return an autopilot of the given settings (flat names with '.' spelled '__')."""
    values = dict(CALM)
    values.update({name.replace('__', '.'): value for name, value in params.items()})
    return Autopilot(config_from_params(values))


def angle_axes(roll=0.0, pitch=0.0, yaw=0.0, newtons=None, autopilot=None):
    """Joy axes of an angle + thrust + yaw-angle setpoint (hover thrust unless ``newtons``)."""
    if newtons is None:
        newtons = autopilot.plant.hover_thrust / (math.cos(roll) * math.cos(pitch))
    return [roll, pitch, THRUST_MAP.to_percent(newtons), yaw, dji.DEFAULT_FLAG]


def record(autopilot, ticks, what):
    """Step ``ticks`` physics ticks; return ``what(autopilot)`` after each one."""
    out = []
    for _ in range(ticks):
        autopilot.step_ticks(1)
        out.append(what(autopilot))
    return np.array(out)


# -- motor lag ---------------------------------------------------------------------------------
def test_first_order_lag_reaches_63_percent_after_one_time_constant():
    lag = FirstOrderLag(0.03, DT, 0.0)
    values = [float(lag.step(1.0)) for _ in range(30)]
    assert values[-1] == pytest.approx(1.0 - math.exp(-1.0), rel=1e-9)
    assert values[0] == pytest.approx(1.0 - math.exp(-DT / 0.03), rel=1e-9)
    instant = FirstOrderLag(0.0, DT, 0.0)
    assert float(instant.step(2.5)) == 2.5
    with pytest.raises(ValueError):
        FirstOrderLag(-0.1, DT, 0.0)


@pytest.mark.parametrize('emulation', ['first_order', 'second_order'])
def test_a_thrust_step_lags_by_the_motor_time_constant(emulation):
    tau = 0.05
    autopilot = make(attitude_emulation=emulation, motor__time_constant=tau)
    autopilot.step_ticks(20)
    before = autopilot.applied_inputs[0]
    assert before == pytest.approx(autopilot.plant.hover_thrust, rel=1e-6)
    target = 1.3 * autopilot.plant.hover_thrust
    assert autopilot.command(angle_axes(newtons=target, autopilot=autopilot)).accepted
    thrust = record(autopilot, 200, lambda a: a.applied_inputs[0])
    fraction = (thrust - before) / (target - before)
    ticks = int(round(tau / DT))
    assert fraction[ticks - 1] == pytest.approx(1.0 - math.exp(-1.0), rel=0.02)
    expected = 1.0 - np.exp(-np.arange(1, 201) * DT / tau)
    np.testing.assert_allclose(fraction, expected, atol=0.01)
    assert fraction[0] < 0.05


def test_without_motor_lag_the_thrust_step_is_instant():
    autopilot = make(attitude_emulation='first_order')
    autopilot.step_ticks(20)
    target = 1.3 * autopilot.plant.hover_thrust
    autopilot.command(angle_axes(newtons=target, autopilot=autopilot))
    autopilot.step_ticks(1)
    assert autopilot.applied_inputs[0] == pytest.approx(target, rel=1e-3)


def test_backstepping_motor_lag_lags_each_rotor_speed():
    tau = 0.04
    autopilot = make(motor__time_constant=tau, attitude_adaptive=False)
    b = autopilot.plant.thrust_coefficient
    autopilot.step_ticks(20)
    w0 = math.sqrt(autopilot.applied_inputs[0] / (4.0 * b))
    target = 1.4 * autopilot.plant.hover_thrust
    w1 = math.sqrt(target / (4.0 * b))
    autopilot.command(angle_axes(newtons=target, autopilot=autopilot))
    speed = record(autopilot, 120, lambda a: math.sqrt(a.applied_inputs[0] / (4.0 * b)))
    fraction = (speed - w0) / (w1 - w0)
    assert fraction[int(round(tau / DT)) - 1] == pytest.approx(1.0 - math.exp(-1.0), rel=0.02)
    assert fraction[0] < 0.05


def test_a_lagged_thrust_stays_within_the_rotor_limits():
    autopilot = make(attitude_emulation='second_order', motor__time_constant=0.02)
    plant = autopilot.plant
    top = 4.0 * plant.thrust_coefficient * plant.rotor_speed_max ** 2
    autopilot.command([0.0, 0.0, 100.0, 0.0, dji.DEFAULT_FLAG])
    thrust = record(autopilot, 200, lambda a: a.applied_inputs[0])
    assert thrust.max() <= top * (1.0 + 1e-9)
    assert thrust[-1] == pytest.approx(min(top, THRUST_MAP.to_newtons(100.0)), rel=1e-3)


# -- second-order attitude loop ----------------------------------------------------------------
def analytic_step(t, wn, zeta, final):
    """Unit-gain underdamped second-order step response from rest, scaled to ``final``."""
    wd = wn * math.sqrt(1.0 - zeta ** 2)
    return final * (1.0 - np.exp(-zeta * wn * t)
                    * (np.cos(wd * t) + zeta / math.sqrt(1.0 - zeta ** 2) * np.sin(wd * t)))


@pytest.mark.parametrize('zeta', [0.3, 1.0, 2.0])
def test_the_transition_matrix_is_the_matrix_exponential(zeta):
    wn, dt = 7.07, 0.01
    a = np.array([[0.0, 1.0], [-wn * wn, -2.0 * zeta * wn]])
    expected, term = np.eye(2), np.eye(2)
    for k in range(1, 30):
        term = term @ a * dt / k
        expected = expected + term
    np.testing.assert_allclose(second_order_transition(wn, zeta, dt), expected, atol=1e-12)


def test_a_roll_step_overshoots_and_peaks_as_a_second_order_system():
    wn, zeta, gain, cmd = 7.07, 0.5, 1.1, 0.1
    autopilot = make(attitude_emulation='second_order', attitude__natural_frequency=[wn, wn, 4.0],
                     attitude__damping=[zeta, 1.0, 1.0], attitude__gain=[gain, 1.0, 1.0])
    autopilot.command(angle_axes(roll=cmd, autopilot=autopilot))
    roll = record(autopilot, 3000, lambda a: a.state.euler[0])
    final = gain * cmd
    overshoot = (roll.max() - final) / final
    assert overshoot == pytest.approx(math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta ** 2)),
                                      rel=0.03)
    peak_time = (int(np.argmax(roll)) + 1) * DT
    assert peak_time == pytest.approx(math.pi / (wn * math.sqrt(1.0 - zeta ** 2)), rel=0.01)
    assert roll[-1] == pytest.approx(final, rel=1e-3)
    t = np.arange(1, 3001) * DT
    np.testing.assert_allclose(roll, analytic_step(t, wn, zeta, final), atol=1e-6)
    # The inner loop owns the rotational state: pitch and yaw stay where they were.
    assert np.allclose(autopilot.state.euler[1:], [0.0, 0.0])


def test_critical_damping_does_not_overshoot():
    autopilot = make(attitude_emulation='second_order')
    autopilot.command(angle_axes(pitch=-0.15, autopilot=autopilot))
    pitch = record(autopilot, 3000, lambda a: a.state.euler[1])
    assert pitch.min() >= -0.15 * (1.0 + 1e-9)
    assert pitch[-1] == pytest.approx(-0.15, rel=1e-3)


def test_the_yaw_follows_the_short_way_round():
    autopilot = make(attitude_emulation='second_order', initial_yaw=3.0)
    autopilot.command(angle_axes(yaw=-3.0, autopilot=autopilot))
    yaw = record(autopilot, 3000, lambda a: a.state.euler[2])
    unwrapped = np.unwrap(yaw)
    assert unwrapped.max() <= 3.0 + 2.0 * math.pi - 6.0 + 1e-6
    assert unwrapped[-1] == pytest.approx(2.0 * math.pi - 3.0, abs=1e-3)


@pytest.mark.parametrize('emulation', ['first_order', 'second_order'])
def test_the_attitude_delay_shifts_the_response(emulation):
    delay = 0.05

    def response(**extra):
        autopilot = make(attitude_emulation=emulation, **extra)
        autopilot.command(angle_axes(roll=0.1, autopilot=autopilot))
        return record(autopilot, 1500, lambda a: a.state.euler[0])

    plain, delayed = response(), response(attitude__delay=delay)
    ticks = int(round(delay / DT))
    assert np.all(np.abs(delayed[:ticks - 1]) < 1e-12)
    np.testing.assert_allclose(delayed[ticks:], plain[:-ticks], atol=1e-12)
    for level in (0.02, 0.05, 0.09):
        shift = int(np.argmax(delayed > level)) - int(np.argmax(plain > level))
        assert abs(shift - ticks) <= 1


def test_a_failed_motor_costs_thrust_but_no_torque_in_second_order_mode():
    autopilot = make(attitude_emulation='second_order', faults__motor__index=2,
                     faults__motor__fraction=0.4)
    autopilot.command(angle_axes(roll=0.05, autopilot=autopilot))
    autopilot.step(3.0)
    hover = autopilot.plant.hover_thrust / math.cos(0.05)
    assert autopilot.applied_inputs[0] == pytest.approx(hover * (1.0 - 0.4 / 4.0), rel=1e-6)
    assert autopilot.state.euler[0] == pytest.approx(0.05, abs=1e-4)


# -- drag --------------------------------------------------------------------------------------
def hover_state(roll=0.0, pitch=0.0, yaw=0.0, velocity=(0.0, 0.0, 0.0)):
    state = State.hover((0.0, 0.0, 5.0), yaw)
    x = state.to_vector()
    x[3:6] = velocity
    x[6:8] = roll, pitch
    return x


def drag_acceleration(model, x, wind, speed_sum, reference):
    """Acceleration [m/s^2] of ``model`` minus that of the drag-free ``reference``."""
    u = (model.params.hover_thrust, 0.0, 0.0, 0.0)
    return (model.derivative(x, u, 0.0, wind, speed_sum=speed_sum)[3:6]
            - reference.derivative(x, u, 0.0, wind, speed_sum=speed_sum)[3:6])


def test_rotor_drag_is_k_times_the_rotor_speed_sum_times_the_airspeed():
    params = load_vehicle('m100')
    k = 2.0e-4
    model, reference = QuadrotorModel(params, rotor_drag=k), QuadrotorModel(params)
    speeds = model.mixer.rotor_speeds((params.hover_thrust, 0.0, 0.0, 0.0))
    s = float(np.sum(speeds))
    # Level, held at hover in a 3 m/s wind from the east: v_air = (-3, 0, 0) m/s.
    wind = (3.0, 0.0, 0.0)
    force = params.mass * drag_acceleration(model, hover_state(), wind, s, reference)
    np.testing.assert_allclose(force, [k * s * 3.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(model.drag_force(hover_state(), wind, s), force, atol=1e-9)
    # Rolled by phi with the air moving along world y: only the body-y component counts and
    # the force lies along body y, (0, cos phi, sin phi) in ENU.
    phi = 0.3
    force = params.mass * drag_acceleration(model, hover_state(roll=phi, velocity=(0, 2.0, 0)),
                                            (0.0, 0.0, 0.0), s, reference)
    np.testing.assert_allclose(
        force, -k * s * 2.0 * math.cos(phi) * np.array([0.0, math.cos(phi), math.sin(phi)]),
        atol=1e-9)
    # Vertical airspeed is along the rotor axis: no rotor drag.
    x = hover_state(velocity=(0.0, 0.0, -2.0))
    np.testing.assert_allclose(drag_acceleration(model, x, wind=(0, 0, 0), speed_sum=s,
                                                 reference=reference), 0.0, atol=1e-12)


def test_the_autopilot_feeds_the_rotor_speeds_to_the_rotor_drag():
    k = 3.0e-4
    # A gust, not the mean wind: a vehicle started in the air is trimmed against the mean wind
    # (test_a_vehicle_started_in_a_steady_wind_holds_still), but not against a gust.
    calm_wind = {'faults.gust.start': 0.0, 'faults.gust.velocity': [2.0, 0.0, 0.0]}
    plain = Autopilot(config_from_params({**CALM, **calm_wind, 'attitude_emulation':
                                          'first_order'}))
    dragged = Autopilot(config_from_params({**CALM, **calm_wind, 'attitude_emulation':
                                            'first_order', 'drag.rotor_coefficient': k}))
    plain.step_ticks(1)
    dragged.step_ticks(1)
    s = 4.0 * math.sqrt(plain.plant.hover_thrust / (4.0 * plain.plant.thrust_coefficient))
    dv = dragged.state.velocity[0] - plain.state.velocity[0]
    # Gust blowing towards the east at 2 m/s on a vehicle at rest: v_air = -2 m/s on x.
    assert dv == pytest.approx(k * s * 2.0 / plain.plant.mass * DT, rel=0.01)


def test_quadratic_drag_is_c_times_the_airspeed_squared_per_axis():
    params = load_vehicle('m100')
    c = (0.05, 0.08, 0.12)
    model, reference = QuadrotorModel(params, quadratic_drag=c), QuadrotorModel(params)
    wind = (1.0, -1.0, 0.5)
    x = hover_state(yaw=0.7, velocity=(4.0, -3.0, -1.5))
    v_air = np.array([3.0, -2.0, -2.0])
    force = params.mass * drag_acceleration(model, x, wind, 2000.0, reference)
    np.testing.assert_allclose(force, -np.array(c) * np.abs(v_air) * v_air, atol=1e-9)
    assert abs(force[0]) == pytest.approx(c[0] * 9.0)


def test_drag_coefficients_are_validated_and_changeable_while_running():
    params = load_vehicle('m100')
    with pytest.raises(ValueError, match='rotor drag'):
        QuadrotorModel(params, rotor_drag=-1.0)
    with pytest.raises(ValueError, match='quadratic'):
        QuadrotorModel(params, quadratic_drag=(0.1, 0.1))
    with pytest.raises(ValueError, match='drag.quadratic'):
        config_from_params({'drag.quadratic': [0.1, -0.1, 0.0]})
    autopilot = make()
    autopilot.reconfigure(config_from_params({**CALM, 'drag.rotor_coefficient': 1e-4,
                                              'drag.quadratic': [0.1, 0.2, 0.3]}))
    assert autopilot.model.rotor_drag == 1e-4
    assert autopilot.model.quadratic_drag == (0.1, 0.2, 0.3)
    with pytest.raises(ValueError, match='motor_time_constant'):
        autopilot.reconfigure(config_from_params({**CALM, 'motor.time_constant': 0.03}))


# -- Gauss-Markov position noise -----------------------------------------------------------------
def noise_series(tau, sigma=0.03, samples=20000, period_ticks=20):
    channel = sensors.TelemetryChannel(
        'local_position', period_ticks, DT,
        sensors.ChannelConfig(noise=sigma, noise_correlation_time=tau), seed=7, index=2)
    clean = {'position': (1.0, -2.0, 3.0)}
    for k in range(samples):
        channel.sample(k * period_ticks, clean)
    values = np.array([data['position'] for _, _, data in channel.pop(samples * period_ticks)])
    return values - np.array(clean['position'])


def lag1(series):
    centred = series - series.mean()
    return float(np.sum(centred[1:] * centred[:-1]) / np.sum(centred * centred))


@pytest.mark.parametrize('tau', [0.2, 1.5])
def test_gauss_markov_noise_has_its_std_and_correlation(tau):
    sigma, period = 0.03, 20 * DT
    noise = noise_series(tau, sigma)
    for axis in range(3):
        assert noise[:, axis].std() == pytest.approx(sigma, rel=0.15)
        assert lag1(noise[:, axis]) == pytest.approx(math.exp(-period / tau), abs=0.02)


def test_white_noise_when_the_correlation_time_is_zero():
    noise = noise_series(0.0)
    for axis in range(3):
        assert noise[:, axis].std() == pytest.approx(0.03, rel=0.05)
        assert abs(lag1(noise[:, axis])) < 0.03


def test_the_correlation_time_reaches_the_local_position_channel_only():
    config = config_from_params({'local_position.noise': 0.02,
                                 'local_position.noise_correlation_time': 1.0})
    assert config.channel('local_position').noise_correlation_time == 1.0
    assert config.channel('velocity').noise_correlation_time == 0.0
    first = noise_series(1.0, samples=50)
    again = noise_series(1.0, samples=50)
    np.testing.assert_array_equal(first, again)


# -- the realistic preset ----------------------------------------------------------------
def test_the_preset_validates_and_is_not_shared():
    params = presets.realistic_params()
    config = config_from_params(params)
    assert config.attitude_emulation == 'second_order'
    assert config.attitude_natural_frequency == tuple(
        presets.REALISTIC_M100['attitude.natural_frequency'])
    assert config.motor_time_constant == 0.03
    assert config.channel('local_position').latency == pytest.approx(0.03)
    assert config.thrust_map.slope == pytest.approx(0.7389 * 1.1, rel=1e-4)
    preset = presets.REALISTIC_M100
    gain, delay = preset['attitude.gain'][0], preset['attitude.delay']
    params['attitude.gain'][0] = 0.5 * gain
    params['attitude.delay'] = 2.0 * delay
    assert presets.REALISTIC_M100['attitude.gain'][0] == gain
    assert presets.realistic_params()['attitude.delay'] == delay
    changed = presets.realistic_params({'seed': 3}, attitude__delay=0.05)
    assert (changed['attitude.delay'], changed['seed']) == (0.05, 3)
    with pytest.raises(ValueError, match='unknown'):
        presets.realistic_params(no_such_parameter=1.0)
    # The sim's defaults stay the ideal vehicle.
    default = AutopilotConfig()
    assert (default.attitude_emulation, default.motor_time_constant) == ('backstepping', 0.0)


def test_the_autopilot_hovers_under_the_preset():
    autopilot = Autopilot(config_from_params(presets.realistic_params()))
    start = autopilot.state.position
    for _ in range(500):
        autopilot.step(0.02)
        autopilot.pop_telemetry()
    state = autopilot.state
    assert np.all(np.isfinite(state.to_vector()))
    assert np.linalg.norm(state.position - start) < 1.0
    assert np.linalg.norm(state.velocity) < 0.5
    assert abs(state.euler[0]) < 0.2 and abs(state.euler[1]) < 0.2


def test_mixer_speeds_matches_the_limited_and_ideal_paths():
    params = load_vehicle('m100')
    mixer = Mixer(params)
    u = (params.hover_thrust, 0.1, -0.2, 0.05)
    np.testing.assert_array_equal(mixer.speeds(u), mixer.rotor_speeds(u))
    np.testing.assert_allclose(mixer.inputs(mixer.speeds(u, rotor_limits=False)), u, atol=1e-9)


# -- the trimmed start -----------------------------------------------------------------------
def test_hover_trim_balances_linear_and_quadratic_drag_analytically():
    """Without rotor drag the trim is closed-form: tan(tilt) = drag / weight, T = |thrust|."""
    params = load_vehicle('m100')
    c = (0.05, 0.06, 0.07)
    model = QuadrotorModel(params, quadratic_drag=c)
    w = 4.0
    roll, pitch, thrust = model.hover_trim(yaw=0.0, wind=(w, 0.0, 0.0))
    # v_air = -w on x: drag +x of rho_t w + c_x w^2; the thrust must point -x as much.
    drag = params.damping_translational[0] * w + c[0] * w * w
    weight = params.mass * params.gravity
    assert roll == pytest.approx(0.0, abs=1e-9)
    assert pitch == pytest.approx(-math.atan2(drag, weight), abs=1e-9)
    assert thrust == pytest.approx(math.hypot(drag, weight), rel=1e-9)
    # With rotor drag the trim is numerical; at it the vehicle does not accelerate.
    dragged = QuadrotorModel(params, rotor_drag=3.0e-4, quadratic_drag=c)
    for yaw, wind in ((0.7, (2.0, -3.0, 0.0)), (-2.0, (0.0, 5.0, 0.0))):
        roll, pitch, thrust = dragged.hover_trim(yaw=yaw, wind=wind)
        x = State.hover((0.0, 0.0, 2.0), yaw).to_vector()
        x[ROLL], x[PITCH] = roll, pitch
        u = (thrust, 0.0, 0.0, 0.0)
        speed_sum = float(np.sum(dragged.mixer.speeds(u)))
        np.testing.assert_allclose(
            dragged.derivative(x, u, 0.0, wind, speed_sum=speed_sum)[VEL], 0.0, atol=1e-8)
    with pytest.raises(ValueError, match='no hover equilibrium'):
        model.hover_trim(wind=(200.0, 0.0, 0.0))


def test_a_vehicle_started_in_a_steady_wind_holds_still():
    """Started in the air, the autopilot's own hold keeps the trim: no drift, no kick."""
    wind = {'wind.speed': 5.0, 'wind.towards_deg': 225.0, 'wind.turbulence': 0.0,
            'drag.rotor_coefficient': 2.0e-4, 'drag.quadratic': [0.05, 0.05, 0.07],
            'motor.time_constant': 0.03}
    for emulation in ('second_order', 'first_order'):
        vehicle = Autopilot(config_from_params({**CALM, **wind,
                                                'attitude_emulation': emulation}))
        start = vehicle.state
        assert math.degrees(math.hypot(start.euler[0], start.euler[1])) > 1.0   # leaning in
        vehicle.step(2.0)
        assert np.abs(vehicle.state.position - start.position).max() < 2e-3
        np.testing.assert_allclose(vehicle.state.euler, start.euler, atol=2e-3)
