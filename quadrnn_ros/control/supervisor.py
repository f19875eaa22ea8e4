"""Offboard supervisor: every decision of the controller node, ROS-free and clock-free.

The node calls :meth:`OffboardSupervisor.step` once per control tick with the tick time ``t``
[s], the latest measurements (each a :class:`Sample` stamped on the same clock) and the latest
reference; it returns the :class:`~quadrnn_ros.common.dji.Setpoint` to publish (or None) and
:class:`Diagnostics`. Frames: ENU world, FLU body, ZYX Euler angles.

It is the mode machine (disabled, waiting, active, failsafe): engagement and bumpless transfer,
state validity, prediction over the measurement age, the reference, the law, the setpoint.
Its parts: :class:`~quadrnn_ros.control.state_monitor.StateMonitor` (measurement checks and
prediction), :class:`~quadrnn_ros.control.reference_shaper.ReferenceShaper` (the commanded
reference), :mod:`quadrnn_ros.control.bumpless`, :mod:`quadrnn_ros.control.guards`; its inputs
and outputs come from :mod:`quadrnn_ros.control.supervisor_io` and are re-exported here. What
each tick does, in order: docs/interfaces.md, 'Behaviour per tick'.
"""

from dataclasses import dataclass, field, replace
import math

import numpy as np

from quadrnn_ros.common import dji
from quadrnn_ros.common.rotations import wrap_angle
from quadrnn_ros.control import envelope
from quadrnn_ros.control.attitude_lag import AttitudeLag, gain_scale
from quadrnn_ros.control.backstepping import PositionBackstepping, TRAINING_RESIDUAL
from quadrnn_ros.control.bumpless import TiltSlew, warm_start
from quadrnn_ros.control.contract import Limits
from quadrnn_ros.control.guards import Guards
from quadrnn_ros.control.pid import PIDPositionLaw
from quadrnn_ros.control.reference_lead import ReferenceLead
from quadrnn_ros.control.reference_shaper import ReferenceShaper
from quadrnn_ros.control.residual import ResidualAcceleration
from quadrnn_ros.control.rnn import RNNObserver
from quadrnn_ros.control.state_monitor import (FLOAT32_TOLERANCE, MAX_ESTIMATED_ACCELERATION,
                                               StateMonitor)
from quadrnn_ros.control.supervisor_config import (ADAPTATION_LAG_REFERENCE, CONTROLLER_KINDS,
                                                   REAL_DRONE_RNN, SupervisorConfig)
from quadrnn_ros.control.supervisor_io import Diagnostics, Measurements, Sample, StepResult
from quadrnn_ros.control.thrust_estimate import ThrustEffectiveness

MODE_DISABLED = 'disabled'
MODE_WAITING = 'waiting'
MODE_ACTIVE = 'active'
MODE_FAILSAFE = 'failsafe'

#: Time constant [s] over which the horizontal part of the compensation an observer had
#: learned, handed over to a trim on reset_observer, decays while the reset observer learns it
#: again (bumpless reset). The vertical part, the hover thrust, is kept.
TRIM_DECAY_TIME = 5.0
#: The same for the residual-trained observer, which learns the horizontal residual again from
#: the IMU within a fraction of a second: a 5 s trim would compensate it twice.
RESIDUAL_TRIM_DECAY_TIME = 0.5
_TRIM_DECAYS = np.array([1.0, 1.0, 0.0])


@dataclass
class _TickDecisions:
    """What one tick decided before its mode: the parts of its :class:`Diagnostics`.

    Attributes:
        t: tick time [s].
        state_ages: age [s] of each measurement at t.
        reference_rejected: why the reference was not used ('' when it was, or none).
        guard: what a guard decided ('' for nothing).
        law: the Diagnostics fields of the law's tick (empty when the law did not run).
    """

    t: float
    state_ages: dict
    reference_rejected: str = ''
    guard: str = ''
    law: dict = field(default_factory=dict)


def _float32_inward(angle):
    """Return ``angle`` [rad] rounded to the float32 at or nearer zero (the Joy axes' type).

    So the angle the autopilot reads back from the float32 axis is never beyond the limit the
    law kept it within.
    """
    single = np.float32(angle)
    if abs(float(single)) > abs(angle):
        single = np.nextafter(single, np.float32(0.0))
    return float(single)


def _too_soon(t, last, interval, what):
    """Return why a command at ``t`` [s] is refused, or None.

    Refused when it comes within ``interval`` [s] of the ``last`` accepted one (None: none yet).
    """
    if last is not None and math.isfinite(t) and 0.0 <= t - last < interval:
        return (f'refused: {t - last:.2f} s since the last {what}, at most one per '
                f'{interval:g} s')
    return None


class OffboardSupervisor:
    """The controller node's logic: engagement, failsafe, reference handling and the law.

    Args:
        nominal: the controller's vehicle model
            (:class:`~quadrnn_ros.common.params.VehicleParams`), e.g.
            ``load_vehicle('m100').scaled(-0.2, -0.2, -0.2)``.
        config: :class:`SupervisorConfig`.

    """

    def __init__(self, nominal, config=None):
        """Build the position law and the initial (disabled) state."""
        self.config = config if config is not None else SupervisorConfig()
        self.nominal = nominal
        self.limits = self._limits(nominal, self.config)
        if self.config.controller == 'pid':
            self.law = PIDPositionLaw(nominal, self.limits)
        else:
            observer = RNNObserver(self.config.rnn) if self.config.controller == 'rnn' else None
            self.law = PositionBackstepping(nominal, self.config.gains, self.limits, observer,
                                            training=self.config.observer_training)
        modes = dji.decode_flag(self.config.flag)
        self._yaw_angle_mode = modes.yaw == 'angle'
        self._ground_frame = modes.frame == 'ground'
        self._gps_health = None         # latest /dji_sdk/gps_health (None: never received)
        self.enabled = False
        self.failsafe_activations = 0
        self.nonfinite_rejected = 0
        self.observer_resets = 0
        self.monitor = StateMonitor(self.config)
        self.shaper = ReferenceShaper(self.config)
        self._active = False
        self._failsafe = False
        self._last_law_t = None
        self.landed = False             # latched on touch-down while flying (see step)
        self._last_toggle_t = None      # tick time [s] of the last accepted enable change
        self._last_reset_t = None       # tick time [s] of the last accepted observer reset
        self._hand_over = False         # publish one brake on the next disabled tick
        self._trim = np.zeros(3)        # compensation [m/s^2] kept across observer resets
        self._compensation = np.zeros(3)  # the observer's d_hat + Delta of the last law call
        self._last_input = np.zeros(3)  # the observer's input of the last law call
        self._tilt_slew = TiltSlew(self.config)
        # The robust term starts from the measured hover tilt on the first engagement only.
        self._warm_start_pending = bool(self.config.warm_start)
        tau = self.config.thrust_estimate_time_constant
        self.thrust_estimate = ThrustEffectiveness(tau) if tau > 0.0 else None
        self._thrust_sent = None        # thrust [N] of the last setpoint (None: not ours)
        rnn = self.config.controller == 'rnn'
        # The residual-trained design leads the reference jerk by the measured attitude lag;
        # the paper-structured observer ('error') learns the lead from e2 instead.
        self._residual_trained = (self.law.observer is not None
                                  and self.law.training == TRAINING_RESIDUAL)
        self._lead_from_lag = self._residual_trained and self.config.reference_lead_rate > 0.0
        lead = 0.0 if self._residual_trained or not rnn else self.config.reference_lead_rate
        self.reference_lead = (ReferenceLead(lead, self.config.gains.k1, self.config.gains.k2)
                               if lead > 0.0 or self._lead_from_lag else None)
        # The attitude lag measured in flight: the schedules of the adaptation rate and of the
        # gains read it, and so do the reference lead and the residual observer's horizon.
        lag = self.config.adaptation_lag_reference
        self.lag_schedule = lag > 0.0 and rnn
        self.gain_schedule = rnn and self.config.gain_schedule_max > 1.0
        needed = (self.lag_schedule or self.gain_schedule or self._residual_trained
                  or self.reference_lead is not None)
        self.attitude_lag = (AttitudeLag(lag if lag > 0.0 else ADAPTATION_LAG_REFERENCE)
                             if needed else None)
        self._tilt_sent = None          # body (roll, pitch) [rad] of the last setpoint
        self.residual = (ResidualAcceleration(nominal.mass, nominal.damping_translational)
                         if self._residual_trained else None)
        self.guards = Guards(self.config.fence, self.config.guards)
        self.frame_jumps = 0

    @staticmethod
    def _limits(nominal, config):
        """Law limits: the vehicle's, with thrust inside what the thrust map can express."""
        base = Limits.for_vehicle(nominal, tilt_max=config.tilt_max,
                                  thrust_fraction=config.thrust_max_fraction)
        thrust_map = config.thrust_map
        thrust_min = max(base.thrust_min, thrust_map.min_newtons, 1e-3)
        thrust_max = min(base.thrust_max, thrust_map.max_newtons)
        if thrust_max <= thrust_min:
            raise ValueError(f'thrust map range {thrust_map.min_newtons:.2f}..'
                             f'{thrust_map.max_newtons:.2f} N does not overlap the vehicle '
                             f'range {base.thrust_min:.2f}..{base.thrust_max:.2f} N')
        problem = envelope.thrust_problem(thrust_min, thrust_max, nominal.hover_thrust)
        if problem is not None:
            raise ValueError(problem)
        return replace(base, thrust_min=thrust_min, thrust_max=thrust_max)

    # -- commands from the node ------------------------------------------------------------
    def enable(self, enabled=True):
        """Enable (True) or disable (False) publishing; (re-)enabling restarts the ramp."""
        enabled = bool(enabled)
        if enabled and not self.enabled:
            self._active = False
            self.guards.reset()         # re-armed: latches cleared, the fence applies again
        self.enabled = enabled
        if not enabled:
            self._active = False
            self._failsafe = False

    def request_enable(self, enabled, t):
        """Enable or disable on a command at time ``t`` [s]; return (accepted, reason).

        Rate-limited: a change of state within ``min_toggle_interval`` of the last accepted one
        is refused (a repeated request for the current state is accepted and changes nothing).
        Disabling a supervisor that was flying publishes one brake setpoint on the next tick
        (``mode='disabled'``), then nothing.
        After a touch-down (:attr:`landed`) enabling is refused until a disable re-arms.
        """
        enabled = bool(enabled)
        t = float(t)
        if enabled and self.landed and self.enabled:
            return False, ('landed while flying: disable, then enable to re-arm (take-off is '
                           "the autopilot's)")
        if enabled == self.enabled:
            return True, 'already ' + ('enabled' if enabled else 'disabled')
        refusal = _too_soon(t, self._last_toggle_t, self.config.min_toggle_interval,
                            'enable/disable change')
        if refusal is not None:
            return False, refusal
        self._last_toggle_t = t
        if not enabled:
            self.landed = False
            # Hand over with one brake setpoint while the vehicle was flying on ours, so it
            # holds where it is instead of flying our last attitude command open loop until
            # the autopilot's setpoint timeout.
            self._hand_over = self._active or self._failsafe
        self.enable(enabled)
        return True, 'enabled' if enabled else 'disabled'

    def request_reset(self, t):
        """Reset the observer on a command at time ``t`` [s]; return (accepted, reason).

        Rate-limited to one per ``min_reset_interval``; refused for a law without observer.
        """
        t = float(t)
        if self.law.observer is None:
            return False, f'the {self.config.controller} law has no observer'
        refusal = _too_soon(t, self._last_reset_t, self.config.min_reset_interval,
                            'observer reset')
        if refusal is not None:
            return False, refusal
        self._last_reset_t = t
        self.reset_observer()
        return True, 'observer reset to its initial weights (learned compensation kept as a trim)'

    def reset_observer(self):
        """Return the observer (weights, recurrent state, robust term) to its initial state.

        Bumpless: the compensation the observer applied on the last tick (d_hat + Delta
        [m/s^2] ENU) is added to a trim the law keeps applying. Its vertical part (the hover
        thrust the observer had learned, e.g. a mass error) is kept; its horizontal part decays
        with time constant :data:`TRIM_DECAY_TIME` (:data:`RESIDUAL_TRIM_DECAY_TIME` for the
        residual-trained observer) while the reset observer learns the
        uncertainty again. So a reset, or many, never drops the vehicle. While flying, the roll
        and pitch commands then slew from the last ones at ``tilt_slew_rate`` (the reset
        changes the law's output at once). The law's integrator and filters keep their state:
        only the observer is reset.
        """
        observer = self.law.observer
        if observer is not None:
            observer.reset()
            # What the reset observer will output on the same error (its initial weights need
            # not be zero): the trim makes up the difference.
            fresh = observer.estimate(self._last_input) + observer.delta
            if np.isfinite(fresh).all() and np.isfinite(self._compensation).all():
                self._trim = np.clip(self._trim + self._compensation - fresh,
                                     -MAX_ESTIMATED_ACCELERATION, MAX_ESTIMATED_ACCELERATION)
            self._compensation = fresh
        if self._active and not self._failsafe:
            self._tilt_slew.restart()

    def note_sample(self, name, value, stamp):
        """Record one received sample of ``name`` ('position', 'velocity' or 'euler').

        For the stuck-sensor check: the node calls it on every message, so a value that
        changes between ticks (faster than the control rate) is seen to change even if the
        tick's latest sample equals the previous tick's.
        """
        self.monitor.observe(name, value, stamp)

    @property
    def mode(self):
        """Current mode: 'disabled', 'waiting', 'active' or 'failsafe'."""
        if not self.enabled:
            return MODE_DISABLED
        if self._failsafe:
            return MODE_FAILSAFE
        return MODE_ACTIVE if self._active else MODE_WAITING

    @property
    def observer(self):
        """The law's RNNObserver (None for the classical law)."""
        return self.law.observer

    # -- the tick ---------------------------------------------------------------------------
    def step(self, t, measurements, reference=None):
        """Run one control tick at time ``t`` [s].

        Args:
            t: tick time [s] (the node clock; same clock as the stamps).
            measurements: :class:`Measurements`.
            reference: :class:`Sample` of a core Reference with its stamp [s], or None.

        Returns:
            :class:`StepResult` (setpoint None when nothing must be published).

        """
        t = float(t)
        self._note_gps_health(measurements)
        tick = _TickDecisions(t, self.monitor.ages(t, measurements))
        if not self.enabled:
            return self._disabled(tick)
        self._hand_over = False
        if not math.isfinite(t):
            return self._brake(tick, f'tick time is not finite ({t})')
        status = self.monitor.status(t, measurements)
        not_flying = self._not_flying_reason(status)
        if not_flying is not None:
            return self._result(tick, None, MODE_WAITING, not_flying)
        state, problem = self._valid_state(t, measurements, status)
        if problem is not None:
            if not self._active and not self._failsafe:
                return self._result(tick, None, MODE_WAITING, f'waiting for state: {problem}')
            return self._brake(tick, problem)
        position, velocity, euler = state
        tick.reference_rejected = self._reference_rejection(reference)
        if not self._active or self._failsafe:
            self._engage(t, position, velocity, euler, reference)
        if self._guard(t, measurements, position, velocity, euler, tick):
            return self._brake(tick, tick.guard)
        return self._fly(t, position, velocity, euler, reference, tick,
                         measurements.specific_force)

    # -- internals -------------------------------------------------------------------------
    def _note_gps_health(self, measurements):
        """Keep the latest GPS health received (None once it is unreadable)."""
        if measurements.gps_health is not None:
            try:
                self._gps_health = int(measurements.gps_health.value)
            except (TypeError, ValueError):
                self._gps_health = None

    def _result(self, tick, setpoint, mode, reason):
        """Return the tick's :class:`StepResult`: its setpoint and its one Diagnostics."""
        diagnostics = Diagnostics(
            t=tick.t, mode=mode, reason=reason, state_ages=tick.state_ages,
            failsafe_activations=self.failsafe_activations,
            nonfinite_rejected=self.nonfinite_rejected, observer_resets=self.observer_resets,
            reference_rejected=tick.reference_rejected, guard=tick.guard, **tick.law)
        return StepResult(setpoint, diagnostics)

    def _disabled(self, tick):
        """Publish nothing, or the one brake setpoint that hands over after a disable."""
        if self._hand_over:
            self._hand_over = False
            return self._result(tick, self.failsafe_setpoint(), MODE_DISABLED,
                                'disabled: one brake setpoint hands the vehicle to its autopilot')
        return self._result(tick, None, MODE_DISABLED, 'disabled')

    def _not_flying_reason(self, status):
        """Return why the vehicle is not ours to fly on flight ``status`` (None: it is).

        Touching down while flying latches :attr:`landed`; with ``require_in_air`` a known
        status other than IN_AIR waits. Either stops flying (the next tick engages afresh).
        """
        if status == dji.STATUS_ON_GROUND and (self._active or self._failsafe):
            self.landed = True
        if self.landed:
            reason = 'landed while flying: disable, then enable to re-arm'
        elif (self.config.require_in_air and status is not None
              and status != dji.STATUS_IN_AIR):
            name = dji.FLIGHT_STATUS_NAMES.get(status, 'unknown')
            reason = f'flight status {status} ({name}), not in air'
        else:
            return None
        self._active = False
        self._failsafe = False
        return reason

    def _valid_state(self, t, measurements, status):
        """Return ((position, velocity, euler), None), or (state, why it is not valid).

        With ``require_in_air`` a missing or stale flight ``status`` invalidates the state.
        """
        state, problem = self.monitor.valid_state(t, measurements)
        if problem is None and self.config.require_in_air and status is None:
            problem = 'flight status missing or stale'
        return state, problem

    def _reference_rejection(self, reference):
        """Return why ``reference`` is not flown ('' when it is, or when there is none)."""
        if reference is not None and not self.shaper.plausible(reference.value):
            return ('reference implausible (beyond max_position, max_speed or the '
                    'acceleration and yaw-rate bounds): holding the hover point')
        return ''

    def _guard(self, t, measurements, position, velocity, euler, tick):
        """Run the guards (:mod:`quadrnn_ros.control.guards`); return True for a runaway.

        A frame jump holds at the measured position, ramp-free, with the fence suspended; a
        vehicle outside the fence holds at the nearest point inside; both until cleared. What
        they decided goes to ``tick.guard``.
        """
        guards = self.guards
        jump = guards.frame_jump(np.asarray(measurements.position.value, dtype=float),
                                 np.asarray(measurements.velocity.value, dtype=float),
                                 float(measurements.position.stamp))
        if jump is not None and guards.frame_hold is None:
            guards.frame_hold = position.copy()
            self.frame_jumps += 1
            self.shaper.hold_point = guards.frame_hold
            self.shaper.fence = None        # the fence's frame is gone
            self.shaper.engage(t, position, euler[2], None)
        kind, tick.guard, point = guards.check(t, position, velocity, self.shaper.last_command())
        if point is None:
            self.shaper.hold_point = None
        elif self.shaper.hold_point is None:    # a new hold: ramp to it from here
            self.shaper.hold_point = point
            self.shaper.engage(t, position, euler[2], None)
        self.shaper.fence = self.config.fence if guards.fence_active else None
        return kind == 'runaway'

    def _engage(self, t, position, velocity, euler, reference):
        """Start (or resume) flying: ramp from the measured position, law dt = 0."""
        self.shaper.engage(t, position, euler[2], reference)
        if self._warm_start_pending:
            self._warm_start_pending = False
            # The residual observer reads the lean from the IMU itself (docs/method.md).
            if not self._residual_trained:
                warm_start(self.law, self.nominal.gravity, velocity, euler, self._last_input)
        self._last_law_t = None
        self._thrust_sent = self._tilt_sent = None  # the next samples answer the autopilot
        self._tilt_slew.engage(t, euler)
        if self.reference_lead is not None:
            self.reference_lead.reset()
        self._active = True
        self._failsafe = False

    def _fly(self, t, position, velocity, euler, reference, tick, specific_force=None):
        """Fly the law on the shaped reference; return the setpoint (or the brake)."""
        ref, source, ref_age, ramping = self.shaper.command(t, reference)
        dt = self._law_dt(t)
        cmd = self._run_law(t, dt, position, velocity, euler, ref, specific_force)
        roll, pitch = self._tilt_slew.limit(t, float(cmd.roll), float(cmd.pitch))
        thrust, effectiveness = self._corrected_thrust(t, dt, cmd, specific_force)
        tick.law = {
            'reference_source': source, 'ramping': ramping,
            'saturated': bool(cmd.saturated) or self.config.thrust_map.saturated(thrust),
            'thrust_newtons': float(cmd.thrust), 'thrust_effectiveness': effectiveness,
            'position_error': cmd.e1, 'velocity_error': cmd.e2, 'uncertainty_estimate': cmd.d_hat,
            'robust_term': cmd.delta, 'thrust_vector': cmd.u_p, 'reference_position': ref.position,
            'reference_age': ref_age,
            'geofence': 'reference clamped to the geofence' if self.shaper.clamped else ''}
        yaw = self._yaw_command(ref, euler)
        if self.law.observer is not None:
            tick.law['weight_norms'] = self._weight_norms()
        return self._send(t, tick, cmd, roll, pitch, thrust, yaw, float(euler[2]))

    def _law_dt(self, t):
        """Return the law's dt [s] since its last call (0 on the first one), within max_dt."""
        last, self._last_law_t = self._last_law_t, t
        return 0.0 if last is None else min(max(t - last, 0.0), self.config.max_dt)

    def _run_law(self, t, dt, position, velocity, euler, ref, specific_force):
        """Run the position law on the reference with trim and lead; return its command."""
        acceleration = self._trimmed_acceleration(dt, ref.acceleration)
        lag = self.attitude_lag
        if lag is not None:
            self._follow_attitude_lag(lag.fold(dt, self._tilt_sent, euler), lag.lag)
        lead = self.reference_lead
        if lead is not None:
            acceleration = acceleration + lead.feed_forward(dt, ref.acceleration)
        residual = None
        if self.residual is not None:
            residual = self.residual.measure(t, specific_force, euler, velocity,
                                             self.config.state_timeout)
        cmd = self.law.update(dt, position, velocity, ref.position, ref.velocity,
                              acceleration, float(euler[2]), residual=residual)
        if lead is not None and not self._lead_from_lag:
            lead.adapt(dt, cmd.e2, None if lag is None else lag.lag, bool(cmd.saturated))
        if self.law.observer is not None:
            self._compensation = cmd.d_hat + cmd.delta
            self._last_input = np.array(self.law.observer_input(cmd.e2, velocity), dtype=float)
        return cmd

    def _trimmed_acceleration(self, dt, acceleration):
        """Return the reference acceleration less the trim kept across observer resets.

        The trim's horizontal part decays over dt [s]; it enters like d_hat (subtracted).
        """
        if self.law.observer is None:
            return acceleration
        if dt > 0.0 and self._trim.any():
            decay = RESIDUAL_TRIM_DECAY_TIME if self._residual_trained else TRIM_DECAY_TIME
            self._trim = self._trim * (1.0 - _TRIM_DECAYS * (1.0 - math.exp(-dt / decay)))
        return acceleration - self._trim

    def _corrected_thrust(self, t, dt, cmd, specific_force):
        """Return (thrust [N] to send, effectiveness [-] the law's thrust was divided by)."""
        effectiveness = 1.0
        if self.thrust_estimate is not None:
            # The sample answers the previous setpoint's thrust (None: not ours to learn from).
            sent = self._thrust_sent
            cfg = self.config
            effectiveness = self.thrust_estimate.fold(
                t, dt, specific_force, sent, self.nominal.mass, cfg.state_timeout,
                sent is not None and cfg.thrust_map.saturated(sent))
        return float(cmd.thrust) / effectiveness, effectiveness

    def _yaw_command(self, ref, euler):
        """Return the yaw axis: the reference yaw [rad], or a clipped yaw rate [rad/s]."""
        if self._yaw_angle_mode:
            return wrap_angle(float(ref.yaw))
        cfg = self.config
        error = wrap_angle(float(ref.yaw - euler[2]))
        return min(cfg.yaw_rate_max, max(-cfg.yaw_rate_max, ref.yaw_rate + cfg.yaw_gain * error))

    def _weight_norms(self):
        """Return the observer's weight norms with 'max_abs'; reset non-finite weights."""
        observer = self.law.observer
        max_abs = observer.max_abs_weight()
        if not math.isfinite(max_abs):
            # Last line of defence; plausibility checks upstream should make it unreachable.
            observer.reset()
            self.observer_resets += 1
            max_abs = observer.max_abs_weight()
        norms = observer.weight_norms()
        norms['max_abs'] = max_abs
        return norms

    def _send(self, t, tick, cmd, roll, pitch, thrust, yaw, measured_yaw):
        """Return the setpoint of body ``roll``, ``pitch`` [rad], ``thrust`` [N] and ``yaw``.

        The final guard: a non-finite thrust or axis, or a tilt beyond the limit, brakes.
        """
        cfg = self.config
        body_tilt = (roll, pitch)
        if self._ground_frame:
            roll, pitch = dji.body_to_ground_angles(roll, pitch, measured_yaw)
        try:
            if not math.isfinite(cmd.thrust):
                raise ValueError(f'thrust not finite ({cmd.thrust})')
            setpoint = dji.Setpoint(_float32_inward(roll), _float32_inward(pitch),
                                    cfg.thrust_map.to_percent(thrust), yaw, cfg.flag)
        except ValueError as error:
            self.nonfinite_rejected += 1
            return self._brake(tick, f'law output rejected: {error}')
        tilt = math.acos(max(-1.0, min(1.0, math.cos(setpoint.roll) * math.cos(setpoint.pitch))))
        if tilt > cfg.tilt_max * (1.0 + FLOAT32_TOLERANCE):
            return self._brake(tick, f'tilt {math.degrees(tilt):.1f} deg beyond the limit')
        self._tilt_slew.record_sent(t, *body_tilt)
        self._thrust_sent, self._tilt_sent = thrust, body_tilt
        return self._result(tick, setpoint, MODE_ACTIVE, 'flying')

    def _follow_attitude_lag(self, scale, lag):
        """Set what the measured attitude lag [s] decides for the law on this tick.

        The adaptation rate's schedule (``scale`` [-]), the gains' schedule, the residual
        observer's horizon and the lead on the reference jerk (docs/method.md).
        """
        if self.lag_schedule:
            self.law.set_horizontal_adaptation_scale(scale)
        if self.gain_schedule:
            self.law.set_horizontal_gain_scale(
                gain_scale(lag, ADAPTATION_LAG_REFERENCE, self.config.gain_schedule_max))
        if self._residual_trained:
            self.law.horizon = lag
        if self._lead_from_lag:
            self.reference_lead.theta = (lag, lag, 0.0)

    @property
    def gps_health(self):
        """Latest GPS health 0..5 received, or None."""
        return self._gps_health

    def failsafe_setpoint(self):
        """Return the hold the failsafe sends: DJI's brake, or the level hold without GPS.

        DJI's brake is a horizontal-velocity setpoint, which the M100 flies only with GPS health
        >= 3 (or Guidance; Onboard SDK 3.x appendix). With a GPS health below 3 received, the
        failsafe sends :meth:`~quadrnn_ros.common.dji.Setpoint.level_hold` (level attitude, zero
        vertical velocity and yaw rate: it needs no GPS; the vehicle drifts with the wind).
        """
        if self._gps_health is not None and self._gps_health < dji.GPS_HEALTH_FOR_VELOCITY:
            return dji.Setpoint.level_hold()
        return dji.Setpoint.brake()

    def _brake(self, tick, reason):
        """Enter (or stay in) failsafe and return the failsafe setpoint."""
        if not self._failsafe:
            self.failsafe_activations += 1
        self._failsafe = True
        self._last_law_t = None
        self._thrust_sent = self._tilt_sent = None
        setpoint = self.failsafe_setpoint()
        if not setpoint.is_brake:
            reason += f' (level hold: GPS health {self._gps_health})'
        return self._result(tick, setpoint, MODE_FAILSAFE, reason)


__all__ = ['CONTROLLER_KINDS', 'Diagnostics', 'Measurements', 'MODE_ACTIVE', 'MODE_DISABLED',
           'MODE_FAILSAFE', 'MODE_WAITING', 'OffboardSupervisor', 'REAL_DRONE_RNN', 'Sample',
           'StepResult', 'SupervisorConfig', 'TRIM_DECAY_TIME']
