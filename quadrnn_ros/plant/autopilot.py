"""The vehicle side of a DJI Matrice 100: plant, environment and an emulated onboard autopilot.

ROS-free and clock-free (time counts physics ticks, advanced by :meth:`Autopilot.step`),
deterministic given the seed; the sim node is thin glue around it. :class:`Autopilot` runs the
physics (:class:`~quadrnn_ros.plant.model.QuadrotorModel`, RK4 at ``physics_rate_hz``), wind,
motors, the faults (:class:`FaultConfig`) and its parts: the setpoint checks
(:mod:`quadrnn_ros.plant.setpoints`), the velocity, height and yaw loops
(:mod:`quadrnn_ros.plant.velocity_loops`, gains :class:`VelocityLoopConfig`), the attitude
responses and command delay (:mod:`quadrnn_ros.plant.attitude_response`) and the telemetry
(:mod:`quadrnn_ros.plant.telemetry`). The bring-up is :mod:`quadrnn_ros.plant.flight_tasks`.

Every setting's flat name, default, unit and range: :mod:`quadrnn_ros.plant.autopilot_params`
(built by :mod:`quadrnn_ros.plant.autopilot_config`). What is emulated, what DJI documents and
what is our assumption: docs/interfaces.md, 'The emulated autopilot'.
"""

import math

import numpy as np

from quadrnn_ros.common import dji
from quadrnn_ros.common.params import load_vehicle
from quadrnn_ros.common.rotations import thrust_direction, wrap_angle
from quadrnn_ros.common.state import ATT, PITCH, POS, RATE, ROLL, State, VEL, VZ, YAW, Z
from quadrnn_ros.control.backstepping import AttitudeBackstepping
from quadrnn_ros.control.contract import Limits
from quadrnn_ros.control.rnn import RNNConfig, RNNObserver
from quadrnn_ros.plant import setpoints
from quadrnn_ros.plant.attitude_response import AttitudeResponse, CommandDelay
from quadrnn_ros.plant.autopilot_config import ATTITUDE_EMULATIONS, AutopilotConfig
from quadrnn_ros.plant.disturbance import (DrydenTurbulence, GustStep, SinusoidalDisturbance,
                                           Wind, wind_from_speed_direction)
from quadrnn_ros.plant.model import FirstOrderLag, QuadrotorModel
from quadrnn_ros.plant.setpoints import REJECT_REASONS
from quadrnn_ros.plant.telemetry import measurements, Telemetry
from quadrnn_ros.plant.velocity_loops import VelocityLoops

try:  # the compiled physics tick (setup.py builds it where a C compiler exists)
    from quadrnn_ros.plant import _plant_kernel as _KERNEL
except ImportError:  # pragma: no cover - a build without the extension
    _KERNEL = None

#: Implementations of the physics tick: ``'c'`` (``_plant_kernel.c``: the mixer, the RK4 step,
#: the attitude response, the ground plane in one call; built by setup.py when a C compiler is
#: there) and ``'python'`` (the reference: :class:`~quadrnn_ros.plant.model.QuadrotorModel`
#: and :class:`~quadrnn_ros.plant.attitude_response.AttitudeResponse`). Both fly the same
#: numbers but for the last bits of the mixer's matrix products (see the C file); the tests
#: compare them over whole flights.
PHYSICS_BACKENDS = ('c', 'python') if _KERNEL is not None else ('python',)
#: What an :class:`Autopilot` uses when none is asked for: the fastest one available.
DEFAULT_PHYSICS = PHYSICS_BACKENDS[0]


class Autopilot:
    """A simulated M100: plant + environment + emulated onboard autopilot + telemetry."""

    def __init__(self, config=None, physics=None):
        """Build the vehicle at rest at ``config.initial_position`` (in the air, hovering).

        ``physics``: a :data:`PHYSICS_BACKENDS` entry, None for :data:`DEFAULT_PHYSICS` (read
        when the vehicle is built).
        """
        self.config = config if config is not None else AutopilotConfig()
        cfg = self.config
        if cfg.attitude_emulation not in ATTITUDE_EMULATIONS:
            raise ValueError(f'attitude_emulation must be one of {list(ATTITUDE_EMULATIONS)}')
        physics = DEFAULT_PHYSICS if physics is None else physics
        if physics not in PHYSICS_BACKENDS:
            raise ValueError(f'physics must be one of {", ".join(PHYSICS_BACKENDS)} on this '
                             f'installation, got {physics!r}')
        #: The implementation of the physics tick in use (:data:`PHYSICS_BACKENDS`).
        self.physics = physics
        self._build_vehicle_and_loops()
        self._reset_state()
        self._build_environment()
        self.telemetry = Telemetry(cfg, self.dt)
        self._mass_in_effect = self.plant.mass
        self._build_inner_loop()
        if cfg.start_in_air:
            self._start_trimmed()
        self._kernel_params = None
        if physics == 'c':
            self._kernel_params = self._build_kernel_params()
            if self._motor_lag is not None and not self._emulated:
                # The motor lag on the four rotor speeds (backstepping) is not compiled.
                self._kernel_params = None
        self.telemetry.sample(0, self._measurements)

    def _build_vehicle_and_loops(self):
        """Build the plant model, the emulated attitude law and the velocity loops."""
        cfg = self.config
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
        self.loops = VelocityLoops(self.plant, self.dt, cfg, self._loop_limits(cfg))

    def _reset_state(self):
        """Set the hover state at the start, the held command and the counters."""
        cfg = self.config
        self._x = State.hover(cfg.initial_position, cfg.initial_yaw).to_vector()
        self._u = np.array([self.plant.hover_thrust, 0.0, 0.0, 0.0])
        self._w_bar = 0.0
        self._wind_now = np.zeros(3)
        self._desired = np.array([0.0, 0.0, cfg.initial_yaw])
        self._thrust_cmd = self.plant.hover_thrust
        self._command = None
        self._command_tick = None
        self._active = None
        self.loops.reset(self._x)
        self.stats = {'received': 0, 'accepted': 0, 'rejected': 0,
                      'rejected_by_reason': dict.fromkeys(REJECT_REASONS, 0),
                      'last_reject_reason': '', 'controller_brakes': 0, 'timeout_brakes': 0,
                      'clamped': 0}
        #: Flight status the telemetry reports (set by the bring-up state machine of
        #: :mod:`quadrnn_ros.plant.flight_tasks`); None: 1 on the ground, else 3.
        self.reported_status = None if cfg.start_in_air else dji.STATUS_ON_GROUND
        self._was_controller_brake = False

    def _build_inner_loop(self):
        """Build the emulated attitude response, its command delay and the motor lag."""
        cfg = self.config
        self._emulated = cfg.attitude_emulation in ('first_order', 'second_order')
        self._response = AttitudeResponse(cfg, self.dt)
        delay_ticks = int(round(cfg.attitude_delay / self.dt))
        self._command_delay = (CommandDelay(delay_ticks, self._desired)
                               if delay_ticks > 0 else None)
        hover_speeds = self.model.mixer.speeds((self.plant.hover_thrust, 0.0, 0.0, 0.0),
                                               cfg.rotor_limits)
        self._speed_sum = float(np.sum(hover_speeds))
        self._motor_lag = None
        if cfg.motor_time_constant > 0.0:
            self._motor_lag = self._new_motor_lag(self.plant.hover_thrust, hover_speeds)

    def _new_motor_lag(self, thrust, speeds):
        """Return the motor lag settled at ``thrust`` (emulated loops) or rotor ``speeds``."""
        return FirstOrderLag(self.config.motor_time_constant, self.dt,
                             thrust if self._emulated else speeds)

    def _start_trimmed(self):
        """Start in the hover the autopilot would hold in the mean wind: tilted into it.

        Roll, pitch and thrust of :meth:`QuadrotorModel.hover_trim` for the mean wind (no
        turbulence, no gust), with the attitude loop, its delay line and the motors settled
        there: the state a real M100 is in when a controller takes over from its position hold.
        """
        x = self._x
        roll, pitch, thrust = self.model.hover_trim(float(x[YAW]), self.wind.mean)
        x[ROLL], x[PITCH] = roll, pitch
        second_order = self._emulated and not self._response.first_order
        gain = self._response.gain if second_order else np.ones(3)
        self._desired = np.array([roll / gain[0], pitch / gain[1], float(x[YAW])])
        if self._command_delay is not None:
            self._command_delay.fill(self._desired)
        self._thrust_cmd = thrust
        self._u = np.array([thrust, 0.0, 0.0, 0.0])
        # What the hold's integrators were giving: the thrust vector over the mass, less
        # gravity (see VelocityLoops.targets).
        accel = thrust * thrust_direction(roll, pitch, float(x[YAW])) / self.plant.mass
        accel[2] -= self.plant.gravity
        self.loops.start_integrals(accel)
        speeds = self.model.mixer.speeds(tuple(self._u), self.config.rotor_limits)
        self._speed_sum = float(np.sum(speeds))
        if self._motor_lag is not None:
            self._motor_lag = self._new_motor_lag(thrust, speeds)

    # -- configuration ------------------------------------------------------------------------
    def _loop_limits(self, config):
        """Return the Limits of the velocity loops: the vehicle's, within ``max_tilt``."""
        return Limits.for_vehicle(self.plant, tilt_max=min(config.max_tilt, 1.39))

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

    def reconfigure(self, config):
        """Apply a new :class:`AutopilotConfig` while running.

        Only the run-time settings (not ``read_only`` in
        :data:`~quadrnn_ros.plant.autopilot_params.PARAMETERS`) may differ; the wind and
        turbulence are rebuilt (the turbulence restarts from its seed), sensors and faults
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
        self.telemetry.configure(config)
        self.loops.config = config
        self.loops.limits = self._loop_limits(config)
        self.model.set_drag(config.rotor_drag, config.quadratic_drag)
        if self._kernel_params is not None:
            self._kernel_params = self._build_kernel_params()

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
    def height(self):
        """True height [m] (float), ``state.position[2]`` without building the state."""
        return float(self._x[Z])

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
        self.loops.reset(self._x)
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
            result = setpoints.validate(axes, self.config, self.gps_health)
            if result.accepted:
                self._command = setpoints.decode(result.setpoint,
                                                 thrust_map=self.config.thrust_map)
                self._command_tick = self.tick
                self._was_controller_brake = False
            return result
        stats = self.stats
        stats['received'] += 1
        result = setpoints.validate(axes, self.config, self.gps_health)
        if not result.accepted:
            stats['rejected'] += 1
            stats['rejected_by_reason'][result.category] += 1
            stats['last_reject_reason'] = result.reason
            return result
        stats['accepted'] += 1
        setpoint = result.setpoint
        if setpoints.beyond_clamp(setpoint, self.config.velocity_loop):
            stats['clamped'] += 1
        is_brake = setpoint.is_brake
        if is_brake and not self._was_controller_brake:
            stats['controller_brakes'] += 1
        self._was_controller_brake = is_brake
        self._command = setpoints.decode(setpoint, thrust_map=self.config.thrust_map)
        self._command_tick = self.tick
        return result

    # -- faults --------------------------------------------------------------------------------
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
        return setpoints.gps_usable(self.config, self.gps_health)

    def _update_mass(self, t):
        """Apply the payload step: the plant's mass from ``faults.payload_start`` on."""
        faults = self.config.faults
        if faults.payload_mass != 0.0 or self._mass_in_effect != self.plant.mass:
            mass = self.plant.mass + (faults.payload_mass if t >= faults.payload_start else 0.0)
            if mass != self._mass_in_effect:
                self.model.set_mass(mass)
                self._mass_in_effect = mass

    def _resolve(self):
        """Return the command to fly on this tick (the brake after a setpoint timeout)."""
        cmd = self._command
        timeout_ticks = self.config.setpoint_timeout / self.dt
        if cmd is None or self.tick - self._command_tick > timeout_ticks + 1e-9:
            hold = setpoints.BRAKE if self.gps_usable else setpoints.LEVEL_HOLD
            if self._active is None or not self._active.brake \
                    or self._active.setpoint is not hold:
                if cmd is not None and (self._active is None or not self._active.brake):
                    self.stats['timeout_brakes'] += 1
                self._active = setpoints.decode(hold, brake=True)
                self.loops.reset(self._x)
            return self._active
        previous = self._active
        if previous is cmd:
            return cmd
        if previous is None or previous.brake or (
                (previous.horizontal, previous.vertical, previous.yaw, previous.frame)
                != (cmd.horizontal, cmd.vertical, cmd.yaw, cmd.frame)):
            self.loops.reset(self._x)
        self._active = cmd
        return cmd

    # -- physics ---------------------------------------------------------------------------------
    def _actuate(self, u_cmd, t, lag_speeds):
        """Return (u [N, N m], w_bar [rad/s], sum of the rotor speeds [rad/s]) for ``u_cmd``.

        ``lag_speeds``: pass the mixer's rotor speeds through the motor lag first. A motor
        fault scales the failed rotor's thrust (and torque) in the mixer output.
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

    def _build_kernel_params(self):
        """Return the parameter block of ``_plant_kernel.step`` (layout: the C file)."""
        model, mixer, response = self.model, self.model.mixer, self._response
        params = np.zeros(_KERNEL.N_PARAMS)
        params[0] = model._g
        params[1:4] = model._jx, model._jy, model._jz
        params[4] = model._jr
        params[5:8] = model._rho_t
        params[8:11] = model._rho_r
        params[11] = model._k_rd
        params[12:15] = model._c_quad
        params[15] = float(model._extra_drag)
        params[16] = float(model.rotor_limits)
        params[17] = mixer.speed_min ** 2
        params[18] = mixer.speed_max ** 2
        params[19:35] = mixer.inverse.ravel()
        params[35:51] = mixer.allocation.ravel()
        params[51] = self.dt
        params[52] = 0.0 if not self._emulated else (1.0 if response.first_order else 2.0)
        params[53:56] = response._first_order_decay
        params[56:59] = response.gain
        transition = response._second_order_transition
        params[59:71] = np.stack([transition[:, 0, 0], transition[:, 0, 1], transition[:, 1, 0],
                                  transition[:, 1, 1]], axis=1).ravel()
        return params

    def _begin_tick(self):
        """Start a physics tick: return (state, time, thrust and attitude targets, inner).

        ``inner`` is the attitude target that reaches the inner loop (after the command delay).
        """
        x = self._x
        t = self.tick * self.dt
        self._update_mass(t)
        active = self._resolve()
        thrust_cmd, desired = self.loops.targets(active, x)
        inner = desired
        if self._command_delay is not None:
            inner = self._command_delay.push(desired)
        return x, t, thrust_cmd, desired, inner

    def _end_tick(self, x_new, u, w_bar, wind, speed_sum, thrust_cmd, desired):
        """End a physics tick: keep its new state, inputs, wind and targets; count it."""
        self._x = x_new
        self._u = u
        self._w_bar = w_bar
        self._wind_now = wind
        self._speed_sum = speed_sum
        self._thrust_cmd = thrust_cmd
        self._desired = desired
        self.tick += 1

    def _physics_step_compiled(self):
        """:meth:`_physics_step` with the mixer, RK4, response and ground in ``_plant_kernel``."""
        x, t, thrust_cmd, desired, inner = self._begin_tick()
        dt = self.dt
        if self._emulated:
            thrust = thrust_cmd
            if self._motor_lag is not None:
                thrust = self._motor_lag.step_float(thrust_cmd)
            u_cmd = (thrust, 0.0, 0.0, 0.0)
        else:
            torques = self.attitude_law.update(dt, x[ATT], x[RATE], inner).torque
            u_cmd = (thrust_cmd, torques[0], torques[1], torques[2])
        faults = self.config.faults
        failed = faults.motor_index if faults.motor_index and t >= faults.motor_start else 0
        x0, x1, x2, v0, v1, v2 = x[:6].tolist()
        wind = np.array(self.wind.step_floats(dt, x0, x1, x2, v0, v1, v2))
        if self.gust is not None:
            wind = wind + self.gust.velocity(t)
        disturbance = self.disturbance
        if disturbance is not None:
            sample = getattr(disturbance, 'at', None)
            if sample is None:
                def sample(ts):
                    return (tuple(disturbance.translational(ts)),
                            tuple(disturbance.rotational(ts)))
            disturbance = tuple(float(v) for ts in (t, t + 0.5 * dt, t + dt)
                                for part in sample(ts) for v in part)
        if x.dtype != np.float64 or not x.flags.c_contiguous:
            x = np.ascontiguousarray(x, dtype=np.float64)
        x_new, u, w_bar, speed_sum = _KERNEL.step(
            self._kernel_params, self.model.mass, x, u_cmd, inner, wind, disturbance,
            self._speed_sum, int(failed), float(faults.motor_fraction))
        self._end_tick(np.array(x_new), np.array(u), w_bar, wind, speed_sum, thrust_cmd,
                       desired)

    def _physics_step(self):
        if self._kernel_params is not None:
            self._physics_step_compiled()
            return
        x, t, thrust_cmd, desired, inner = self._begin_tick()
        dt = self.dt
        emulated = self._emulated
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
        if emulated:
            self._response.apply(x, x_new, inner)
        if x_new[Z] < 0.0:
            x_new[Z] = 0.0
            x_new[VZ] = max(x_new[VZ], 0.0)
        if not -math.pi <= x_new[YAW] < math.pi:
            x_new[YAW] = wrap_angle(float(x_new[YAW]))
        self._end_tick(x_new, u, w_bar, wind, speed_sum, thrust_cmd, desired)

    def step(self, dt):
        """Advance the simulation by ``dt`` [s], a whole number (>= 0) of physics ticks."""
        ticks = dt / self.dt
        if not math.isfinite(ticks) or ticks < -1e-9 or abs(ticks - round(ticks)) > 1e-6:
            raise ValueError(f'dt must be a non-negative multiple of {self.dt} s, got {dt}')
        self.step_ticks(int(round(ticks)))

    def step_ticks(self, n):
        """Advance by ``n`` physics ticks, taking the telemetry samples that fall due.

        With the compiled physics, runs of ticks up to the next sample go through
        :meth:`_physics_chunk` where it applies: the same numbers, one C call.
        """
        telemetry = self.telemetry
        n = int(n)
        while n > 0:
            ticks = self._chunk_ticks(min(n, telemetry.next_sample_tick - self.tick))
            if ticks:
                ticks = self._physics_chunk(ticks)
            if not ticks:
                self._physics_step()
                ticks = 1
            n -= ticks
            if self.tick >= telemetry.next_sample_tick:
                telemetry.sample(self.tick, self._measurements)

    def _chunk_ticks(self, n):
        """Return how many of the next ``n`` ticks :meth:`_physics_chunk` may run (0: none).

        Those of the compiled physics with an emulated attitude loop flying a held direct
        (thrust, attitude) command: within its setpoint timeout, no rotor failure, no payload
        step, no gust, no disturbance.
        """
        cmd = self._command
        if n < 2 or self._kernel_params is None or not self._emulated or cmd is None \
                or cmd.direct is None or self.gust is not None or self.disturbance is not None:
            return 0
        faults = self.config.faults
        if faults.motor_index or faults.payload_mass != 0.0 \
                or self._mass_in_effect != self.plant.mass:
            return 0
        limit = self.config.setpoint_timeout / self.dt + 1e-9  # as _resolve compares it
        if math.isfinite(limit):
            n = min(n, math.floor(limit) - (self.tick - self._command_tick) + 1)
        if n < 2:
            return 0
        if self._active is not cmd:
            self._resolve()  # a new command: what the next tick's _begin_tick does first
        return n

    def _physics_chunk(self, n):
        """Run up to ``n`` ticks of :meth:`_physics_step_compiled` in one ``_KERNEL.chunk``.

        For the ticks :meth:`_chunk_ticks` allows; returns the ticks run (0: the next one needs
        Python: a turbulence coefficient refresh, new noise rows, a non-finite state).
        """
        wind = self.wind.chunk_args(self.dt)
        if wind is None:
            return 0
        thrust_cmd, desired = self._command.direct
        delay = self._command_delay
        commands = delay.peek(n, desired) if delay is not None else [desired] * n
        lag = self._motor_lag
        x = self._x
        if x.dtype != np.float64 or not x.flags.c_contiguous:
            x = np.ascontiguousarray(x, dtype=np.float64)
        ticks, x_new, u, w_bar, speed_sum, lag_value, wind_now, state, index = _KERNEL.chunk(
            self._kernel_params, self.model.mass, x, float(thrust_cmd),
            None if lag is None else (float(lag.value), lag.decay), commands, wind[0], wind[1],
            self._speed_sum)
        if ticks == 0:
            return 0
        if delay is not None:
            for _ in range(ticks):
                delay.push(desired)
        if lag is not None:
            lag.value = np.float64(lag_value)
        if wind[1] is not None:
            self.wind.turbulence.chunk_done(state, index)
        self.tick += ticks - 1  # _end_tick counts the last one
        self._end_tick(np.array(x_new), np.array(u), w_bar, np.array(wind_now), speed_sum,
                       thrust_cmd, desired)
        return ticks

    def next_event_tick(self):
        """Return the next tick at which telemetry arrives or a sample is taken.

        It is > now unless something is already waiting; a dropped sample is an event with
        nothing to publish.
        """
        return self.telemetry.next_event_tick()

    # -- telemetry -------------------------------------------------------------------------------
    def _measurements(self):
        """Return every channel's payload of the true state now."""
        x = self._x
        d_p, d_a = self._disturbance_now()
        if self._kernel_params is not None and x.dtype == np.float64 and x.flags.c_contiguous:
            # The same arithmetic in C (QuadrotorModel._derivative's order): the same bits.
            accel = _KERNEL.derivative(self._kernel_params, self.model.mass, x, self._u,
                                       self._w_bar, self._wind_now, d_p, d_a,
                                       self._speed_sum)[3:6]
        else:
            accel = self.model.derivative(x, self._u, self._w_bar, self._wind_now, d_p, d_a,
                                          self._speed_sum)[VEL]
        on_ground = float(x[Z]) <= 0.0 \
            and self._u[0] < self._mass_in_effect * self.plant.gravity
        status = self.reported_status
        if status is None:
            status = dji.STATUS_ON_GROUND if on_ground else dji.STATUS_IN_AIR
        return measurements(x, accel, self.plant.gravity, status, self._wind_now, self._u)

    def pop_telemetry(self):
        """Return the :class:`~quadrnn_ros.plant.sensors.TelemetrySample` s arrived by now.

        Ordered by arrival time, then in the order of :data:`sensors.TELEMETRY_TOPICS` with the
        ground truth last.
        """
        return self.telemetry.pop(self.tick)

    def _disturbance_now(self):
        """Return the disturbance's (translational, rotational) parts at this tick (zeros)."""
        if self.disturbance is None:
            return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        t = self.tick * self.dt
        return self.disturbance.translational(t), self.disturbance.rotational(t)

    def external_acceleration(self):
        """Return the acceleration (3,) [m/s^2] ENU the plant gives now besides thrust and gravity.

        The drag on the air-relative velocity (linear damping, rotor and quadratic drag) and the
        disturbance force, per unit mass: what a perfect disturbance observer would know. A
        probe for the ROS-free loop (:func:`quadrnn_ros.tools.flight.fly`); no vehicle has it.
        """
        d_p, d_a = self._disturbance_now()
        accel = self.model.derivative(self._x, (0.0, 0.0, 0.0, 0.0), 0.0, self._wind_now, d_p,
                                      d_a, self._speed_sum)[VEL]
        return np.asarray(accel, dtype=float) + np.array([0.0, 0.0, self.plant.gravity])

    def channel_counts(self):
        """Return {topic: (sampled, dropped, pending)} for every channel."""
        return self.telemetry.counts()
