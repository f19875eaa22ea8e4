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
Every setting has a flat name (the sim node's ROS parameter), listed with its default, unit,
range and whether it may change while running in :mod:`quadrnn_ros.plant.autopilot_config`,
which builds the :class:`AutopilotConfig` of such a mapping.
"""

from collections import deque
from dataclasses import dataclass
import math
from typing import NamedTuple

import numpy as np

from quadrnn_ros.common import dji
from quadrnn_ros.common.params import load_vehicle
from quadrnn_ros.common.rotations import (euler_rates_to_body_rates, euler_to_quaternion,
                                          thrust_direction, wrap_angle)
from quadrnn_ros.common.state import (ATT, PITCH, POS, RATE, ROLL, State, VEL, VZ, X, Y, YAW,
                                      Z)
from quadrnn_ros.control.backstepping import AttitudeBackstepping
from quadrnn_ros.control.contract import Limits, thrust_vector_to_attitude
from quadrnn_ros.control.rnn import RNNConfig, RNNObserver
from quadrnn_ros.plant import sensors
from quadrnn_ros.plant.autopilot_config import (  # noqa: F401 - the settings, re-exported
    ATTITUDE_EMULATIONS, AutopilotConfig, config_from_params, default_params,
    EnvironmentConfig, FaultConfig, PARAMETER_SPECS, PARAMETERS, ParamSpec, REJECT_REASONS,
    TILT_TOLERANCE, validate_params, VelocityLoopConfig)
from quadrnn_ros.plant.disturbance import (DrydenTurbulence, GustStep, SinusoidalDisturbance,
                                           Wind, wind_from_speed_direction)
from quadrnn_ros.plant.model import FirstOrderLag, QuadrotorModel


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
        self._initial_integral = [0.0, 0.0, 0.0]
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
        if cfg.start_in_air:
            self._start_trimmed()
        self._next_sample_tick = 0
        self._sample(0)

    def _start_trimmed(self):
        """Start in the hover the autopilot would hold in the mean wind: tilted into it.

        Roll, pitch and thrust of :meth:`QuadrotorModel.hover_trim` for the mean wind (no
        turbulence, no gust), with the attitude loop, its delay line and the motors settled
        there: the state a real M100 is in when a controller takes over from its position hold.
        """
        x = self._x
        roll, pitch, thrust = self.model.hover_trim(float(x[YAW]), self.wind.mean)
        x[ROLL], x[PITCH] = roll, pitch
        gain = self._second_order_gain if self._second_order else np.ones(3)
        self._desired = np.array([roll / gain[0], pitch / gain[1], float(x[YAW])])
        if self._command_fifo is not None:
            for i in range(len(self._command_fifo)):
                self._command_fifo[i] = self._desired.copy()
        self._thrust_cmd = thrust
        self._u = np.array([thrust, 0.0, 0.0, 0.0])
        # What the hold's integrators were giving: the thrust vector over the mass, less
        # gravity (see _targets), within their limit.
        limit = self.config.velocity_loop.integral_limit
        accel = thrust * thrust_direction(roll, pitch, float(x[YAW])) / self.plant.mass
        accel[2] -= self.plant.gravity
        self._initial_integral = [max(-limit, min(limit, float(a))) for a in accel]
        speeds = self.model.mixer.speeds(tuple(self._u), self.config.rotor_limits)
        self._speed_sum = float(np.sum(speeds))
        if self._motor_lag is not None:
            self._motor_lag = FirstOrderLag(
                self.config.motor_time_constant, self.dt,
                thrust if self._first_order or self._second_order else speeds)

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
        # The velocity loop's integrators start at zero, except on the first reset after a
        # trimmed start (they then hold the trim, as the position hold that flew it would).
        self._integral = self._initial_integral
        self._initial_integral = [0.0, 0.0, 0.0]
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
