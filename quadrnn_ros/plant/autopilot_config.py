"""Settings of the emulated M100 (:class:`~quadrnn_ros.plant.autopilot.Autopilot`).

Every setting has a flat name (the sim node's ROS parameter), listed in :data:`PARAMETERS` with
its default, unit, range and whether it may change while running. :func:`config_from_params`
turns such a mapping into an :class:`AutopilotConfig` and raises ValueError naming the culprit;
:meth:`Autopilot.reconfigure` applies the run-time changeable ones.
"""

from dataclasses import dataclass, field
import math
from typing import NamedTuple

import numpy as np

from quadrnn_ros.common import dji
from quadrnn_ros.common.params import load_vehicle
from quadrnn_ros.control.backstepping import AttitudeGains
from quadrnn_ros.plant import sensors
from quadrnn_ros.plant.disturbance import PAPER_WIND_BLOWING_TOWARDS_DEG, PAPER_WIND_SPEED_MPS

ATTITUDE_EMULATIONS = ('backstepping', 'first_order', 'second_order')

#: Reasons a setpoint can be rejected (keys of ``Autopilot.stats['rejected_by_reason']``).
REJECT_REASONS = ('axes_count', 'nonfinite', 'flag', 'unsupported', 'thrust', 'tilt', 'gps')
#: Slack [rad] on the max_tilt check (float rounding of a setpoint exactly at the limit).
TILT_TOLERANCE = 1e-6

_DEG = math.pi / 180.0


class ParamSpec(NamedTuple):
    """One setting of the autopilot (a ROS parameter of the sim node).

    Attributes:
        name: flat parameter name.
        default: default value (its Python type is the parameter's type; lists are arrays).
        description: meaning, unit and frame.
        minimum, maximum: inclusive range of a number (or of every element of an array), or
            None for no bound.
        runtime: True if it may be changed while the sim runs (:meth:`Autopilot.reconfigure`).
    """

    name: str
    default: object
    description: str
    minimum: object = None
    maximum: object = None
    runtime: bool = False


def _sensor_specs():
    specs = [
        ParamSpec('telemetry.latency', 0.0,
                  'delay [s] added to every telemetry topic (on top of <topic>.latency)',
                  0.0, 1.0, True),
        ParamSpec('telemetry.jitter', 0.0,
                  'extra delay [s] drawn uniformly in [0, jitter] per sample, every topic',
                  0.0, 1.0, True),
        ParamSpec('telemetry.drop_probability', 0.0,
                  'probability that a sample of any telemetry topic is lost (combined '
                  'independently with <topic>.drop_probability)', 0.0, 0.95, True),
    ]
    for topic in sensors.TELEMETRY_TOPICS:
        specs += [
            ParamSpec(f'{topic}.noise', 0.0,
                      f'noise standard deviation on {topic}: {sensors.NOISE_UNITS[topic]}',
                      0.0, 10.0, True),
            ParamSpec(f'{topic}.latency', 0.0, f'delay [s] of {topic} samples', 0.0, 1.0, True),
            ParamSpec(f'{topic}.jitter', 0.0,
                      f'extra delay [s] of {topic} samples, uniform in [0, jitter]',
                      0.0, 1.0, True),
            ParamSpec(f'{topic}.drop_probability', 0.0,
                      f'probability that a {topic} sample is lost', 0.0, 0.95, True),
        ]
    specs.append(ParamSpec('local_position.noise_correlation_time', 0.0,
                           'correlation time [s] of the local_position noise: 0 = white, '
                           '> 0 = first-order Gauss-Markov (GNSS-like wander) with stationary '
                           'standard deviation local_position.noise', 0.0, 100.0, True))
    specs.append(ParamSpec('imu.accel_noise', 0.0,
                           'noise standard deviation on the imu linear acceleration [m/s^2]',
                           0.0, 50.0, True))
    return specs


#: Every setting, in declaration order.
PARAMETERS = tuple([
    ParamSpec('vehicle', 'm100', "plant parameter set: 'm100', 'literature' or a YAML path"),
    ParamSpec('seed', 0, 'seed of turbulence, sensor noise, drops and the attitude RNN',
              0, 2 ** 31 - 1),
    ParamSpec('physics_rate_hz', 1000.0, 'physics (RK4) and attitude-loop rate [Hz]',
              200.0, 10000.0),
    ParamSpec('initial_position', [0.0, 0.0, 2.0],
              'start position [m], ENU; the vehicle starts in the air at rest (hover)',
              -1000.0, 1000.0),
    ParamSpec('initial_yaw', 0.0, 'start ENU yaw [rad]', -math.pi, math.pi),
    ParamSpec('attitude_emulation', 'backstepping',
              "the drone's attitude loop: 'backstepping' (the paper's attitude law), "
              "'first_order' or 'second_order' (first- or second-order response of each "
              'Euler angle to its command)'),
    ParamSpec('model_error', -0.2,
              "relative error of the emulated attitude law's m, J, damping against the "
              'plant (-0.2: nominal 20 % below the plant)', -0.9, 1.0),
    ParamSpec('attitude_adaptive', True,
              'backstepping attitude law with its RNN observer and robust term (false: '
              'classical law)'),
    ParamSpec('attitude_time_constant', [0.25, 0.25, 0.25],
              'first_order: time constants [s] of roll, pitch, yaw', 0.01, 5.0),
    ParamSpec('attitude.natural_frequency', [7.07, 7.07, 4.0],
              'second_order: natural frequencies wn [rad/s] of roll, pitch, yaw (default: '
              'an identified M100 attitude loop)', 0.5, 100.0),
    ParamSpec('attitude.damping', [1.0, 1.0, 1.0],
              'second_order: damping ratios zeta [-] of roll, pitch, yaw', 0.05, 5.0),
    ParamSpec('attitude.gain', [1.0, 1.0, 1.0],
              'second_order: steady-state gain [-] from commanded to reached roll, pitch, '
              'yaw (an M100 was measured at ~1.1 on roll and pitch)', 0.5, 1.5),
    ParamSpec('attitude.delay', 0.0,
              'transport delay [s] of the attitude command before the inner loop (whole '
              'physics ticks), every attitude_emulation', 0.0, 0.2),
    ParamSpec('rotor_limits', True, 'pass the commanded u1..u4 through the rotor-speed limits'),
    ParamSpec('motor.time_constant', 0.0,
              'first-order lag [s] of each rotor speed towards the mixer command '
              '(first_order/second_order: of the total thrust); 0 = instant', 0.0, 0.2),
    ParamSpec('drag.rotor_coefficient', 0.0,
              'rotor (induced) drag k [N s^2/(m rad)]: force -k sum(w_i) v_air in the body '
              'x-y plane (w_i rotor speeds [rad/s], v_air air-relative velocity [m/s])',
              0.0, 0.01, True),
    ParamSpec('drag.quadratic', [0.0, 0.0, 0.0],
              'quadratic drag c [N s^2/m^2] per ENU axis: force -c |v_air| v_air on each '
              "world axis (on top of the vehicle's linear damping)", 0.0, 10.0, True),
    ParamSpec('ground_truth_rate_hz', 50.0,
              'rate [Hz] of the ground-truth odometry, wind and applied-input topics',
              1.0, 1000.0),
    ParamSpec('thrust_map.offset_percent', 8.945,
              "autopilot's own map: thrust command [%] at zero thrust", -50.0, 50.0, True),
    ParamSpec('thrust_map.slope', 0.7389,
              "autopilot's own map: thrust command per newton [%/N]", 0.05, 10.0, True),
    ParamSpec('max_tilt', dji.M100_MAX_TILT_DEG * _DEG,
              'largest accepted tilt acos(cos roll cos pitch) of an angle setpoint [rad]; '
              'larger ones are rejected; also the tilt limit of the velocity loops (default '
              '30 deg: the M100 range of the Onboard SDK 3.x appendix)', 0.05, 1.2, True),
    ParamSpec('limits.thrust_min_percent', dji.M100_THRUST_RANGE_PERCENT[0],
              'lowest accepted thrust setpoint [%]; lower ones are rejected (default 10: the '
              'M100 range of the Onboard SDK 3.x appendix)', 0.0, 100.0, True),
    ParamSpec('limits.thrust_max_percent', dji.M100_THRUST_RANGE_PERCENT[1],
              'highest accepted thrust setpoint [%]; higher ones are rejected (default 100: '
              'Onboard SDK 3.x appendix)', 0.0, 100.0, True),
    ParamSpec('limits.max_vertical_speed', dji.M100_MAX_VERTICAL_SPEED,
              'vertical velocity setpoints [m/s] are clamped to +-this (default 4: Onboard SDK '
              '3.x appendix, M100)', 0.1, 10.0, True),
    ParamSpec('limits.max_horizontal_speed', dji.M100_MAX_HORIZONTAL_SPEED,
              'each horizontal velocity setpoint axis [m/s] is clamped to +-this (default 10: '
              'Onboard SDK 3.x appendix, M100)', 0.1, 30.0, True),
    ParamSpec('limits.max_yaw_rate', dji.M100_MAX_YAW_RATE_DEG * _DEG,
              'yaw-rate setpoints [rad/s] are clamped to +-this (default 100 deg/s: Onboard '
              'SDK 3.x appendix, M100)', 0.1, 5.0, True),
    ParamSpec('start_in_air', True,
              'start hovering at initial_position with control authority held and the local '
              'reference set (flight status 3); false: on the ground (initial_position z must '
              'be 0), flight status 1, authority, local reference and take-off through the '
              'bring-up services'),
    ParamSpec('gps.health', 5,
              'GPS signal health 0..5 on /dji_sdk/gps_health (set_local_pos_ref needs > 3, '
              'horizontal velocity setpoints >= 3)', 0, 5, True),
    ParamSpec('guidance', False,
              'a working Guidance system is fitted: horizontal velocity setpoints fly without '
              'GPS (Onboard SDK 3.x appendix)', None, None, True),
    ParamSpec('rc.mode', 'F',
              "remote controller mode switch: 'F' (API control allowed), 'A' or 'P'; leaving "
              'F revokes control authority', None, None, True),
    ParamSpec('setpoint_timeout', 0.5,
              'with no valid setpoint for this long [s] the autopilot brakes and hovers',
              0.02, 10.0, True),
    ParamSpec('wind.speed', PAPER_WIND_SPEED_MPS, 'mean horizontal wind speed [m/s]',
              0.0, 20.0, True),
    ParamSpec('wind.towards_deg', PAPER_WIND_BLOWING_TOWARDS_DEG,
              'direction the wind blows towards [deg], ENU azimuth counter-clockwise from east '
              '(225 = south-west)', -360.0, 360.0, True),
    ParamSpec('wind.turbulence', 0.3,
              'Dryden turbulence intensity sigma_u = sigma_v [m/s] (sigma_w = half; '
              'L = 200, 200, 50 m); 0 for a steady wind', 0.0, 5.0, True),
    ParamSpec('sinusoid.enabled', False,
              "apply the paper's disturbance amplitude sin(omega t) on both subsystems",
              None, None, True),
    ParamSpec('sinusoid.amplitude', 0.2,
              'sinusoid amplitude [m/s^2 translational, rad/s^2 rotational]', 0.0, 10.0, True),
    ParamSpec('sinusoid.omega', 0.6, 'sinusoid angular frequency [rad/s]', 0.0, 100.0, True),
] + _sensor_specs() + [
    ParamSpec('faults.nan.topic', '',
              "telemetry topic whose float fields turn NaN during the burst ('all' = every "
              "telemetry topic, '' = none)",
              None, None, True),
    ParamSpec('faults.nan.start', 0.0, 'NaN burst start [s] of simulated time',
              0.0, 1.0e6, True),
    ParamSpec('faults.nan.duration', 0.0, 'NaN burst length [s]', 0.0, 1.0e6, True),
    ParamSpec('faults.freeze.topic', '',
              'telemetry topic that repeats its last value during the window (stuck sensor; '
              "'all' = every telemetry topic, '' = none)", None, None, True),
    ParamSpec('faults.freeze.start', 0.0, 'frozen-sensor start [s]', 0.0, 1.0e6, True),
    ParamSpec('faults.freeze.duration', 0.0, 'frozen-sensor length [s]', 0.0, 1.0e6, True),
    ParamSpec('faults.blackout.topic', '',
              'telemetry topic whose samples arriving in the window are lost (telemetry '
              "stopped; 'all' = every telemetry topic, '' = none)", None, None, True),
    ParamSpec('faults.blackout.start', 0.0, 'telemetry blackout start [s]', 0.0, 1.0e6, True),
    ParamSpec('faults.blackout.duration', 0.0, 'telemetry blackout length [s]', 0.0, 1.0e6,
              True),
    ParamSpec('faults.gust.start', 0.0, 'wind gust step onset [s]', 0.0, 1.0e6, True),
    ParamSpec('faults.gust.velocity', [0.0, 0.0, 0.0],
              'wind added from the onset on [m/s], ENU', -30.0, 30.0, True),
    ParamSpec('faults.motor.index', 0,
              'rotor that loses thrust: 1 front-left, 2 front-right, 3 back-right, '
              '4 back-left; 0 = none', 0, 4, True),
    ParamSpec('faults.motor.start', 0.0, 'motor fault onset [s]', 0.0, 1.0e6, True),
    ParamSpec('faults.motor.fraction', 0.0,
              "fraction of that rotor's thrust (and torque) lost, 0..1", 0.0, 1.0, True),
    ParamSpec('faults.payload.start', 0.0, 'payload mass step time [s]', 0.0, 1.0e6, True),
    ParamSpec('faults.payload.mass', 0.0,
              'mass added to the plant from the step on [kg] (negative: dropped)',
              -1.0, 3.0, True),
    ParamSpec('faults.gps.start', 0.0, 'GPS degradation start [s]', 0.0, 1.0e6, True),
    ParamSpec('faults.gps.duration', 0.0, 'GPS degradation length [s]', 0.0, 1.0e6, True),
    ParamSpec('faults.gps.health', 0,
              'GPS health 0..5 during the degradation window', 0, 5, True),
])

PARAMETER_SPECS = {spec.name: spec for spec in PARAMETERS}


def default_params():
    """Return a fresh dict of every setting's default value (lists copied)."""
    return {spec.name: (list(spec.default) if isinstance(spec.default, list) else spec.default)
            for spec in PARAMETERS}


@dataclass(frozen=True)
class VelocityLoopConfig:
    """Gains and limits of the emulated DJI velocity/height loops (per ENU axis).

    Attributes:
        horizontal_gain: velocity error to acceleration [1/s].
        horizontal_integral: integral gain [1/s^2].
        vertical_gain: [1/s]; vertical_integral: [1/s^2].
        position_hold_gain: stable mode: position error to velocity [1/s].
        height_gain: VERTICAL_POSITION: height error to vertical velocity [1/s].
        max_horizontal_speed: per horizontal axis [m/s]; max_vertical_speed: [m/s];
            max_yaw_rate: [rad/s] (the M100's setpoint ranges of the Onboard SDK 3.x appendix;
            commands beyond them are clamped).
        integral_limit: bound on each integrator's acceleration contribution [m/s^2].
    """

    horizontal_gain: float = 2.0
    horizontal_integral: float = 0.5
    vertical_gain: float = 3.0
    vertical_integral: float = 1.0
    position_hold_gain: float = 1.0
    height_gain: float = 1.2
    max_horizontal_speed: float = 10.0
    max_vertical_speed: float = 4.0
    max_yaw_rate: float = dji.M100_MAX_YAW_RATE_DEG * _DEG
    integral_limit: float = 3.0


@dataclass(frozen=True)
class FaultConfig:
    """Injected faults. Times are simulated seconds.

    Attributes:
        nan: :class:`~quadrnn_ros.plant.sensors.FaultWindow` of a NaN burst.
        freeze: window of a frozen (stuck) sensor.
        blackout: window in which arriving samples are lost (telemetry stopped).
        gust_start: gust onset [s]; gust_velocity: (3,) added wind [m/s] ENU.
        motor_index: 1..4 (rotor numbering of plant.model), 0 = none; motor_start [s];
            motor_fraction: thrust fraction lost, 0..1.
        payload_start [s]; payload_mass: mass added [kg].
        gps_start, gps_duration [s]; gps_health: GPS health 0..5 inside that window.
    """

    nan: sensors.FaultWindow = field(default_factory=sensors.FaultWindow)
    freeze: sensors.FaultWindow = field(default_factory=sensors.FaultWindow)
    blackout: sensors.FaultWindow = field(default_factory=sensors.FaultWindow)
    gust_start: float = 0.0
    gust_velocity: tuple = (0.0, 0.0, 0.0)
    motor_index: int = 0
    motor_start: float = 0.0
    motor_fraction: float = 0.0
    payload_start: float = 0.0
    payload_mass: float = 0.0
    gps_start: float = 0.0
    gps_duration: float = 0.0
    gps_health: int = 0


@dataclass(frozen=True)
class EnvironmentConfig:
    """Wind and the paper's sinusoidal disturbance.

    Attributes:
        wind_speed: mean horizontal speed [m/s]; wind_towards_deg: ENU azimuth it blows towards.
        turbulence: Dryden sigma_u = sigma_v [m/s] (sigma_w half), 0 = steady.
        sinusoid, sinusoid_amplitude [m/s^2, rad/s^2], sinusoid_omega [rad/s].
    """

    wind_speed: float = PAPER_WIND_SPEED_MPS
    wind_towards_deg: float = PAPER_WIND_BLOWING_TOWARDS_DEG
    turbulence: float = 0.3
    sinusoid: bool = False
    sinusoid_amplitude: float = 0.2
    sinusoid_omega: float = 0.6


@dataclass(frozen=True)
class AutopilotConfig:
    """Everything that defines a simulated M100 (see :data:`PARAMETERS` for the meanings)."""

    vehicle: str = 'm100'
    seed: int = 0
    physics_dt: float = 1e-3
    initial_position: tuple = (0.0, 0.0, 2.0)
    initial_yaw: float = 0.0
    attitude_emulation: str = 'backstepping'
    model_error: float = -0.2
    attitude_adaptive: bool = True
    attitude_time_constant: tuple = (0.25, 0.25, 0.25)
    attitude_natural_frequency: tuple = (7.07, 7.07, 4.0)
    attitude_damping: tuple = (1.0, 1.0, 1.0)
    attitude_gain: tuple = (1.0, 1.0, 1.0)
    attitude_delay: float = 0.0
    motor_time_constant: float = 0.0
    rotor_drag: float = 0.0
    quadratic_drag: tuple = (0.0, 0.0, 0.0)
    attitude_gains: AttitudeGains = field(default_factory=lambda: AttitudeGains(
        m1=8.0, m2=10.0, beta=1.0, filter_bandwidth=30.0))
    rotor_limits: bool = True
    ground_truth_period: float = 0.02
    thrust_map: dji.ThrustMap = field(default_factory=dji.ThrustMap)
    max_tilt: float = dji.M100_MAX_TILT_DEG * _DEG
    thrust_range: tuple = dji.M100_THRUST_RANGE_PERCENT
    start_in_air: bool = True
    gps_health: int = 5
    guidance: bool = False
    rc_mode: str = 'F'
    setpoint_timeout: float = 0.5
    velocity_loop: VelocityLoopConfig = field(default_factory=VelocityLoopConfig)
    environment: EnvironmentConfig = field(default_factory=EnvironmentConfig)
    channels: tuple = ()
    faults: FaultConfig = field(default_factory=FaultConfig)

    def channel(self, topic):
        """Return the :class:`~quadrnn_ros.plant.sensors.ChannelConfig` of a topic."""
        return dict(self.channels).get(topic, sensors.ChannelConfig())


def _check_value(spec, value):
    """Return ``value`` converted to the type of ``spec.default``; ValueError if invalid."""
    name, default = spec.name, spec.default
    if isinstance(default, bool):
        if not isinstance(value, (bool, np.bool_)):
            raise ValueError(f'{name} must be true or false, got {value!r}')
        return bool(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ValueError(f'{name} must be a string, got {value!r}')
        return value
    if isinstance(default, list):
        try:
            values = [float(v) for v in value]
        except (TypeError, ValueError):
            raise ValueError(f'{name} must be a list of {len(default)} numbers, '
                             f'got {value!r}') from None
        if len(values) != len(default):
            raise ValueError(f'{name} must have {len(default)} entries, got {len(values)}')
        for v in values:
            _check_range(spec, v)
        return values
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ValueError(f'{name} must be an integer, got {value!r}')
        _check_range(spec, int(value))
        return int(value)
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f'{name} must be a number, got {value!r}')
    value = float(value)
    _check_range(spec, value)
    return value


def _check_range(spec, value):
    if not math.isfinite(value):
        raise ValueError(f'{spec.name} must be finite, got {value}')
    if spec.minimum is not None and value < spec.minimum:
        raise ValueError(f'{spec.name} must be >= {spec.minimum}, got {value}')
    if spec.maximum is not None and value > spec.maximum:
        raise ValueError(f'{spec.name} must be <= {spec.maximum}, got {value}')


def validate_params(params):
    """Return a complete, type-checked copy of a flat settings mapping (defaults filled in).

    Raises:
        ValueError: for an unknown name or a value of the wrong type or out of its range; the
            message names the parameter.
    """
    unknown = sorted(set(params) - set(PARAMETER_SPECS))
    if unknown:
        raise ValueError(f'unknown sim parameter(s): {", ".join(unknown)}')
    out = default_params()
    for name, value in params.items():
        out[name] = _check_value(PARAMETER_SPECS[name], value)
    return out


def config_from_params(params):
    """Build an :class:`AutopilotConfig` from a flat settings mapping (see :data:`PARAMETERS`).

    Missing names take their defaults. Cross-field checks: the attitude emulation must be
    known, the physics rate must make whole ticks of the M100's telemetry periods and of the
    ground-truth period, a fault topic must be a telemetry topic, a motor fault needs a
    fraction in (0, 1], 100 % thrust must lift more than the vehicle's weight, and the payload
    must leave the vehicle a positive mass.

    Raises:
        ValueError: naming the offending parameter(s).
    """
    p = validate_params(params)
    if p['attitude_emulation'] not in ATTITUDE_EMULATIONS:
        raise ValueError(f'attitude_emulation must be one of {list(ATTITUDE_EMULATIONS)}, '
                         f'got {p["attitude_emulation"]!r}')
    dt = 1.0 / p['physics_rate_hz']
    for topic, rate in list(sensors.RATES_HZ.items()) + [
            ('ground_truth', p['ground_truth_rate_hz'])]:
        ratio = 1.0 / (rate * dt)
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ValueError(f'physics_rate_hz ({p["physics_rate_hz"]}) must be a whole '
                             f'multiple of the {topic} rate ({rate} Hz)')
    thrust_map = dji.ThrustMap(offset_percent=p['thrust_map.offset_percent'],
                               slope=p['thrust_map.slope'], min_percent=0.0,
                               max_percent=100.0)
    plant = load_vehicle(p['vehicle'])
    if thrust_map.to_newtons(100.0) <= plant.hover_thrust:
        raise ValueError(f'thrust_map: 100 % gives {thrust_map.to_newtons(100.0):.3g} N, not '
                         f'more than the {plant.hover_thrust:.3g} N the vehicle weighs')
    channels = []
    for topic in sensors.TELEMETRY_TOPICS:
        p_drop = 1.0 - (1.0 - p['telemetry.drop_probability']) * (
            1.0 - p[f'{topic}.drop_probability'])
        if p_drop >= 1.0:
            raise ValueError(f'{topic}: combined drop probability must stay below 1')
        channels.append((topic, sensors.ChannelConfig(
            noise=p[f'{topic}.noise'],
            accel_noise=p['imu.accel_noise'] if topic == 'imu' else 0.0,
            noise_correlation_time=(p['local_position.noise_correlation_time']
                                    if topic == 'local_position' else 0.0),
            latency=p['telemetry.latency'] + p[f'{topic}.latency'],
            jitter=p['telemetry.jitter'] + p[f'{topic}.jitter'],
            drop_probability=p_drop)))
    for kind in ('nan', 'freeze', 'blackout'):
        topic = p[f'faults.{kind}.topic']
        if topic not in ('', sensors.ALL_TOPICS) + sensors.TELEMETRY_TOPICS:
            raise ValueError(f'faults.{kind}.topic must be one of '
                             f'{list(sensors.TELEMETRY_TOPICS)}, {sensors.ALL_TOPICS!r} or '
                             f'empty, got {topic!r}')
    if p['faults.motor.index'] and not 0.0 < p['faults.motor.fraction'] <= 1.0:
        raise ValueError('faults.motor.fraction must be in (0, 1] when faults.motor.index is '
                         f'set, got {p["faults.motor.fraction"]}')
    if p['limits.thrust_min_percent'] >= p['limits.thrust_max_percent']:
        raise ValueError('limits.thrust_min_percent must be below limits.thrust_max_percent, '
                         f"got {p['limits.thrust_min_percent']} .. "
                         f"{p['limits.thrust_max_percent']}")
    if p['rc.mode'] not in dji.RC_MODE_VALUES:
        raise ValueError(f'rc.mode must be one of {list(dji.RC_MODE_VALUES)}, got '
                         f"{p['rc.mode']!r}")
    if not p['start_in_air'] and p['initial_position'][2] != 0.0:
        raise ValueError('start_in_air false starts on the ground: initial_position z must be '
                         f"0, got {p['initial_position'][2]}")
    if plant.mass + p['faults.payload.mass'] <= 0.1 * plant.mass:
        raise ValueError(f'faults.payload.mass ({p["faults.payload.mass"]} kg) would leave '
                         f'the {plant.mass} kg vehicle without mass')
    faults = FaultConfig(
        nan=sensors.FaultWindow(p['faults.nan.topic'], p['faults.nan.start'],
                                p['faults.nan.duration']),
        freeze=sensors.FaultWindow(p['faults.freeze.topic'], p['faults.freeze.start'],
                                   p['faults.freeze.duration']),
        blackout=sensors.FaultWindow(p['faults.blackout.topic'], p['faults.blackout.start'],
                                     p['faults.blackout.duration']),
        gust_start=p['faults.gust.start'], gust_velocity=tuple(p['faults.gust.velocity']),
        motor_index=p['faults.motor.index'], motor_start=p['faults.motor.start'],
        motor_fraction=p['faults.motor.fraction'], payload_start=p['faults.payload.start'],
        payload_mass=p['faults.payload.mass'], gps_start=p['faults.gps.start'],
        gps_duration=p['faults.gps.duration'], gps_health=p['faults.gps.health'])
    environment = EnvironmentConfig(
        wind_speed=p['wind.speed'], wind_towards_deg=p['wind.towards_deg'],
        turbulence=p['wind.turbulence'], sinusoid=p['sinusoid.enabled'],
        sinusoid_amplitude=p['sinusoid.amplitude'], sinusoid_omega=p['sinusoid.omega'])
    return AutopilotConfig(
        vehicle=p['vehicle'], seed=p['seed'], physics_dt=dt,
        initial_position=tuple(p['initial_position']), initial_yaw=p['initial_yaw'],
        attitude_emulation=p['attitude_emulation'], model_error=p['model_error'],
        attitude_adaptive=p['attitude_adaptive'],
        attitude_time_constant=tuple(p['attitude_time_constant']),
        attitude_natural_frequency=tuple(p['attitude.natural_frequency']),
        attitude_damping=tuple(p['attitude.damping']), attitude_gain=tuple(p['attitude.gain']),
        attitude_delay=p['attitude.delay'], motor_time_constant=p['motor.time_constant'],
        rotor_drag=p['drag.rotor_coefficient'], quadratic_drag=tuple(p['drag.quadratic']),
        rotor_limits=p['rotor_limits'], ground_truth_period=1.0 / p['ground_truth_rate_hz'],
        thrust_map=thrust_map, max_tilt=p['max_tilt'],
        thrust_range=(p['limits.thrust_min_percent'], p['limits.thrust_max_percent']),
        start_in_air=p['start_in_air'], gps_health=p['gps.health'], guidance=p['guidance'],
        rc_mode=p['rc.mode'], setpoint_timeout=p['setpoint_timeout'],
        velocity_loop=VelocityLoopConfig(
            max_horizontal_speed=p['limits.max_horizontal_speed'],
            max_vertical_speed=p['limits.max_vertical_speed'],
            max_yaw_rate=p['limits.max_yaw_rate']),
        environment=environment, channels=tuple(channels), faults=faults)
