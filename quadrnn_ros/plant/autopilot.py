"""The vehicle side of a DJI Matrice 100: plant, environment and an emulated onboard autopilot.

ROS-free and clock-free (time is counted in physics ticks and advanced by :meth:`Autopilot.step`),
deterministic given the seed. The sim node is thin glue around this class.

What it emulates
----------------
* **Setpoint validation** (:meth:`Autopilot.command`): the Joy axes ``[x, y, z, yaw, flag]`` of
  ``/dji_sdk/flight_control_setpoint_generic`` go through :meth:`quadrnn_ros.common.dji.Setpoint.
  from_axes` (5 finite axes, known and supported flag), then through the autopilot's own checks:
  HORIZONTAL_POSITION is not emulated; in VERTICAL_THRUST mode the thrust must lie in
  [``limits.thrust_min_percent``, ``limits.thrust_max_percent``] (10..100 %); in HORIZONTAL_ANGLE
  mode the tilt of the commanded attitude, ``acos(cos roll cos pitch)``, must not exceed
  ``max_tilt`` (30 deg); horizontal velocity needs GPS health >= 3 or ``guidance`` (the
  Onboard SDK 3.x appendix's entry condition). A rejected setpoint changes nothing (the last
  valid command is held) and the result says why. Vertical velocities (+-4 m/s), each horizontal
  velocity axis (+-10 m/s) and yaw rates (+-100 deg/s) are clamped, not rejected (counted in
  ``stats['clamped']``). The defaults are the M100's documented ranges (Onboard SDK 3.x
  appendix); DJI documents the ranges but not what the flight controller does beyond them, so
  reject (angle, thrust) versus clamp (velocities, yaw rate) is this emulation's assumption.
* **Setpoint timeout**: with no valid setpoint for ``setpoint_timeout`` seconds (and before the
  first one) the autopilot brakes and hovers: zero ground-frame velocity, zero yaw rate, stable
  mode (it holds the position where the brake began), like the M100's own autopilot. Without
  GPS (health < 3, no ``guidance``) it holds a level attitude with zero vertical velocity and
  yaw rate instead and drifts with the wind (an assumption: DJI does not document it).
* **Flight status, authority, GPS, remote**: :mod:`quadrnn_ros.plant.flight_tasks` runs the
  bring-up (take-off, landing, go home, control authority, local reference) on top of this
  class and sets :attr:`Autopilot.reported_status`.
* **Modes** (flag bits of :mod:`quadrnn_ros.common.dji`): horizontal ANGLE (roll, pitch [rad]: with
  HORIZONTAL_BODY the FLU / ZYX Euler angles, with HORIZONTAL_GROUND tilts about the ENU axes that
  rotate with the yaw, :func:`~quadrnn_ros.common.dji.ground_to_body_angles`) or VELOCITY ([m/s],
  ENU ground frame or FLU body frame rotated by the yaw); vertical THRUST ([%] -> N through the
  autopilot's own :class:`~quadrnn_ros.common.dji.ThrustMap`, so a mismatch with the controller's
  map can be set), VELOCITY ([m/s] up) or POSITION (height above take-off [m]); yaw ANGLE (ENU
  [rad]) or RATE ([rad/s], integrated into a yaw target). The velocity loops (PI per axis with the
  airframe's own mass, plus a position hold in stable mode while the commanded velocity is zero)
  stand in for DJI's; their gains are :class:`VelocityLoopConfig`.
* **Attitude loop**, run at the physics rate: ``'backstepping'`` is the paper's attitude law
  (:class:`~quadrnn_ros.control.backstepping.AttitudeBackstepping`, with its RNN observer by
  default) on a nominal model ``model_error`` away from the plant; ``'first_order'`` replaces the
  rotational dynamics by a first-order response of each Euler angle to its command with time
  constants ``attitude_time_constant`` (the M100's identified ~0.25 s); ``'second_order'`` by
  ``ddot = wn^2 (gain cmd - angle) - 2 zeta wn dot`` (``attitude.natural_frequency``,
  ``attitude.damping``, ``attitude.gain``; ETH Zurich's M100 identification by default), yaw on
  the wrapped error. Both emulations are exact per tick (command held over the tick) and
  overwrite the rotational state after the rigid-body step, so the torques of a failed motor are
  not felt, only its thrust loss. ``attitude.delay`` delays the attitude command by whole ticks
  (a FIFO) before any of the three loops.
* **Motors**: ``motor.time_constant`` lags each rotor speed towards the mixer's command
  (backstepping; torques lag too) or the total thrust (the emulated modes), exactly per tick.
* **Physics**: :class:`~quadrnn_ros.plant.model.QuadrotorModel` of the vehicle's true parameters,
  RK4 at ``physics_rate_hz`` (1 kHz), with optional rotor drag and quadratic drag
  (``drag.*``), wind = mean + Dryden turbulence (+ gust step), optional paper sinusoid, and a
  ground plane at z = 0 (no penetration, no friction model).
* **Telemetry** at the M100 rates through :class:`~quadrnn_ros.plant.sensors.TelemetryChannel`
  (noise, white or Gauss-Markov on local_position, drops, latency with jitter, NaN bursts, frozen
  sensor), plus a perfect ground-truth
  channel.
* **Faults** (:class:`FaultConfig`): NaN burst, frozen sensor and blackout (telemetry stopped)
  on one telemetry topic or all of them, a wind gust step,
  one rotor's thrust reduced by a fraction (scaled in the mixer output), a payload mass step.

Parameters
----------
Every setting has a flat name (the sim node's ROS parameter), listed in :data:`PARAMETERS` with
its default, unit, range and whether it may change while running. :func:`config_from_params`
turns such a mapping into an :class:`AutopilotConfig` and raises ValueError naming the culprit;
:meth:`Autopilot.reconfigure` applies the run-time changeable ones.
"""

from collections import deque
from dataclasses import dataclass, field
import math
from typing import NamedTuple

import numpy as np

from quadrnn_ros.common import dji
from quadrnn_ros.common.params import load_vehicle
from quadrnn_ros.common.rotations import euler_rates_to_body_rates, euler_to_quaternion, wrap_angle
from quadrnn_ros.common.state import (ATT, PITCH, POS, RATE, ROLL, State, VEL, VZ, X, Y, YAW,
                                      Z)
from quadrnn_ros.control.backstepping import AttitudeBackstepping, AttitudeGains
from quadrnn_ros.control.contract import Limits, thrust_vector_to_attitude
from quadrnn_ros.control.rnn import RNNConfig, RNNObserver
from quadrnn_ros.plant import sensors
from quadrnn_ros.plant.disturbance import (DrydenTurbulence, GustStep,
                                           PAPER_WIND_BLOWING_TOWARDS_DEG, PAPER_WIND_SPEED_MPS,
                                           SinusoidalDisturbance, Wind, wind_from_speed_direction)
from quadrnn_ros.plant.model import FirstOrderLag, QuadrotorModel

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


def second_order_transition(natural_frequency, damping, dt):
    """Return the exact one-tick transition (2, 2) of ``e'' = -wn^2 e - 2 zeta wn e'``.

    ``expm(A dt)`` with ``A = [[0, 1], [-wn^2, -2 zeta wn]]``, acting on (error [rad], rate
    [rad/s]); exact for every damping (under-, critically and over-damped).

    Args:
        natural_frequency: wn [rad/s] > 0.
        damping: zeta [-] >= 0.
        dt: tick [s] > 0.
    """
    wn, zeta, dt = float(natural_frequency), float(damping), float(dt)
    if not (math.isfinite(wn) and wn > 0.0 and math.isfinite(zeta) and zeta >= 0.0
            and math.isfinite(dt) and dt > 0.0):
        raise ValueError(f'need wn > 0, zeta >= 0, dt > 0; got {wn}, {zeta}, {dt}')
    sigma = zeta * wn
    q2 = wn * wn * (zeta * zeta - 1.0)
    x2 = q2 * dt * dt
    if abs(x2) < 1e-8:
        cosh_q = 1.0 + 0.5 * x2
        sinh_q = dt * (1.0 + x2 / 6.0)
    elif q2 > 0.0:
        q = math.sqrt(q2)
        cosh_q, sinh_q = math.cosh(q * dt), math.sinh(q * dt) / q
    else:
        q = math.sqrt(-q2)
        cosh_q, sinh_q = math.cos(q * dt), math.sin(q * dt) / q
    # expm(A dt) = exp(-sigma dt) (cosh(q dt) I + sinh(q dt)/q (A + sigma I)), (A + sigma I)^2
    # = q^2 I.
    decay = math.exp(-sigma * dt)
    return decay * np.array([[cosh_q + sinh_q * sigma, sinh_q],
                             [-sinh_q * wn * wn, cosh_q - sinh_q * sigma]])


class CommandResult(NamedTuple):
    """Outcome of :meth:`Autopilot.command`.

    Attributes:
        accepted: True if the setpoint now drives the vehicle.
        reason: '' if accepted, else why it was rejected (human readable).
        category: '' or one of :data:`REJECT_REASONS`.
        setpoint: the parsed :class:`~quadrnn_ros.common.dji.Setpoint` (None if it did not parse).
    """

    accepted: bool
    reason: str
    category: str
    setpoint: object


@dataclass
class _Active:
    """The command the autopilot is flying (decoded once, used every physics tick)."""

    setpoint: object
    horizontal: str
    vertical: str
    yaw: str
    frame: str
    stable: bool
    brake: bool
    direct: object = None


_BRAKE = dji.Setpoint.brake()
#: The autopilot's own hold without GPS (assumption: the M100 cannot hold a horizontal velocity
#: then, so it holds a level attitude and drifts with the wind, as in its ATTI mode).
_LEVEL_HOLD = dji.Setpoint.level_hold()


def _decode(setpoint, brake=False, thrust_map=None):
    """Return the :class:`_Active` of a setpoint.

    For angle + thrust + yaw angle in the body frame (the controller's 0x22) the targets do not
    depend on the state, so (thrust [N], desired (roll, pitch, yaw) [rad]) is computed once here.
    """
    modes = setpoint.modes
    active = _Active(setpoint, modes.horizontal, modes.vertical, modes.yaw, modes.frame,
                     modes.stable, brake)
    if thrust_map is not None and (modes.horizontal, modes.vertical, modes.yaw, modes.frame) == (
            'angle', 'thrust', 'angle', 'body'):
        thrust = max(0.0, thrust_map.to_newtons(setpoint.z))
        active.direct = (thrust, np.array([setpoint.roll, setpoint.pitch, setpoint.yaw]))
    return active


class Autopilot:
    """A simulated M100: plant + environment + emulated onboard autopilot + telemetry."""

    def __init__(self, config=None):
        """Build the vehicle at rest at ``config.initial_position`` (in the air, hovering)."""
        self.config = config if config is not None else AutopilotConfig()
        cfg = self.config
        if cfg.attitude_emulation not in ATTITUDE_EMULATIONS:
            raise ValueError(f'attitude_emulation must be one of {list(ATTITUDE_EMULATIONS)}')
        self.plant = load_vehicle(cfg.vehicle)
        self.model = QuadrotorModel(self.plant, rotor_limits=cfg.rotor_limits,
                                    rotor_drag=cfg.rotor_drag,
                                    quadratic_drag=cfg.quadratic_drag)
        self.dt = float(cfg.physics_dt)
        self.tick = 0
        nominal = self.plant.scaled(cfg.model_error, cfg.model_error, cfg.model_error)
        observer = None
        if cfg.attitude_adaptive:
            observer = RNNObserver(RNNConfig(seed=cfg.seed + 1))
        limits = Limits.for_vehicle(nominal, tilt_max=min(cfg.max_tilt, 1.39))
        self.attitude_law = AttitudeBackstepping(nominal, cfg.attitude_gains, limits, observer)
        self._loop_limits = Limits.for_vehicle(self.plant, tilt_max=min(cfg.max_tilt, 1.39))
        self._x = State.hover(cfg.initial_position, cfg.initial_yaw).to_vector()
        self._u = np.array([self.plant.hover_thrust, 0.0, 0.0, 0.0])
        self._w_bar = 0.0
        self._wind_now = np.zeros(3)
        self._desired = np.array([0.0, 0.0, cfg.initial_yaw])
        self._next_sample_tick = 0
        self._thrust_cmd = self.plant.hover_thrust
        self._command = None
        self._command_tick = None
        self._active = None
        self._loop_reset(self._x)
        self.stats = {'received': 0, 'accepted': 0, 'rejected': 0,
                      'rejected_by_reason': dict.fromkeys(REJECT_REASONS, 0),
                      'last_reject_reason': '', 'controller_brakes': 0, 'timeout_brakes': 0,
                      'clamped': 0}
        #: Flight status the telemetry reports (set by the bring-up state machine of
        #: :mod:`quadrnn_ros.plant.flight_tasks`); None: 1 on the ground, else 3.
        self.reported_status = None if cfg.start_in_air else dji.STATUS_ON_GROUND
        self._was_controller_brake = False
        self._channels = []
        self._build_environment()
        self._build_channels()
        self._mass_in_effect = self.plant.mass
        self._first_order = cfg.attitude_emulation == 'first_order'
        self._second_order = cfg.attitude_emulation == 'second_order'
        self._first_order_decay = np.exp(-self.dt / np.asarray(cfg.attitude_time_constant,
                                                               dtype=float))
        self._second_order_gain = np.asarray(cfg.attitude_gain, dtype=float)
        self._second_order_transition = np.array([
            second_order_transition(wn, zeta, self.dt)
            for wn, zeta in zip(cfg.attitude_natural_frequency, cfg.attitude_damping)])
        delay_ticks = int(round(cfg.attitude_delay / self.dt))
        self._command_fifo = (deque(np.array(self._desired) for _ in range(delay_ticks))
                              if delay_ticks > 0 else None)
        hover_speeds = self.model.mixer.speeds((self.plant.hover_thrust, 0.0, 0.0, 0.0),
                                               cfg.rotor_limits)
        self._speed_sum = float(np.sum(hover_speeds))
        self._motor_lag = None
        if cfg.motor_time_constant > 0.0:
            emulated = self._first_order or self._second_order
            self._motor_lag = FirstOrderLag(
                cfg.motor_time_constant, self.dt,
                self.plant.hover_thrust if emulated else hover_speeds)
        self._next_sample_tick = 0
        self._sample(0)

    # -- configuration ------------------------------------------------------------------------
    def _build_environment(self):
        cfg = self.config
        env = cfg.environment
        mean = wind_from_speed_direction(env.wind_speed, env.wind_towards_deg)
        turbulence = None
        if env.turbulence > 0.0:
            s = env.turbulence
            turbulence = DrydenTurbulence(sigma=(s, s, 0.5 * s),
                                          length_scale=(200.0, 200.0, 50.0), seed=cfg.seed)
        self.wind = Wind(mean, turbulence)
        self.disturbance = None
        if env.sinusoid:
            self.disturbance = SinusoidalDisturbance(env.sinusoid_amplitude, env.sinusoid_omega)
        faults = cfg.faults
        self.gust = None
        if any(v != 0.0 for v in faults.gust_velocity):
            self.gust = GustStep(faults.gust_start, faults.gust_velocity)

    def _build_channels(self):
        cfg = self.config
        if not self._channels:
            topics = sensors.TELEMETRY_TOPICS + (sensors.GROUND_TRUTH,)
            for index, topic in enumerate(topics):
                period = (cfg.ground_truth_period if topic == sensors.GROUND_TRUTH
                          else 1.0 / sensors.RATES_HZ[topic])
                self._channels.append(sensors.TelemetryChannel(
                    topic, int(round(period / self.dt)), self.dt, cfg.channel(topic),
                    seed=cfg.seed, index=100 + index))
        for channel in self._channels:
            if channel.topic == sensors.GROUND_TRUTH:
                continue
            windows = [window if window.applies_to(channel.topic) else sensors.FaultWindow()
                       for window in (cfg.faults.nan, cfg.faults.freeze, cfg.faults.blackout)]
            channel.configure(cfg.channel(channel.topic), *windows)

    def reconfigure(self, config):
        """Apply a new :class:`AutopilotConfig` while running.

        Only the run-time settings (``runtime=True`` in :data:`PARAMETERS`) may differ; the wind
        and turbulence are rebuilt (the turbulence restarts from its seed), sensors and faults
        apply from the next sample/tick.

        Raises:
            ValueError: if a setting that is fixed at start differs.
        """
        fixed = ('vehicle', 'seed', 'physics_dt', 'initial_position', 'initial_yaw',
                 'attitude_emulation', 'model_error', 'attitude_adaptive',
                 'attitude_time_constant', 'attitude_natural_frequency', 'attitude_damping',
                 'attitude_gain', 'attitude_delay', 'motor_time_constant', 'rotor_limits',
                 'ground_truth_period', 'start_in_air')
        changed = [name for name in fixed if getattr(config, name) != getattr(self.config, name)]
        if changed:
            raise ValueError(f'cannot change {", ".join(changed)} while running')
        environment_changed = (config.environment != self.config.environment
                               or config.faults.gust_velocity != self.config.faults.gust_velocity
                               or config.faults.gust_start != self.config.faults.gust_start)
        self.config = config
        if environment_changed:
            self._build_environment()
        self._build_channels()
        self._loop_limits = Limits.for_vehicle(self.plant, tilt_max=min(config.max_tilt, 1.39))
        self.model.set_drag(config.rotor_drag, config.quadratic_drag)

    # -- state ---------------------------------------------------------------------------------
    @property
    def time(self):
        """Simulated time [s] (``tick * dt``)."""
        return self.tick * self.dt

    @property
    def state(self):
        """True :class:`~quadrnn_ros.common.state.State` (copies)."""
        return State.from_vector(self._x)

    @property
    def applied_inputs(self):
        """(u1 [N], u2, u3, u4 [N m]) the rotors produced over the last physics tick."""
        return self._u.copy()

    @property
    def wind_velocity(self):
        """Wind (3,) [m/s] ENU applied over the last physics tick (mean + turbulence + gust)."""
        return self._wind_now.copy()

    @property
    def mode(self):
        """'brake' (the autopilot's own, no valid setpoint) or the active flag's modes."""
        if self._active is None or self._active.brake:
            return 'brake'
        a = self._active
        return f'{a.horizontal}/{a.vertical}/{a.yaw}/{a.frame}'

    def set_state(self, state):
        """Place the vehicle in ``state`` (tests, resets); the loops restart from it."""
        state.validate()
        self._x = state.to_vector()
        self._loop_reset(self._x)
        self.attitude_law.filter.reset()

    # -- setpoints -----------------------------------------------------------------------------
    def command(self, axes, internal=False):
        """Validate the Joy axes ``[x, y, z, yaw, flag]`` and fly them from now on.

        ``internal``: a command of the vehicle itself (a DJI task of
        :mod:`quadrnn_ros.plant.flight_tasks`), not counted in :attr:`stats`.

        Returns:
            :class:`CommandResult`; when rejected, the last valid command is kept.
        """
        if internal:
            result = self._validate(axes)
            if result.accepted:
                self._command = _decode(result.setpoint, thrust_map=self.config.thrust_map)
                self._command_tick = self.tick
                self._was_controller_brake = False
            return result
        stats = self.stats
        stats['received'] += 1
        result = self._validate(axes)
        if not result.accepted:
            stats['rejected'] += 1
            stats['rejected_by_reason'][result.category] += 1
            stats['last_reject_reason'] = result.reason
            return result
        stats['accepted'] += 1
        setpoint = result.setpoint
        if self._beyond_clamp(setpoint):
            stats['clamped'] += 1
        is_brake = setpoint.is_brake
        if is_brake and not self._was_controller_brake:
            stats['controller_brakes'] += 1
        self._was_controller_brake = is_brake
        self._command = _decode(setpoint, thrust_map=self.config.thrust_map)
        self._command_tick = self.tick
        return result

    def _beyond_clamp(self, setpoint):
        """Return True if a velocity or yaw-rate axis of ``setpoint`` will be clamped."""
        loop = self.config.velocity_loop
        modes = setpoint.modes
        return ((modes.horizontal == 'velocity'
                 and max(abs(setpoint.roll), abs(setpoint.pitch)) > loop.max_horizontal_speed)
                or (modes.vertical == 'velocity' and abs(setpoint.z) > loop.max_vertical_speed)
                or (modes.yaw == 'rate' and abs(setpoint.yaw) > loop.max_yaw_rate))

    @property
    def gps_health(self):
        """GPS signal health 0..5 now (``gps.health``, or the fault's inside its window)."""
        cfg = self.config
        faults = cfg.faults
        t = self.tick * self.dt
        if faults.gps_duration > 0.0 and faults.gps_start <= t < \
                faults.gps_start + faults.gps_duration:
            return int(faults.gps_health)
        return int(cfg.gps_health)

    @property
    def gps_usable(self):
        """True when horizontal velocity control is available (GPS health >= 3 or Guidance)."""
        return self.config.guidance or self.gps_health >= dji.GPS_HEALTH_FOR_VELOCITY

    def _validate(self, axes):
        try:
            values = list(axes)
        except TypeError:
            return CommandResult(False, f'axes must be a sequence, got {type(axes).__name__}',
                                 'axes_count', None)
        if len(values) != dji.AXES_COUNT:
            return CommandResult(False, f'axes must have {dji.AXES_COUNT} entries [x, y, z, '
                                 f'yaw, flag], got {len(values)}', 'axes_count', None)
        try:
            setpoint = dji.Setpoint.from_axes(values)
        except ValueError as error:
            category = 'flag'
            try:
                if not all(math.isfinite(float(v)) for v in values):
                    category = 'nonfinite'
            except (TypeError, ValueError):
                category = 'nonfinite'
            return CommandResult(False, str(error), category, None)
        modes = setpoint.modes
        if modes.horizontal == 'position':
            return CommandResult(False, f'flag 0x{setpoint.flag:02X}: HORIZONTAL_POSITION is not '
                                 'emulated by the sim', 'unsupported', setpoint)
        low, high = self.config.thrust_range
        if modes.vertical == 'thrust' and not low <= setpoint.z <= high:
            return CommandResult(False, f'thrust {setpoint.z:.4g} % outside [{low:g}, '
                                 f'{high:g}] %', 'thrust', setpoint)
        if modes.horizontal in ('velocity', 'position') and not self.gps_usable:
            return CommandResult(False, f'flag 0x{setpoint.flag:02X}: horizontal '
                                 f'{modes.horizontal} needs GPS health >= '
                                 f'{dji.GPS_HEALTH_FOR_VELOCITY} or Guidance (health '
                                 f'{self.gps_health})', 'gps', setpoint)
        if modes.horizontal == 'angle':
            tilt = math.acos(max(-1.0, min(1.0, math.cos(setpoint.roll)
                                           * math.cos(setpoint.pitch))))
            if tilt > self.config.max_tilt + TILT_TOLERANCE \
                    or abs(setpoint.roll) > 0.5 * math.pi \
                    or abs(setpoint.pitch) > 0.5 * math.pi:
                return CommandResult(False, f'tilt {tilt:.3f} rad (roll {setpoint.roll:.3f}, '
                                     f'pitch {setpoint.pitch:.3f}) beyond max_tilt '
                                     f'{self.config.max_tilt:.3f} rad', 'tilt', setpoint)
        return CommandResult(True, '', '', setpoint)

    def _resolve(self):
        """Return the command to fly on this tick (the brake after a setpoint timeout)."""
        cmd = self._command
        timeout_ticks = self.config.setpoint_timeout / self.dt
        if cmd is None or self.tick - self._command_tick > timeout_ticks + 1e-9:
            hold = _BRAKE if self.gps_usable else _LEVEL_HOLD
            if self._active is None or not self._active.brake \
                    or self._active.setpoint is not hold:
                if cmd is not None and (self._active is None or not self._active.brake):
                    self.stats['timeout_brakes'] += 1
                self._active = _decode(hold, brake=True)
                self._loop_reset(self._x)
            return self._active
        previous = self._active
        if previous is cmd:
            return cmd
        if previous is None or previous.brake or (
                (previous.horizontal, previous.vertical, previous.yaw, previous.frame)
                != (cmd.horizontal, cmd.vertical, cmd.yaw, cmd.frame)):
            self._loop_reset(self._x)
        self._active = cmd
        return cmd

    # -- the emulated onboard loops --------------------------------------------------------------
    def _loop_reset(self, x):
        self._integral = [0.0, 0.0, 0.0]
        self._hold_xy = None
        self._hold_z = None
        self._yaw_target = float(x[YAW])

    def _velocity_loop(self, active, x):
        """Return (ax, ay, az) [m/s^2] ENU from the velocity/height commands (None if not used)."""
        loop = self.config.velocity_loop
        sp = active.setpoint
        dt = self.dt
        accel = [None, None, None]
        if active.horizontal == 'velocity':
            limit = loop.max_horizontal_speed
            vx_d = max(-limit, min(limit, sp.roll))
            vy_d = max(-limit, min(limit, sp.pitch))
            if active.frame == 'body':
                c, s = math.cos(x[YAW]), math.sin(x[YAW])
                vx_d, vy_d = c * vx_d - s * vy_d, s * vx_d + c * vy_d
            if active.stable and vx_d == 0.0 and vy_d == 0.0:
                if self._hold_xy is None:
                    self._hold_xy = (float(x[X]), float(x[Y]))
                vx_d = loop.position_hold_gain * (self._hold_xy[0] - x[X])
                vy_d = loop.position_hold_gain * (self._hold_xy[1] - x[Y])
            else:
                self._hold_xy = None
            for axis, v_d in ((0, vx_d), (1, vy_d)):
                error = v_d - x[3 + axis]
                accel[axis] = loop.horizontal_gain * error + self._integrate(
                    axis, loop.horizontal_integral * error * dt, loop.integral_limit)
        if active.vertical in ('velocity', 'position'):
            if active.vertical == 'position':
                vz_d = loop.height_gain * (sp.z - x[Z])
            else:
                vz_d = sp.z
                if active.stable and vz_d == 0.0:
                    if self._hold_z is None:
                        self._hold_z = float(x[Z])
                    vz_d = loop.position_hold_gain * (self._hold_z - x[Z])
                else:
                    self._hold_z = None
            vz_d = max(-loop.max_vertical_speed, min(loop.max_vertical_speed, vz_d))
            error = vz_d - x[VZ]
            accel[2] = loop.vertical_gain * error + self._integrate(
                2, loop.vertical_integral * error * dt, loop.integral_limit)
        return accel

    def _integrate(self, axis, increment, limit):
        value = max(-limit, min(limit, self._integral[axis] + increment))
        self._integral[axis] = value
        return value

    def _targets(self, active, x):
        """Return (thrust u1 [N], desired (roll, pitch, yaw) [rad]) for this tick."""
        if active.direct is not None:
            return active.direct
        sp = active.setpoint
        loop = self.config.velocity_loop
        if active.yaw == 'angle':
            yaw_d = sp.yaw
        else:
            rate = max(-loop.max_yaw_rate, min(loop.max_yaw_rate, sp.yaw))
            self._yaw_target = float(wrap_angle(self._yaw_target + rate * self.dt))
            yaw_d = self._yaw_target
        ax, ay, az = self._velocity_loop(active, x)
        mass, gravity = self.plant.mass, self.plant.gravity
        thrust = None
        if active.vertical == 'thrust':
            thrust = max(0.0, self.config.thrust_map.to_newtons(sp.z))
        if active.horizontal == 'velocity':
            up = gravity + (az if az is not None else 0.0)
            u1, roll, pitch, _, _ = thrust_vector_to_attitude(
                (mass * ax, mass * ay, mass * up), float(x[YAW]), self._loop_limits)
            if thrust is None:
                thrust = u1
        else:
            roll, pitch = sp.roll, sp.pitch
            if active.frame == 'ground':
                roll, pitch = dji.ground_to_body_angles(roll, pitch, x[YAW])
            if thrust is None:
                tilt_cos = max(math.cos(roll) * math.cos(pitch), 0.5)
                thrust = mass * (gravity + az) / tilt_cos
                thrust = min(max(thrust, self._loop_limits.thrust_min),
                             self._loop_limits.thrust_max)
        return thrust, np.array([roll, pitch, yaw_d])

    # -- physics ---------------------------------------------------------------------------------
    def _actuate(self, u_cmd, t, lag_speeds):
        """Return (u [N, N m], w_bar [rad/s], sum of the rotor speeds [rad/s]) for ``u_cmd``.

        ``lag_speeds``: pass the mixer's rotor speeds through the motor lag first.
        """
        faults = self.config.faults
        model = self.model
        mixer = model.mixer
        failed = faults.motor_index and t >= faults.motor_start
        if not failed and not lag_speeds:
            u, w_bar = model.actuate(u_cmd)
            speed_sum = self._speed_sum
            if model.rotor_drag > 0.0:
                speed_sum = float(np.sum(mixer.speeds(u_cmd, model.rotor_limits)))
            return u, w_bar, speed_sum
        speeds = mixer.speeds(u_cmd, model.rotor_limits)
        if lag_speeds:
            speeds = self._motor_lag.step(speeds)
        squares = speeds * speeds
        if failed:
            squares[faults.motor_index - 1] *= 1.0 - faults.motor_fraction
        return (mixer.allocation @ squares, mixer.gyro_speed(speeds),
                float(np.sum(np.sqrt(squares))))

    def _physics_step(self):
        cfg = self.config
        x = self._x
        t = self.tick * self.dt
        faults = cfg.faults
        if faults.payload_mass != 0.0 or self._mass_in_effect != self.plant.mass:
            mass = self.plant.mass + (faults.payload_mass if t >= faults.payload_start else 0.0)
            if mass != self._mass_in_effect:
                self.model.set_mass(mass)
                self._mass_in_effect = mass
        active = self._resolve()
        thrust_cmd, desired = self._targets(active, x)
        dt = self.dt
        fifo = self._command_fifo
        inner = desired
        if fifo is not None:
            fifo.append(desired)
            inner = fifo.popleft()
        first_order, second_order = self._first_order, self._second_order
        emulated = first_order or second_order
        thrust = thrust_cmd
        if emulated:
            torques = (0.0, 0.0, 0.0)
            if self._motor_lag is not None:
                thrust = float(self._motor_lag.step(thrust_cmd))
        else:
            torques = self.attitude_law.update(dt, x[ATT], x[RATE], inner).torque
        u, w_bar, speed_sum = self._actuate(
            (thrust, torques[0], torques[1], torques[2]), t,
            self._motor_lag is not None and not emulated)
        wind = self.wind.step(dt, x[POS], x[VEL])
        if self.gust is not None:
            wind = wind + self.gust.velocity(t)
        x_new = self.model.step(x, u, w_bar, dt, t, wind, self.disturbance, speed_sum)
        if first_order:
            error = wrap_angle(x[ATT] - inner)
            decay = self._first_order_decay
            x_new[ATT] = wrap_angle(inner + error * decay)
            x_new[RATE] = -error * (1.0 - decay) / dt
        elif second_order:
            target = self._second_order_gain * inner
            error = wrap_angle(x[ATT] - target)
            rate = x[RATE]
            phi = self._second_order_transition
            x_new[ATT] = wrap_angle(target + phi[:, 0, 0] * error + phi[:, 0, 1] * rate)
            x_new[RATE] = phi[:, 1, 0] * error + phi[:, 1, 1] * rate
        if x_new[Z] < 0.0:
            x_new[Z] = 0.0
            x_new[VZ] = max(x_new[VZ], 0.0)
        if not -math.pi <= x_new[YAW] < math.pi:
            x_new[YAW] = wrap_angle(float(x_new[YAW]))
        self._x = x_new
        self._u = u
        self._w_bar = w_bar
        self._wind_now = wind
        self._speed_sum = speed_sum
        self._thrust_cmd = thrust_cmd
        self._desired = desired
        self.tick += 1

    def step(self, dt):
        """Advance the simulation by ``dt`` [s], a whole number (>= 0) of physics ticks."""
        ticks = dt / self.dt
        if not math.isfinite(ticks) or ticks < -1e-9 or abs(ticks - round(ticks)) > 1e-6:
            raise ValueError(f'dt must be a non-negative multiple of {self.dt} s, got {dt}')
        self.step_ticks(int(round(ticks)))

    def step_ticks(self, n):
        """Advance by ``n`` physics ticks, taking the telemetry samples that fall due."""
        for _ in range(int(n)):
            self._physics_step()
            if self.tick >= self._next_sample_tick:
                self._sample(self.tick)

    def next_event_tick(self):
        """Return the next tick at which telemetry arrives or a sample is taken.

        It is > now unless something is already waiting; a dropped sample is an event with
        nothing to publish.
        """
        return min(channel.next_arrival_tick() for channel in self._channels)

    # -- telemetry -------------------------------------------------------------------------------
    def _sample(self, tick):
        """Take every channel's sample due at ``tick`` from the true state."""
        x = self._x
        roll, pitch, yaw = float(x[ROLL]), float(x[PITCH]), float(x[YAW])
        data = None
        for channel in self._channels:
            if channel.next_tick != tick:
                continue
            if data is None:
                data = self._measurements(x, roll, pitch, yaw)
            channel.sample(tick, data[channel.topic])
        self._next_sample_tick = min(channel.next_tick for channel in self._channels)

    def _measurements(self, x, roll, pitch, yaw):
        t = self.tick * self.dt
        position = tuple(float(v) for v in x[POS])
        velocity = tuple(float(v) for v in x[VEL])
        rates = tuple(float(v) for v in x[RATE])
        quaternion = tuple(float(v) for v in euler_to_quaternion(roll, pitch, yaw))
        d_p = d_a = (0.0, 0.0, 0.0)
        if self.disturbance is not None:
            d_p, d_a = self.disturbance.translational(t), self.disturbance.rotational(t)
        accel = self.model.derivative(x, self._u, self._w_bar, self._wind_now, d_p, d_a,
                                      self._speed_sum)[VEL]
        cr, sr = math.cos(roll), math.sin(roll)
        cp, sp = math.cos(pitch), math.sin(pitch)
        cy, sy = math.cos(yaw), math.sin(yaw)
        # Specific force (a - g_vec) with g_vec = (0, 0, -G), rotated world -> body (R^T).
        fx, fy, fz = float(accel[0]), float(accel[1]), float(accel[2]) + self.plant.gravity
        specific = (
            cy * cp * fx + sy * cp * fy - sp * fz,
            (cy * sp * sr - sy * cr) * fx + (sy * sp * sr + cy * cr) * fy + cp * sr * fz,
            (cy * sp * cr + sy * sr) * fx + (sy * sp * cr - cy * sr) * fy + cp * cr * fz,
        )
        on_ground = position[2] <= 0.0 and self._u[0] < self._mass_in_effect * self.plant.gravity
        status = self.reported_status
        if status is None:
            status = dji.STATUS_ON_GROUND if on_ground else dji.STATUS_IN_AIR
        return {
            'attitude': {'euler': (roll, pitch, yaw)},
            'imu': {'quaternion': quaternion,
                    'angular_velocity': tuple(
                        float(v) for v in euler_rates_to_body_rates(roll, pitch, rates)),
                    'linear_acceleration': specific},
            'local_position': {'position': position},
            'velocity': {'velocity': velocity},
            'height_above_takeoff': {'height': (position[2],)},
            'flight_status': {'status': (status,)},
            sensors.GROUND_TRUTH: {
                'position': position, 'velocity': velocity, 'euler': (roll, pitch, yaw),
                'euler_rate': rates, 'wind': tuple(float(v) for v in self._wind_now),
                'inputs': tuple(float(v) for v in self._u)},
        }

    def pop_telemetry(self):
        """Return the :class:`~quadrnn_ros.plant.sensors.TelemetrySample` s arrived by now.

        Ordered by arrival time, then in the order of :data:`sensors.TELEMETRY_TOPICS` with the
        ground truth last.
        """
        tick = self.tick
        dt = self.dt
        out = []
        for channel in self._channels:
            for arrival, sample_time, data in channel.pop(tick):
                out.append(sensors.TelemetrySample(channel.topic, sample_time, arrival * dt,
                                                   data))
        if len(out) > 1:
            out.sort(key=lambda s: s.arrival_time)
        return out

    def channel_counts(self):
        """Return {topic: (sampled, dropped, pending)} for every channel."""
        return {c.topic: (c.sampled, c.dropped, c.pending) for c in self._channels}
